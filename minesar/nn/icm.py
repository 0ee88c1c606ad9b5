"""Intrinsic curiosity module (Pathak et al. 2017), as in the paper and ML-Agents 0.28.

- encoder phi: gated MLP trunk -> ``encoding_size`` (128, paper) features;
- forward model f(phi(s), a) -> phi_hat(s'), a gated MLP like the trunk;
  discrete actions enter one-hot, continuous actions clipped to [-1, 1] (the action the
  env actually applied, which is what determines s');
- inverse model g(phi(s), phi(s')) -> a, a gated MLP like the trunk: cross-entropy over
  the discrete choices, MSE on the (clipped) continuous action;
- loss = 10 * (0.2 * L_forward + 0.8 * L_inverse) (ML-Agents), L_forward = batch mean of
  0.5 * ||phi_hat(s') - phi(s')||^2; the encoder is trained by both terms (paper, IV);
- intrinsic reward = strength * 0.5 * ||phi_hat(s') - phi(s')||^2 (sum over features).

Inputs are normalised observations (the learner normalises before calling).

Speed: s and s' go through the encoder in one call (``encode_pair``), and for the
intrinsic reward of a whole batch each distinct observation is encoded once
(``successor_index``): the same arithmetic per row, fewer rows and kernel calls.
"""
from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from minesar.nn.networks import GatedMLP, layer_init
from minesar.sim.spec import ActionSpec

FORWARD_WEIGHT = 0.2   # ML-Agents: beta in Pathak et al.
LOSS_MULTIPLIER = 10.0  # ML-Agents


class ICM(nn.Module):
    def __init__(
        self,
        obs_dim: int,
        action_spec: ActionSpec,
        hidden: int = 256,
        layers: int = 2,
        encoding_size: int = 128,
        strength: float = 0.02,
        input_index: Sequence[int] | None = None,
    ) -> None:
        super().__init__()
        self.action_spec = action_spec
        self.strength = float(strength)
        index = list(range(obs_dim)) if input_index is None else [int(i) for i in input_index]
        if not index or len(set(index)) != len(index) or min(index) < 0 or max(index) >= obs_dim:
            raise ValueError(f"ICM: input_index must name distinct features in [0, {obs_dim}), got {index}")
        # a plain attribute (not a buffer): checkpoints keep their keys, and the encoder's
        # weight shape already refuses a state saved with another number of inputs
        self.input_index: torch.Tensor | None = None if input_index is None else torch.tensor(index, dtype=torch.long)
        self.encoder = nn.Sequential(GatedMLP(len(index), hidden, layers), layer_init(nn.Linear(hidden, encoding_size), 1.0))
        self.forward_model = nn.Sequential(
            GatedMLP(encoding_size + action_spec.dim, hidden, layers), layer_init(nn.Linear(hidden, encoding_size), 1.0)
        )
        self.inverse_model = nn.Sequential(
            GatedMLP(2 * encoding_size, hidden, layers), layer_init(nn.Linear(hidden, action_spec.dim), 1.0)
        )

    def action_input(self, actions: torch.Tensor) -> torch.Tensor:
        """Actions as the forward model sees them: one-hot (discrete) or clipped (continuous)."""
        if self.action_spec.is_continuous:
            return actions.float().clamp(-1.0, 1.0)
        return F.one_hot(actions.long(), self.action_spec.dim).float()

    def _prediction_error(self, phi: torch.Tensor, phi_next: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``0.5 * ||phi_hat(s') - phi(s')||^2`` per sample, ``[N]``."""
        phi_hat = self.forward_model(torch.cat([phi, self.action_input(actions)], dim=-1))
        return 0.5 * (phi_hat - phi_next).pow(2).sum(-1)

    def encode(self, obs: torch.Tensor) -> torch.Tensor:
        """phi(s) from the features ``input_index`` picks."""
        if self.input_index is not None:
            obs = obs.index_select(-1, self.input_index.to(obs.device))
        return self.encoder(obs)

    def encode_pair(self, obs: torch.Tensor, next_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(phi(s), phi(s'))`` from one encoder pass over both (one set of kernel calls and
        one backward instead of two; rows are independent, so the result is the same)."""
        phi = self.encode(torch.cat([obs, next_obs], dim=0))
        return phi[: obs.shape[0]], phi[obs.shape[0]:]

    def losses(self, obs: torch.Tensor, next_obs: torch.Tensor, actions: torch.Tensor,
               fused: bool = True) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(total, forward, inverse)`` losses on a minibatch, with grad. ``fused=False``: the
        reference, one encoder call per input."""
        phi, phi_next = self.encode_pair(obs, next_obs) if fused else (self.encode(obs), self.encode(next_obs))
        return self.losses_from_features(phi, phi_next, actions)

    def losses_from_features(self, phi: torch.Tensor, phi_next: torch.Tensor,
                             actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The losses given the encodings (the encoder's graph stays attached)."""
        forward = self._prediction_error(phi, phi_next, actions).mean()
        pred = self.inverse_model(torch.cat([phi, phi_next], dim=-1))
        if self.action_spec.is_continuous:
            inverse = F.mse_loss(pred, self.action_input(actions))
        else:
            inverse = F.cross_entropy(pred, actions.long())
        total = LOSS_MULTIPLIER * (FORWARD_WEIGHT * forward + (1.0 - FORWARD_WEIGHT) * inverse)
        return total, forward, inverse

    @torch.no_grad()
    def intrinsic_reward(self, obs: torch.Tensor, next_obs: torch.Tensor, actions: torch.Tensor,
                         next_index: torch.Tensor | None = None) -> torch.Tensor:
        """``strength * 0.5 * ||phi_hat(s') - phi(s')||^2``, ``[N]``, no grad.

        ``next_index`` (from ``successor_index``): ``next_obs`` then holds only the
        successors that are not already rows of ``obs`` and ``next_index[t]`` is the row of
        ``cat(obs, next_obs)`` that is s'_t, so each distinct observation is encoded once
        (in a trajectory s'_t is s_{t+1} except where an episode or segment ends)."""
        if next_index is None:
            return self.strength * self._prediction_error(self.encode(obs), self.encode(next_obs), actions)
        phi_all = self.encode(torch.cat([obs, next_obs], dim=0))
        return self.strength * self._prediction_error(phi_all[: obs.shape[0]], phi_all[next_index], actions)

    @torch.no_grad()
    def predict_action(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """The inverse model's guess: class index (discrete) or action vector (continuous)."""
        pred = self.inverse_model(torch.cat([self.encode(obs), self.encode(next_obs)], dim=-1))
        return pred if self.action_spec.is_continuous else pred.argmax(-1)


def successor_index(obs: torch.Tensor, next_obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(extra, next_index)`` so that ``cat(obs, next_obs[extra])[next_index] == next_obs``.

    A row of ``next_obs`` equal (bit for bit) to the following row of ``obs`` is taken from
    ``obs``; only the others (episode and segment ends) are kept in ``extra``. Row-wise
    networks (encoder, value function) then run on about N + ends rows instead of 2N.
    """
    n = obs.shape[0]
    same = torch.zeros(n, dtype=torch.bool, device=obs.device)
    if n > 1:
        same[:-1] = (next_obs[:-1] == obs[1:]).all(dim=1)
    extra = torch.nonzero(~same).flatten()
    next_index = torch.arange(1, n + 1, device=obs.device)
    next_index[extra] = n + torch.arange(extra.numel(), device=obs.device)
    return extra, next_index
