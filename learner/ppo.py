"""PPO2 + ICM for one agent: the update as a function of a batch of segments.

One ``AgentTrainer`` per agent. ``update(segments, env_steps_total)`` does, in order
(ML-Agents 0.28 PPO where the paper is silent):

1. update the observation normaliser with the batch's ``obs``; normalise obs/next_obs;
2. values of obs and next_obs from both heads; intrinsic reward from the ICM (curiosity
   enabled) = ``curiosity_strength * 0.5 * ||phi_hat(s') - phi(s')||^2``;
3. rewards: extrinsic * extrinsic_strength * reward_scale, intrinsic * reward_scale;
4. GAE per signal with its own gamma (``learner.gae``), returns = A + V_old per head;
5. advantage = mean of the signals' advantages (only extrinsic if curiosity is off),
   normalised over the whole batch (ML-Agents);
6. ``num_epoch`` passes over random minibatches: clipped surrogate with the actor's
   recorded log-probs, clipped value loss per head (clip range epsilon), entropy bonus
   beta, loss = policy + 0.5 * value - beta * entropy, grad-norm clip, Adam; the ICM is
   trained on the same minibatch with its own Adam at ``curiosity_learning_rate``.

learning rate, beta and epsilon follow their schedules over ``max_steps`` env steps
(``learner.schedule``); the curiosity learning rate is constant (ML-Agents).
"""
from __future__ import annotations

import copy
from typing import Any, Mapping, Sequence

import numpy as np
import torch
from torch import nn

from learner.config import AgentConfig, TrainerConfig
from learner.gae import gae_flat
from learner.intrinsic_norm import IntrinsicRewardNormalizer
from learner.schedule import BETA_FLOOR, EPSILON_FLOOR, LR_FLOOR, decayed
from minesar.nn.icm import ICM, successor_index
from minesar.nn.networks import ActorCritic
from minesar.sim.mirror import mirror_maps
from minesar.nn.normalizer import RunningMeanStd
from minesar.nn.policy import make_policy_state
from minesar.segment import Segment
from minesar.sim.history import HISTORY_AGENTS, past_frame_columns
from minesar.sim.spec import ACTION_SPECS, AGENTS, OBS_DIM, OBS_SLICES

VALUE_LOSS_COEF = 0.5  # ML-Agents
# Adam as one fused kernel per step instead of several ops per parameter tensor: the same
# update rule to float rounding (tests/learner/test_fast_update.py), fewer passes over the weights.
FUSED_ADAM = True
ADAM_EPS = 1e-5        # CleanRL; ML-Agents uses torch's default 1e-8 (no difference that matters)


def curiosity_input_index(agent: str, inputs: str, frames: int = 1) -> list[int] | None:
    """The observation features the agent's ICM sees (``AgentConfig.curiosity_inputs``); None =
    all of them. Of a stacked observation (``frames`` > 1) it sees the present frame only: its
    forward model predicts one step ahead, which the older frames say nothing more about."""
    if inputs == "observation":
        return None if frames == 1 else list(range(OBS_DIM[agent]))
    if inputs == "without_prev_action":
        drop = OBS_SLICES[agent]["prev_action"]
        return [i for i in range(OBS_DIM[agent]) if not drop.start <= i < drop.stop]
    raise ValueError(f"curiosity_inputs: {inputs!r} is not 'observation' or 'without_prev_action'")


def clipped_surrogate_loss(logp: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor, epsilon: float) -> torch.Tensor:
    """``-mean(min(ratio * A, clip(ratio, 1 - eps, 1 + eps) * A))``, ratio = exp(logp - old_logp)."""
    ratio = torch.exp(logp - old_logp)
    return -torch.min(ratio * adv, ratio.clamp(1.0 - epsilon, 1.0 + epsilon) * adv).mean()


def clipped_value_loss(values: torch.Tensor, old_values: torch.Tensor, returns: torch.Tensor, epsilon: float | None) -> torch.Tensor:
    """``mean(max((v - R)^2, (v_old + clip(v - v_old, -eps, eps) - R)^2))`` over all entries
    (= mean over heads of each head's loss); ``epsilon=None``: plain ``mean((v - R)^2)``."""
    loss = (values - returns).pow(2)
    if epsilon is not None:
        clipped = old_values + (values - old_values).clamp(-epsilon, epsilon)
        loss = torch.max(loss, (clipped - returns).pow(2))
    return loss.mean()


def _concat(segments: Sequence[Segment], agent: str, obs_dim: int | None = None) -> dict[str, np.ndarray]:
    if not segments:
        raise ValueError(f"update[{agent}]: no segments")
    for seg in segments:
        if seg.agent != agent:
            raise ValueError(f"update[{agent}]: got a segment of agent {seg.agent!r}")
        seg.validate(obs_dim)
    names = ("obs", "next_obs", "actions", "logp", "rewards", "terminated", "truncated")
    out = {n: np.concatenate([getattr(s, n) for s in segments]) for n in names}
    out["lengths"] = np.array([len(s) for s in segments])
    return out


class AgentTrainer:
    """PPO2-ICM for one agent. ``fast=False`` runs the reference computation (every network
    on obs and next_obs separately, unfused ICM encoder, per-tensor Adam): the same update,
    kept for the tests and benchmarks that compare the fast path against it."""

    def __init__(self, agent: str, agent_cfg: AgentConfig, global_cfg: TrainerConfig, device: str | torch.device = "cpu",
                 fast: bool = True) -> None:
        if agent not in ACTION_SPECS:
            raise ValueError(f"AgentTrainer: unknown agent {agent!r}")
        self.agent = agent
        self.fast = fast
        self.cfg = agent_cfg
        self.global_cfg = global_cfg
        self.device = torch.device(device)
        self.spec = ACTION_SPECS[agent]
        # the run's observation width: one frame, or the UAV's stacked frames (env.uav_history_steps)
        obs_dim = self.obs_dim = global_cfg.env.obs_dims()[agent]
        frames = obs_dim // OBS_DIM[agent]
        seed = int(global_cfg.seed) * 1000 + AGENTS.index(agent)
        # Initialise from the config's seed, whatever the global torch RNG holds.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            # mirror_symmetric: the policy acts in a mirrored world as the mirror of what it does here
            # (minesar.sim.mirror), and the normaliser's statistics are kept mirror-symmetric for it
            self.mirror = mirror_maps(agent, obs_dim) if agent_cfg.mirror_symmetric else None
            self.model = ActorCritic(obs_dim, self.spec, agent_cfg.hidden_units, agent_cfg.num_layers,
                                     log_std_init=agent_cfg.init_log_std, mirror=self.mirror).to(self.device)
            self.icm: ICM | None = None
            if agent_cfg.curiosity_enabled:
                self.icm = ICM(obs_dim, self.spec, agent_cfg.hidden_units, agent_cfg.num_layers,
                               agent_cfg.curiosity_encoding_size, agent_cfg.curiosity_strength,
                               input_index=curiosity_input_index(agent, agent_cfg.curiosity_inputs,
                                                                 frames)).to(self.device)
        # a history that starts at promotion (env.uav_history_from_stage): the past frames are zeros
        # until then and the weights that read them start at zero, so stage 1 learns a one-frame
        # policy and promotion changes nothing until the past frames' weights have learned
        self.past_columns = (past_frame_columns(agent, tuple(global_cfg.env.uav_history_steps))
                             if agent in HISTORY_AGENTS and global_cfg.env.history_blank(1) else range(0))
        if self.past_columns:
            self.model.trunk.zero_inputs(self.past_columns)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=agent_cfg.learning_rate, eps=ADAM_EPS,
                                          **self._adam_kw())
        self.icm_optimizer = (
            torch.optim.Adam(self.icm.parameters(), lr=agent_cfg.curiosity_learning_rate, **self._adam_kw())
            if self.icm is not None else None
        )
        self.normalizer = RunningMeanStd(obs_dim)
        self.intrinsic_norm = (IntrinsicRewardNormalizer(agent_cfg.curiosity_gamma)
                               if agent_cfg.curiosity_enabled and agent_cfg.curiosity_normalize else None)
        self.generator = torch.Generator().manual_seed(seed)  # minibatch order
        self.updates = 0

    def begin_stage(self, stage: int) -> None:
        """The learner promoted the run to ``stage``. Where the past frames start to be seen then,
        their normaliser statistics start as the present frame's (a frame's distribution does not
        depend on its age), not stage 1's zeros, which would scale the first real frames by 1e4."""
        if not self.past_columns or self.global_cfg.env.history_blank(stage):
            return
        frame = OBS_DIM[self.agent]
        for start in range(frame, self.obs_dim, frame):
            self.normalizer.mean[start:start + frame] = self.normalizer.mean[:frame]
            self.normalizer.var[start:start + frame] = self.normalizer.var[:frame]

    def _adam_kw(self) -> dict[str, bool]:
        # fused Adam exists for CPU and CUDA tensors; anything else takes torch's default
        return {"fused": True} if FUSED_ADAM and self.fast and self.device.type in ("cpu", "cuda") else {}

    # --- schedules ---------------------------------------------------------------------
    def hyperparameters(self, env_steps_total: int) -> dict[str, float]:
        c, n = self.cfg, self.global_cfg.max_steps
        return {
            "learning_rate": decayed(c.learning_rate_schedule, c.learning_rate, LR_FLOOR, env_steps_total, n),
            "beta": decayed(c.beta_schedule, c.beta, BETA_FLOOR, env_steps_total, n),
            "epsilon": decayed(c.epsilon_schedule, c.epsilon, EPSILON_FLOOR, env_steps_total, n),
            "curiosity_strength": decayed(c.curiosity_schedule, c.curiosity_strength, 0.0, env_steps_total, n),
        }

    def _tensor(self, x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, device=self.device)

    def _batch_passes(self, obs: torch.Tensor, next_obs: torch.Tensor,
                      actions: torch.Tensor) -> tuple[torch.Tensor, np.ndarray, np.ndarray | None]:
        """V(s) [N, 2] (tensor), V(s') [N, 2] and the intrinsic reward [N] (numpy), no grad.
        Fast path: each distinct observation goes through each network once (s'_t is s_{t+1}
        except at episode and segment ends); reference: every network on obs and next_obs."""
        if not self.fast:
            old_values = self.model.values(obs)
            next_values = self.model.values(next_obs).cpu().numpy()
            intrinsic = self.icm.intrinsic_reward(obs, next_obs, actions).cpu().numpy() if self.icm is not None else None
            return old_values, next_values, intrinsic
        extra, next_index = successor_index(obs, next_obs)
        succ = next_obs[extra]
        v_all = self.model.values(torch.cat([obs, succ], dim=0))
        intrinsic = (self.icm.intrinsic_reward(obs, succ, actions, next_index).cpu().numpy()
                     if self.icm is not None else None)
        return v_all[: obs.shape[0]], v_all[next_index].cpu().numpy(), intrinsic

    # --- the update --------------------------------------------------------------------
    def update(self, segments: Sequence[Segment], env_steps_total: int) -> dict[str, float]:
        c = self.cfg
        b = _concat(segments, self.agent, self.obs_dim)
        n = int(b["obs"].shape[0])
        hp = self.hyperparameters(env_steps_total)
        for group in self.optimizer.param_groups:
            group["lr"] = hp["learning_rate"]
        eps = hp["epsilon"]

        self.normalizer.update(b["obs"], mirror=self.mirror[0] if self.mirror else None)
        obs = self._tensor(self.normalizer.normalize(b["obs"]))
        next_obs = self._tensor(self.normalizer.normalize(b["next_obs"]))
        actions = self._tensor(b["actions"])
        old_logp = self._tensor(b["logp"])

        with torch.no_grad():
            old_values, next_values, intrinsic = self._batch_passes(obs, next_obs, actions)
        ov = old_values.cpu().numpy()

        scale = self.global_cfg.reward_scale
        flags = (b["terminated"], b["truncated"], b["lengths"])
        r_ext = b["rewards"].astype(np.float64) * c.extrinsic_strength * scale
        adv_e, ret_e = gae_flat(r_ext, ov[:, 0], next_values[:, 0], *flags, gamma=c.extrinsic_gamma, lam=c.lambd)
        if intrinsic is not None:
            adv_c, ret_c = gae_flat(self._curiosity_rewards(intrinsic, b, hp["curiosity_strength"]), ov[:, 1], next_values[:, 1], *flags, gamma=c.curiosity_gamma, lam=c.lambd)
            adv = (adv_e + adv_c) / 2.0
            signal_std = {"advantage_std_extrinsic": float(adv_e.std()), "advantage_std_curiosity": float(adv_c.std())}
            returns = np.stack([ret_e, ret_c], axis=1)
        else:
            adv = adv_e
            signal_std = {"advantage_std_extrinsic": float(adv_e.std())}
            returns = np.stack([ret_e, ov[:, 1]], axis=1)  # curiosity head unused
        heads = slice(0, 2) if intrinsic is not None else slice(0, 1)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        adv_t = self._tensor(adv.astype(np.float32))
        ret_t = self._tensor(returns.astype(np.float32))

        sums: dict[str, float] = dict.fromkeys(
            ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction", "icm_forward_loss", "icm_inverse_loss"), 0.0)
        n_mb = max(1, -(-n // c.batch_size))  # ceil: near-equal minibatches cover every sample
        steps = 0
        self.model.train()
        for _ in range(c.num_epoch):
            perm = torch.randperm(n, generator=self.generator).to(self.device)
            for idx in torch.tensor_split(perm, n_mb):
                logp, entropy, values = self.model.evaluate(obs[idx], actions[idx])
                pg_loss = clipped_surrogate_loss(logp, old_logp[idx], adv_t[idx], eps)
                v_loss = clipped_value_loss(values[:, heads], old_values[idx, heads], ret_t[idx, heads],
                                            eps if c.value_clip else None)
                ent = entropy.mean()
                loss = pg_loss + VALUE_LOSS_COEF * v_loss - hp["beta"] * ent
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(self.model.parameters(), c.max_grad_norm)
                self.optimizer.step()

                with torch.no_grad():
                    logratio = logp - old_logp[idx]
                    ratio = logratio.exp()
                    sums["approx_kl"] += float(((ratio - 1.0) - logratio).mean())
                    sums["clip_fraction"] += float(((ratio - 1.0).abs() > eps).float().mean())
                sums["policy_loss"] += pg_loss.item()
                sums["value_loss"] += v_loss.item()
                sums["entropy"] += ent.item()

                if self.icm is not None and self.icm_optimizer is not None:
                    icm_loss, fwd, inv = self.icm.losses(obs[idx], next_obs[idx], actions[idx], fused=self.fast)
                    self.icm_optimizer.zero_grad(set_to_none=True)
                    icm_loss.backward()
                    self.icm_optimizer.step()
                    sums["icm_forward_loss"] += fwd.item()
                    sums["icm_inverse_loss"] += inv.item()
                steps += 1
        self.updates += 1

        stats = {k: v / steps for k, v in sums.items()}
        stats.update(
            intrinsic_reward_mean=float(intrinsic.mean()) if intrinsic is not None else 0.0,
            extrinsic_reward_mean=float(b["rewards"].mean()),
            learning_rate=hp["learning_rate"],
            beta=hp["beta"],
            curiosity_strength=hp["curiosity_strength"],
            **signal_std,
            epsilon=eps,
            samples=float(n),
            update=float(self.updates),
        )
        return stats

    def _curiosity_rewards(self, intrinsic: np.ndarray, b: Mapping[str, Any], strength: float) -> np.ndarray:
        """The ICM's reward as the curiosity head learns it: ``intrinsic`` (strength x error) x
        reward_scale (the paper), or divided by its running return std and x ``strength``
        (``curiosity_normalize``); a schedule scales it by strength(t) / strength(0)."""
        c = self.cfg
        if self.intrinsic_norm is not None:
            return self.intrinsic_norm.normalize(intrinsic, b["lengths"], b["terminated"]) * strength
        factor = strength / c.curiosity_strength if c.curiosity_strength > 0 else 0.0
        return intrinsic * self.global_cfg.reward_scale * factor

    # --- what actors need ----------------------------------------------------------------
    @property
    def policy_version(self) -> int:
        return self.updates

    def policy_state(self, stage: int = 1) -> dict[str, Any]:
        """Network kwargs, actor-critic weights (numpy), normaliser stats, version, stage;
        ``minesar.nn.Policy.from_state`` consumes it."""
        return make_policy_state(self.agent, self.model, self.normalizer, self.policy_version, stage)

    # --- checkpointing ---------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything an update depends on (copies, safe to keep while training goes on)."""
        clone = lambda sd: {k: v.detach().clone().cpu() for k, v in sd.items()}  # noqa: E731
        return {
            "agent": self.agent,
            "model": clone(self.model.state_dict()),
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),
            "icm": clone(self.icm.state_dict()) if self.icm is not None else None,
            "icm_optimizer": copy.deepcopy(self.icm_optimizer.state_dict()) if self.icm_optimizer is not None else None,
            "normalizer": self.normalizer.state_dict(),
            "intrinsic_norm": self.intrinsic_norm.state_dict() if self.intrinsic_norm is not None else None,
            "generator": self.generator.get_state().clone(),
            "updates": self.updates,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        if state["agent"] != self.agent:
            raise ValueError(f"AgentTrainer[{self.agent}]: state is for agent {state['agent']!r}")
        if (state["icm"] is None) != (self.icm is None):
            raise ValueError(f"AgentTrainer[{self.agent}]: curiosity_enabled differs from the saved state")
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.icm is not None and self.icm_optimizer is not None:
            self.icm.load_state_dict(state["icm"])
            self.icm_optimizer.load_state_dict(state["icm_optimizer"])
        self.normalizer.load_state_dict(state["normalizer"])
        if self.intrinsic_norm is not None and state.get("intrinsic_norm") is not None:
            self.intrinsic_norm.load_state_dict(state["intrinsic_norm"])
        self.generator.set_state(state["generator"])
        self.updates = int(state["updates"])
