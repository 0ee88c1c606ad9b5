"""The paper's network: a gated MLP trunk shared by a policy head and two value heads.

Paper, section IV: all observations concatenated, an input gate
``x * sigmoid(W x + b)``, then two fully connected hidden layers of 256; policy and
value share the trunk and have separate output layers.

Choices the paper leaves open (ours):
- activation SiLU (Swish), as in ML-Agents 0.28 which the paper trained with;
- orthogonal init (CleanRL): hidden sqrt(2), policy head 0.01, value heads 1.0;
- continuous policy: a Gaussian whose mean is the raw (tanh-free) head output and whose
  log-std is a learned state-independent vector (ML-Agents' default, init 0 = std 1). The
  env clips the sample to [-1, 1]; the log-prob is that of the unclipped sample;
- continuous entropy is the *mean* over action dimensions (ML-Agents'
  GaussianDistInstance.entropy), so the paper's beta means what it meant there;
  log-prob is the sum over dimensions (a proper joint density for the PPO ratio).

Ours, optional (``mirror``): a mirror-equivariant policy. The mine's training worlds are as likely
as their mirror images (``minesar.sim.mirror``), so the network is built to act in a mirrored
world as the mirror of what it does here: its policy output is the mean of the head at ``x`` and
the mirrored head at the mirrored ``x``, its values the mean of both. Exact by construction, no
new weights; it costs one more trunk pass per batch.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import torch
from torch import nn
from torch.distributions import Categorical, Distribution, Normal

from minesar.sim.mirror import MirrorMap, mirror_maps_of
from minesar.sim.spec import ActionSpec

VALUE_HEADS: tuple[str, str] = ("extrinsic", "curiosity")


def layer_init(layer: nn.Linear, gain: float = math.sqrt(2.0), bias: float = 0.0) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.constant_(layer.bias, bias)
    return layer


class GatedMLP(nn.Module):
    """``x * sigmoid(W x + b)`` followed by ``layers`` hidden layers of ``hidden`` units."""

    def __init__(self, in_dim: int, hidden: int = 256, layers: int = 2) -> None:
        super().__init__()
        if in_dim < 1 or hidden < 1 or layers < 1:
            raise ValueError(f"GatedMLP: in_dim={in_dim}, hidden={hidden}, layers={layers} must be >= 1")
        self.in_dim = in_dim
        self.out_dim = hidden
        self.gate = layer_init(nn.Linear(in_dim, in_dim), gain=1.0)
        body: list[nn.Module] = []
        width = in_dim
        for _ in range(layers):
            body += [layer_init(nn.Linear(width, hidden)), nn.SiLU()]
            width = hidden
        self.body = nn.Sequential(*body)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x * torch.sigmoid(self.gate(x)))

    @torch.no_grad()
    def zero_inputs(self, columns: Sequence[int]) -> None:
        """Zero every weight that reads the input ``columns`` (the gate's and the first layer's):
        the network's output does not depend on them, and while they are zero in the data their
        weights get no gradient and stay zero. When they start to carry values (the UAV's past
        frames at promotion) the function is unchanged at first and learns to use them."""
        cols = torch.as_tensor(list(columns), dtype=torch.long)
        if cols.numel() and (int(cols.min()) < 0 or int(cols.max()) >= self.in_dim):
            raise ValueError(f"GatedMLP.zero_inputs: columns must lie in [0, {self.in_dim}), got {list(columns)}")
        self.gate.weight[:, cols] = 0.0
        self.body[0].weight[:, cols] = 0.0


class ActorCritic(nn.Module):
    """Shared gated trunk; policy head; value heads ``VALUE_HEADS`` (extrinsic, curiosity).

    All inputs are *normalised* observations ``[N, obs_dim]``. Values are ``[N, 2]`` in
    the order of ``VALUE_HEADS``. ``mirror``: ``minesar.sim.mirror.mirror_maps(agent, obs_dim)`` for a
    mirror-equivariant network (the module docstring); its normalised inputs must come from a
    mirror-symmetric normaliser (``RunningMeanStd.update(x, mirror=...)``), so that mirroring
    commutes with normalising.
    """

    def __init__(
        self, obs_dim: int, action_spec: ActionSpec, hidden: int = 256, layers: int = 2, log_std_init: float = 0.0,
        mirror: tuple[MirrorMap, MirrorMap] | None = None,
    ) -> None:
        super().__init__()
        if action_spec.kind not in ("continuous", "discrete"):
            raise ValueError(f"ActorCritic: unknown action kind {action_spec.kind!r}")
        self.obs_dim = obs_dim
        self.action_spec = action_spec
        self.net_kwargs: dict[str, Any] = {
            "obs_dim": int(obs_dim),
            "action_kind": action_spec.kind,
            "action_dim": int(action_spec.dim),
            "hidden": int(hidden),
            "layers": int(layers),
        }
        self.mirror = mirror
        if mirror is not None:
            obs_map, act_map = mirror
            if obs_map.dim != obs_dim or act_map.dim != action_spec.dim:
                raise ValueError(f"ActorCritic: mirror maps of widths {obs_map.dim}/{act_map.dim}, "
                                 f"want {obs_dim}/{action_spec.dim}")
            self.net_kwargs["mirror"] = True
            # not in the state_dict: the maps are the agent's, rebuilt from net_kwargs
            self.register_buffer("obs_perm", torch.tensor(obs_map.perm, dtype=torch.long), persistent=False)
            self.register_buffer("obs_sign", torch.tensor(obs_map.sign, dtype=torch.float32), persistent=False)
            self.register_buffer("act_perm", torch.tensor(act_map.perm, dtype=torch.long), persistent=False)
            self.register_buffer("act_sign", torch.tensor(act_map.sign, dtype=torch.float32), persistent=False)
        self.trunk = GatedMLP(obs_dim, hidden, layers)
        self.policy_head = layer_init(nn.Linear(hidden, action_spec.dim), gain=0.01)
        if action_spec.is_continuous:
            self.log_std = nn.Parameter(torch.full((action_spec.dim,), float(log_std_init)))
        self.value_head = layer_init(nn.Linear(hidden, len(VALUE_HEADS)), gain=1.0)

    @classmethod
    def from_kwargs(cls, net_kwargs: dict[str, Any]) -> "ActorCritic":
        """Rebuild from ``net_kwargs`` (as stored in policy files and weights messages)."""
        spec = ActionSpec(str(net_kwargs["action_kind"]), int(net_kwargs["action_dim"]))
        obs_dim = int(net_kwargs["obs_dim"])
        mirror = mirror_maps_of(net_kwargs)
        return cls(obs_dim, spec, int(net_kwargs["hidden"]), int(net_kwargs["layers"]), mirror=mirror)

    def _mirrored(self, obs_norm: torch.Tensor) -> torch.Tensor:
        """``obs_norm`` stacked over its mirror image ``[2N, obs_dim]``: one trunk pass for both."""
        return torch.cat([obs_norm, obs_norm.index_select(-1, self.obs_perm) * self.obs_sign], dim=0)

    def _head_and_values(self, obs_norm: torch.Tensor, heads: str) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """The policy head's output and/or the values (``heads``: "pv", "p" or "v"), mirror-averaged."""
        if self.mirror is None:
            h = self.trunk(obs_norm)
            return (self.policy_head(h) if "p" in heads else None), (self.value_head(h) if "v" in heads else None)
        n = obs_norm.shape[0]
        h = self.trunk(self._mirrored(obs_norm))
        out = values = None
        if "p" in heads:
            o = self.policy_head(h)
            out = 0.5 * (o[:n] + o[n:].index_select(-1, self.act_perm) * self.act_sign)
        if "v" in heads:
            v = self.value_head(h)
            values = 0.5 * (v[:n] + v[n:])
        return out, values

    def _log_std(self) -> torch.Tensor:
        if self.mirror is None:
            return self.log_std
        return 0.5 * (self.log_std + self.log_std.index_select(0, self.act_perm))

    def _dist(self, out: torch.Tensor) -> Distribution:
        if self.action_spec.is_continuous:
            return Normal(out, self._log_std().exp().expand_as(out))
        return Categorical(logits=out)

    def policy_output(self, obs_norm: torch.Tensor) -> torch.Tensor:
        """The policy head's output: the Gaussian mean (continuous) or the logits (discrete)."""
        return self._head_and_values(obs_norm, "p")[0]

    def forward(self, obs_norm: torch.Tensor) -> tuple[Distribution, torch.Tensor]:
        out, values = self._head_and_values(obs_norm, "pv")
        return self._dist(out), values

    def dist(self, obs_norm: torch.Tensor) -> Distribution:
        return self._dist(self.policy_output(obs_norm))

    def values(self, obs_norm: torch.Tensor) -> torch.Tensor:
        return self._head_and_values(obs_norm, "v")[1]

    def log_prob(self, dist: Distribution, actions: torch.Tensor) -> torch.Tensor:
        """Joint log-prob ``[N]`` (summed over continuous dimensions)."""
        lp = dist.log_prob(actions)
        return lp.sum(-1) if self.action_spec.is_continuous else lp

    def entropy(self, dist: Distribution) -> torch.Tensor:
        """Entropy ``[N]``; mean over continuous dimensions (ML-Agents convention)."""
        ent = dist.entropy()
        return ent.mean(-1) if self.action_spec.is_continuous else ent

    @torch.no_grad()
    def act(self, obs_norm: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample (or take the mode): ``(action, logp, values)``; continuous actions unclipped."""
        dist, values = self(obs_norm)
        if deterministic:
            action = dist.mean if self.action_spec.is_continuous else dist.probs.argmax(-1)
        else:
            action = dist.sample()
        return action, self.log_prob(dist, action), values

    def evaluate(self, obs_norm: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(logp [N], entropy [N], values [N, 2])`` of given actions, with grad."""
        dist, values = self(obs_norm)
        return self.log_prob(dist, actions), self.entropy(dist), values
