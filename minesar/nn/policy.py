"""A trained policy as a file, and as the object actors, evaluation and export act with.

The policy state (in memory, what a weights message carries) is a plain dict::

    format_version  int, POLICY_FORMAT_VERSION
    agent           "uav" | "ugv"
    obs_dim         int (minesar.sim.spec.OBS_DIM[agent] per frame, times the frames a stacked run observes)
    action_spec     {"kind": "continuous" | "discrete", "dim": int}
    net_kwargs      ActorCritic.net_kwargs (obs_dim, action_kind, action_dim, hidden, layers)
    state_dict      {param name: np.ndarray} of the ActorCritic
    normalizer      RunningMeanStd.state_dict() (mean, var float64, count, clip)
    policy_version  int (learner update count that produced it)
    stage           int (1 or 2)
    metadata        dict of plain values

A policy file is ``torch.save`` of the same dict with numpy arrays carried as tensors
(``minesar.nn.serialize``), loaded with ``weights_only=True``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from minesar.nn.fast import NumpyPolicyNet, single_thread_blas
from minesar.nn.networks import ActorCritic
from minesar.nn.normalizer import RunningMeanStd
from minesar.nn.serialize import atomic_torch_save, from_safe, safe_torch_load, to_safe
from minesar.sim.history import allowed_obs_dims
from minesar.sim.spec import ACTION_SPECS, OBS_DIM, ActionSpec

POLICY_FORMAT_VERSION = 1
_REQUIRED = ("format_version", "agent", "obs_dim", "action_spec", "net_kwargs", "state_dict", "normalizer")


def make_policy_state(
    agent: str,
    model: ActorCritic,
    normalizer: RunningMeanStd,
    policy_version: int = 0,
    stage: int = 1,
    metadata: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The in-memory policy state (numpy arrays) of a model and its normaliser."""
    return {
        "format_version": POLICY_FORMAT_VERSION,
        "agent": agent,
        "obs_dim": int(model.obs_dim),
        "action_spec": {"kind": model.action_spec.kind, "dim": int(model.action_spec.dim)},
        "net_kwargs": dict(model.net_kwargs),
        "state_dict": {k: v.detach().cpu().numpy().copy() for k, v in model.state_dict().items()},
        "normalizer": normalizer.state_dict(),
        "policy_version": int(policy_version),
        "stage": int(stage),
        "metadata": dict(metadata or {}),
    }


def save_policy(path: str | Path, agent: str, model: ActorCritic, normalizer: RunningMeanStd, **meta: Any) -> Path:
    """Write a policy file atomically. ``policy_version`` and ``stage`` in ``meta`` are
    stored as fields; every other keyword goes into ``metadata``."""
    version = int(meta.pop("policy_version", 0))
    stage = int(meta.pop("stage", 1))
    state = make_policy_state(agent, model, normalizer, version, stage, meta)
    return atomic_torch_save(to_safe(state), path)


def save_policy_state(path: str | Path, state: Mapping[str, Any]) -> Path:
    """Write an in-memory policy state (`make_policy_state`'s form) as a policy file, atomically."""
    _check_state(state, None, str(path))
    return atomic_torch_save(to_safe(dict(state)), path)


def _check_state(state: Mapping[str, Any], agent: str | None, source: str) -> str:
    if not isinstance(state, Mapping):
        raise ValueError(f"{source}: not a policy (got {type(state).__name__})")
    missing = [k for k in _REQUIRED if k not in state]
    if missing:
        raise ValueError(f"{source}: not a policy, missing {missing}")
    if state["format_version"] != POLICY_FORMAT_VERSION:
        raise ValueError(
            f"{source}: policy format_version {state['format_version']!r}, this code reads {POLICY_FORMAT_VERSION}"
        )
    got = state["agent"]
    if got not in ACTION_SPECS:
        raise ValueError(f"{source}: unknown agent {got!r}")
    if agent is not None and got != agent:
        raise ValueError(f"{source}: policy is for agent {got!r}, expected {agent!r}")
    if int(state["obs_dim"]) not in allowed_obs_dims(got):
        raise ValueError(f"{source}: obs_dim {state['obs_dim']}, agent {got!r} observes {OBS_DIM[got]} per frame "
                         f"({list(allowed_obs_dims(got))} with its frames stacked)")
    spec = ACTION_SPECS[got]
    if (state["action_spec"].get("kind"), int(state["action_spec"].get("dim", -1))) != (spec.kind, spec.dim):
        raise ValueError(f"{source}: action_spec {state['action_spec']}, agent {got!r} has {spec}")
    return got


def check_state_dict(expected: Mapping[str, torch.Tensor], got: Any, source: str) -> None:
    """Refuse a state_dict that is not exactly ``expected``'s tensors (names, shapes, dtypes).

    ``torch.nn.Module.load_state_dict`` copies the tensors that fit before it raises about
    the others, which would leave a half-replaced network; checking first keeps the old
    weights intact when new ones are refused."""
    if not isinstance(got, Mapping):
        raise ValueError(f"{source}: state_dict is {type(got).__name__}, want a map of arrays")
    missing = [k for k in expected if k not in got]
    extra = [k for k in got if k not in expected]
    if missing or extra:
        raise ValueError(f"{source}: state_dict does not fit the network: missing {missing[:5]}, "
                         f"unexpected {[str(k)[:40] for k in extra][:5]}")
    for name, want in expected.items():
        a = got[name]
        shape = tuple(getattr(a, "shape", ()))
        if shape != tuple(want.shape):
            raise ValueError(f"{source}: {name} has shape {shape}, the network has {tuple(want.shape)}")
        dt = a.dtype if isinstance(a, torch.Tensor) else torch.as_tensor(np.asarray(a)).dtype
        if dt != want.dtype:
            raise ValueError(f"{source}: {name} has dtype {dt}, the network has {want.dtype}")


# Batches up to this size act through numpy (``minesar.nn.fast``): per-call torch overhead
# dominates there; larger batches (evaluation over many envs) go through torch.
NUMPY_MAX_BATCH = 256


class Policy:
    """Normalise with the shipped stats, run the actor-critic, return env actions.

    ``backend``: "auto" (numpy for batches up to NUMPY_MAX_BATCH, else torch), "numpy" or
    "torch". Both compute the same network; sampling draws from ``self.rng`` (numpy) or
    torch's global generator, so samples differ but follow the same distribution.
    """

    def __init__(
        self,
        agent: str,
        model: ActorCritic,
        normalizer: RunningMeanStd,
        policy_version: int = 0,
        stage: int = 1,
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        self.agent = agent
        self.model = model.eval()
        self.normalizer = normalizer
        self.policy_version = int(policy_version)
        self.stage = int(stage)
        self.metadata = dict(metadata or {})
        self.backend = "auto"
        self.rng = np.random.default_rng()
        self._fast = NumpyPolicyNet(self.model.state_dict(), self.model.net_kwargs)
        single_thread_blas()

    def seed(self, seed: int | None) -> None:
        """Seed the sampler of the numpy path (the torch path draws from torch's global RNG)."""
        self.rng = np.random.default_rng(seed)

    @property
    def action_spec(self) -> ActionSpec:
        return self.model.action_spec

    @classmethod
    def from_state(cls, state: Mapping[str, Any], agent: str | None = None, source: str = "policy state") -> "Policy":
        """Build from an in-memory policy state (``make_policy_state``, ``AgentTrainer.policy_state``)."""
        got = _check_state(state, agent, source)
        model = ActorCritic.from_kwargs(state["net_kwargs"])
        policy = cls(got, model, RunningMeanStd(int(state["obs_dim"])))
        policy.load_state(state, source)
        return policy

    def load_state(self, state: Mapping[str, Any], source: str = "policy state") -> None:
        """Replace weights, stats and version in place (same agent and network shape)."""
        _check_state(state, self.agent, source)
        if dict(state["net_kwargs"]) != self.model.net_kwargs:
            raise ValueError(f"{source}: net_kwargs {state['net_kwargs']} differ from {self.model.net_kwargs}")
        check_state_dict(self.model.state_dict(), state["state_dict"], source)
        tensors = {k: torch.as_tensor(np.asarray(v)) for k, v in state["state_dict"].items()}
        self.model.load_state_dict(tensors)
        self._fast = NumpyPolicyNet(state["state_dict"], self.model.net_kwargs)
        self.normalizer.load_state_dict(state["normalizer"])
        self.policy_version = int(state.get("policy_version", 0))
        self.stage = int(state.get("stage", 1))
        self.metadata = dict(state.get("metadata", {}))

    def _run(self, obs: np.ndarray, deterministic: bool) -> tuple[np.ndarray, np.ndarray, bool]:
        obs = np.asarray(obs, np.float32)
        single = obs.ndim == 1
        if obs.shape[-1] != self.model.obs_dim or obs.ndim not in (1, 2):
            raise ValueError(f"policy[{self.agent}]: obs shape {obs.shape}, want [{self.model.obs_dim}] or [N, {self.model.obs_dim}]")
        x_np = self.normalizer.normalize(obs.reshape(-1, self.model.obs_dim))
        if self.backend == "numpy" or (self.backend == "auto" and x_np.shape[0] <= NUMPY_MAX_BATCH):
            a, logp = self._fast.act(x_np, self.rng, deterministic)
            return a, logp, single
        x = torch.from_numpy(x_np)
        with torch.inference_mode():
            action, logp, _ = self.model.act(x, deterministic)
        a = action.numpy()
        a = a.astype(np.float32) if self.action_spec.is_continuous else a.astype(np.int64)
        return a, logp.numpy().astype(np.float32), single

    def act_with_logp(self, obs: np.ndarray, deterministic: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """For actors: ``(actions, logp)``; continuous actions are the *unclipped* sample
        (store these in the Segment; the env clips), ``logp`` its log-prob."""
        a, logp, single = self._run(obs, deterministic)
        return (a[0], logp[0]) if single else (a, logp)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Env actions for obs ``[D]`` or ``[N, D]``: float32 clipped to [-1, 1], or int64."""
        a, _, single = self._run(obs, deterministic)
        if self.action_spec.is_continuous:
            a = np.clip(a, -1.0, 1.0)
        return a[0] if single else a


def load_policy(path: str | Path, agent: str) -> Policy:
    """Load a policy file for ``agent``; a missing file, wrong agent or version raises."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"policy file not found: {path}")
    try:
        raw = safe_torch_load(path)
    except Exception as exc:  # corrupt file, not a torch file, unsafe pickle
        raise ValueError(f"{path}: not a readable policy file ({exc})") from exc
    return Policy.from_state(from_safe(raw), agent, source=str(path))
