"""The actor-critic's policy forward pass in numpy, for the small batches actors run.

Why: an actor asks for actions for 4-16 observations at a time. Through torch each call
pays ~60-100 us of framework overhead (dispatch, autograd checks, distribution objects)
for under 10 us of arithmetic; the same float32 matmuls in numpy cost a few us. The
weights are those of ``minesar.nn.networks.ActorCritic`` (same state_dict names), so
the result equals the torch module's to float32 rounding (tests check 1e-5).

Only what acting needs: the gated trunk, the policy head, sampling and the log-prob of
the sampled action. No value head (actors do not use it), no gradients. numpy only.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from minesar.sim.mirror import mirror_maps_of

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
_BLAS_LIMITED = False


def single_thread_blas() -> None:
    """Keep numpy's BLAS on one thread in this process (once; later calls do nothing).

    Why: OpenBLAS threads a 16x256 @ 256x256 product over every core and then spins; on a
    machine whose cores already run envs and the learner that makes one call several times
    slower (docs/distributed.md, "Speed and scale") and steals the learner's core. Actors act on small
    batches: one thread is the fast choice. torch's own thread pool is unaffected.
    """
    global _BLAS_LIMITED
    if _BLAS_LIMITED:
        return
    _BLAS_LIMITED = True
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a core dependency; without it numpy keeps its default
        return
    threadpool_limits(1, user_api="blas")


def _sigmoid(x: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):  # exp(+large) = inf -> sigmoid 0, which is right
        return 1.0 / (1.0 + np.exp(-x))


class NumpyPolicyNet:
    """``ActorCritic``'s trunk + policy head on numpy float32 arrays.

    Built from a policy state's ``state_dict`` (numpy arrays, as weights messages carry
    them) and ``net_kwargs``; rebuild (``from_state``) whenever the weights change.
    """

    def __init__(self, state_dict: Mapping[str, Any], net_kwargs: Mapping[str, Any]) -> None:
        sd = {k: np.asarray(v, np.float32) for k, v in state_dict.items()}
        # a mirror-equivariant network (net_kwargs.mirror) is averaged as ActorCritic averages it
        self.mirror = mirror = mirror_maps_of(net_kwargs)
        layers = int(net_kwargs["layers"])
        self.continuous = str(net_kwargs["action_kind"]) == "continuous"
        self.action_dim = int(net_kwargs["action_dim"])
        self.obs_dim = int(net_kwargs["obs_dim"])
        # weights transposed once so the forward pass is x @ W (contiguous, no per-call .T)
        self.gate_w = np.ascontiguousarray(sd["trunk.gate.weight"].T)
        self.gate_b = sd["trunk.gate.bias"]
        self.body = [(np.ascontiguousarray(sd[f"trunk.body.{2 * i}.weight"].T), sd[f"trunk.body.{2 * i}.bias"])
                     for i in range(layers)]
        self.head_w = np.ascontiguousarray(sd["policy_head.weight"].T)
        self.head_b = sd["policy_head.bias"]
        if self.continuous:
            self.log_std = sd["log_std"]
            if mirror is not None:
                self.log_std = (0.5 * (self.log_std + self.log_std[list(mirror[1].perm)])).astype(np.float32)
            self.std = np.exp(self.log_std)

    @classmethod
    def from_state(cls, state: Mapping[str, Any]) -> "NumpyPolicyNet":
        """From a policy state (``minesar.nn.policy.make_policy_state``)."""
        return cls(state["state_dict"], state["net_kwargs"])

    def _head(self, x: np.ndarray) -> np.ndarray:
        h = x * _sigmoid(x @ self.gate_w + self.gate_b)
        for w, b in self.body:
            h = h @ w + b
            h = h * _sigmoid(h)  # SiLU
        return h @ self.head_w + self.head_b

    def head(self, x: np.ndarray) -> np.ndarray:
        """Policy head output ``[N, action_dim]`` for normalised obs ``[N, obs_dim]``:
        the Gaussian mean (continuous) or the logits (discrete)."""
        x = np.asarray(x, np.float32)
        if self.mirror is None:
            return self._head(x)
        obs_map, act_map = self.mirror
        n = x.shape[0]
        out = self._head(np.concatenate([x, obs_map(x)], axis=0))
        return (0.5 * (out[:n] + act_map(out[n:]))).astype(np.float32)

    def act(self, x: np.ndarray, rng: np.random.Generator, deterministic: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``(actions, logp)`` like ``ActorCritic.act``: continuous actions unclipped float32
        (the env clips), logp the joint log-prob (sum over dimensions); discrete int64."""
        out = self.head(x)
        n = out.shape[0]
        if self.continuous:
            mu = out
            if deterministic:
                a = mu
            else:
                a = mu + self.std * rng.standard_normal((n, self.action_dim), dtype=np.float32)
            z = (a - mu) / self.std
            logp = (-0.5 * z * z - self.log_std - _HALF_LOG_2PI).sum(-1)
            return a.astype(np.float32, copy=False), logp.astype(np.float32)
        logits = out - out.max(-1, keepdims=True)
        logz = np.log(np.exp(logits).sum(-1, keepdims=True))
        logprob = logits - logz
        if deterministic:
            a = logprob.argmax(-1)
        else:
            cdf = np.cumsum(np.exp(logprob), -1)
            u = rng.random((n, 1)) * cdf[:, -1:]
            a = np.minimum((cdf < u).sum(-1), self.action_dim - 1)
        a = a.astype(np.int64)
        return a, logprob[np.arange(n), a].astype(np.float32)
