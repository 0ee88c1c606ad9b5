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
"""
from __future__ import annotations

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
    ) -> None:
        super().__init__()
        self.action_spec = action_spec
        self.strength = float(strength)
        self.encoder = nn.Sequential(GatedMLP(obs_dim, hidden, layers), layer_init(nn.Linear(hidden, encoding_size), 1.0))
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

    def losses(self, obs: torch.Tensor, next_obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(total, forward, inverse)`` losses on a minibatch, with grad."""
        phi, phi_next = self.encoder(obs), self.encoder(next_obs)
        forward = self._prediction_error(phi, phi_next, actions).mean()
        pred = self.inverse_model(torch.cat([phi, phi_next], dim=-1))
        if self.action_spec.is_continuous:
            inverse = F.mse_loss(pred, self.action_input(actions))
        else:
            inverse = F.cross_entropy(pred, actions.long())
        total = LOSS_MULTIPLIER * (FORWARD_WEIGHT * forward + (1.0 - FORWARD_WEIGHT) * inverse)
        return total, forward, inverse

    @torch.no_grad()
    def intrinsic_reward(self, obs: torch.Tensor, next_obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``strength * 0.5 * ||phi_hat(s') - phi(s')||^2``, ``[N]``, no grad."""
        return self.strength * self._prediction_error(self.encoder(obs), self.encoder(next_obs), actions)

    @torch.no_grad()
    def predict_action(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """The inverse model's guess: class index (discrete) or action vector (continuous)."""
        pred = self.inverse_model(torch.cat([self.encoder(obs), self.encoder(next_obs)], dim=-1))
        return pred if self.action_spec.is_continuous else pred.argmax(-1)
