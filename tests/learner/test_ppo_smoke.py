"""AgentTrainer.update improves a one-step bandit, for the continuous and the discrete agent."""
import dataclasses

import numpy as np
import pytest
import torch

from learner.config import default_config
from learner.ppo import AgentTrainer
from minesar.nn.policy import Policy
from minesar.segment import Segment
from minesar.sim.spec import OBS_DIM

torch.set_num_threads(1)

TARGET = np.array([0.6, -0.6, 0.4, -0.4], np.float32)
GOOD = 5


def reward(agent: str, actions: np.ndarray) -> np.ndarray:
    """Paper-sized rewards: O(1000)."""
    if agent == "uav":
        return (-1000.0 * ((np.clip(actions, -1, 1) - TARGET) ** 2).sum(-1)).astype(np.float32)
    return np.where(actions == GOOD, 1000.0, 0.0).astype(np.float32)


def bandit_obs(agent: str, n: int) -> np.ndarray:
    """One state (a bandit): every observation is the same vector."""
    return np.tile(np.linspace(-1, 1, OBS_DIM[agent], dtype=np.float32), (n, 1))


def collect(agent: str, policy: Policy, rng: np.random.Generator, n_seg: int, t: int) -> list[Segment]:
    """Segments of one-step episodes (every step terminated)."""
    segs = []
    for _ in range(n_seg):
        obs = bandit_obs(agent, t)
        a, logp = policy.act_with_logp(obs)
        next_obs = obs + rng.normal(scale=0.1, size=obs.shape).astype(np.float32)
        segs.append(Segment(agent, obs, a, logp, reward(agent, a), np.ones(t, bool), np.zeros(t, bool), next_obs))
    return segs


@pytest.mark.parametrize("agent", ["uav", "ugv"])
def test_update_improves_bandit(agent):
    base = default_config()
    cfg = dataclasses.replace(base.agents[agent], learning_rate=1e-3, buffer_size=1024, batch_size=256, num_epoch=4)
    trainer = AgentTrainer(agent, cfg, base)
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    eval_obs = bandit_obs(agent, 512)

    def score() -> tuple[float, float]:
        pol = Policy.from_state(trainer.policy_state())
        sampled = float(reward(agent, pol.act(eval_obs)).mean())
        greedy = float(reward(agent, pol.act(eval_obs, deterministic=True)).mean())
        return sampled, greedy

    s0, g0 = score()
    steps = 0
    for _ in range(12):
        segs = collect(agent, Policy.from_state(trainer.policy_state()), rng, 16, 64)
        steps += 1024
        stats = trainer.update(segs, steps)
        assert all(np.isfinite(v) for v in stats.values()), stats
    s1, g1 = score()
    assert stats["samples"] == 1024 and stats["update"] == 12
    assert stats["intrinsic_reward_mean"] > 0 and stats["icm_inverse_loss"] > 0
    if agent == "uav":
        # starts near -3170 (std 1 around 0); the policy's mean return must rise a lot
        assert s1 > s0 + 1000, (s0, s1)
    else:
        # uniform start: 1000 / 8 = 125
        assert s1 > s0 + 200, (s0, s1)
        assert g1 == 1000.0, g1


def test_ppo2_baseline_without_curiosity_runs():
    base = default_config()
    cfg = dataclasses.replace(base.agents["ugv"], curiosity_enabled=False, buffer_size=256, batch_size=128, num_epoch=1)
    trainer = AgentTrainer("ugv", cfg, base)
    assert trainer.icm is None
    segs = collect("ugv", Policy.from_state(trainer.policy_state()), np.random.default_rng(0), 4, 64)
    stats = trainer.update(segs, 256)
    assert stats["intrinsic_reward_mean"] == 0.0 and stats["icm_forward_loss"] == 0.0


def test_update_rejects_foreign_segments():
    base = default_config()
    trainer = AgentTrainer("uav", base.agents["uav"], base)
    segs = collect("ugv", Policy.from_state(AgentTrainer("ugv", base.agents["ugv"], base).policy_state()),
                   np.random.default_rng(0), 1, 8)
    with pytest.raises(ValueError, match="agent 'ugv'"):
        trainer.update(segs, 0)
    with pytest.raises(ValueError, match="no segments"):
        trainer.update([], 0)


def test_schedules_decay_linearly_to_floors():
    base = dataclasses.replace(default_config(), max_steps=1000)
    t = AgentTrainer("uav", base.agents["uav"], base)
    h0, hmid, hend = t.hyperparameters(0), t.hyperparameters(500), t.hyperparameters(5000)
    assert h0 == pytest.approx({"learning_rate": 3e-4, "beta": 0.03, "epsilon": 0.2, "curiosity_strength": 0.02})
    assert hmid["learning_rate"] == pytest.approx((3e-4 - 1e-10) / 2 + 1e-10)
    assert hmid["epsilon"] == pytest.approx(0.15)
    # the paper's curiosity strength is constant; curiosity_schedule linear takes it to 0
    assert hend == pytest.approx({"learning_rate": 1e-10, "beta": 1e-5, "epsilon": 0.1, "curiosity_strength": 0.02})
    lin = AgentTrainer("uav", dataclasses.replace(base.agents["uav"], curiosity_schedule="linear"), base)
    assert lin.hyperparameters(500)["curiosity_strength"] == pytest.approx(0.01)
    assert lin.hyperparameters(5000)["curiosity_strength"] == 0.0
    const = dataclasses.replace(base.agents["uav"], learning_rate_schedule="constant", beta_schedule="constant",
                                epsilon_schedule="constant")
    assert AgentTrainer("uav", const, base).hyperparameters(900) == pytest.approx(h0)
