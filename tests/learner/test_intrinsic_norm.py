"""Curiosity on a fixed scale: the forward filter, the std division, and the trainer's use of it."""
import dataclasses

import numpy as np
import pytest
import torch

from learner.config import default_config
from learner.intrinsic_norm import IntrinsicRewardNormalizer, forward_filtered_returns
from learner.ppo import AgentTrainer
from minesar.nn.policy import Policy
from minesar.segment import Segment
from minesar.sim.spec import OBS_DIM

torch.set_num_threads(1)


def test_forward_filter_restarts_at_segments_and_terminations():
    r = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 3.0])
    term = np.array([False, True, False, False, False, False])
    out = forward_filtered_returns(r, [3, 3], term, gamma=0.5)
    # segment 1: 1, 1.5 (terminated: restart), 1; segment 2 starts from 0: 2, 3, 4.5
    np.testing.assert_allclose(out, [1.0, 1.5, 1.0, 2.0, 3.0, 4.5])
    with pytest.raises(ValueError, match="lengths sum to 5"):
        forward_filtered_returns(r, [2, 3], term, 0.5)


def test_normalised_reward_does_not_depend_on_the_error_scale():
    """The point of the division: an ICM error 100 times smaller gives the same reward."""
    rng = np.random.default_rng(0)
    r = rng.exponential(size=640)
    term = np.zeros(640, bool)
    big, small = IntrinsicRewardNormalizer(0.99), IntrinsicRewardNormalizer(0.99)
    for _ in range(3):
        a = big.normalize(r, [64] * 10, term)
        b = small.normalize(r * 1e-2, [64] * 10, term)
    np.testing.assert_allclose(a, b, rtol=1e-4)
    # unit std of the filtered return
    returns = forward_filtered_returns(a, [64] * 10, term, 0.99)
    assert returns.std() == pytest.approx(1.0, rel=0.05)


def _segments(agent: str, policy: Policy, rng: np.random.Generator, n_seg: int = 4, t: int = 64) -> list[Segment]:
    segs = []
    for _ in range(n_seg):
        obs = rng.normal(size=(t, OBS_DIM[agent])).astype(np.float32)
        a, logp = policy.act_with_logp(obs)
        nxt = obs + rng.normal(scale=0.1, size=obs.shape).astype(np.float32)
        term = np.zeros(t, bool)
        term[-1] = True
        segs.append(Segment(agent, obs, a, logp, rng.normal(size=t).astype(np.float32) * 1000, term,
                            np.zeros(t, bool), nxt))
    return segs


def _trainer(strength: float, **kw) -> AgentTrainer:
    base = default_config()
    cfg = dataclasses.replace(base.agents["uav"], curiosity_normalize=True, curiosity_strength=strength,
                              buffer_size=256, batch_size=128, num_epoch=1, **kw)
    return AgentTrainer("uav", cfg, base)


def test_trainer_curiosity_reward_scales_with_strength_not_with_error():
    """With curiosity_normalize the reward the curiosity head learns is strength(t) times a
    unit-scale signal: the ICM error's size drops out, the (scheduled) strength does not."""
    rng = np.random.default_rng(0)
    err = rng.exponential(size=256)
    batch = {"lengths": [64] * 4, "terminated": np.zeros(256, bool)}
    a, b = _trainer(0.5), _trainer(0.5)
    np.testing.assert_allclose(a._curiosity_rewards(err, batch, 0.5), b._curiosity_rewards(err * 1e-2, batch, 0.5),
                               rtol=1e-4)
    fresh_a, fresh_c = _trainer(0.5), _trainer(0.5)
    np.testing.assert_allclose(fresh_c._curiosity_rewards(err, batch, 2.0),
                               4 * fresh_a._curiosity_rewards(err, batch, 0.5), rtol=1e-9)
    # the paper's path: strength x error x reward_scale, scaled by the schedule's fraction
    base = default_config()
    paper = AgentTrainer("uav", base.agents["uav"], base)
    np.testing.assert_allclose(paper._curiosity_rewards(err, batch, 0.02), err * base.reward_scale)
    np.testing.assert_allclose(paper._curiosity_rewards(err, batch, 0.01), err * base.reward_scale / 2)


def test_update_reports_each_signal_s_advantage_std():
    rng = np.random.default_rng(0)
    t = _trainer(1.0)
    stats = t.update(_segments("uav", Policy.from_state(t.policy_state()), rng), 256)
    assert stats["advantage_std_curiosity"] > 0 and stats["advantage_std_extrinsic"] > 0
    assert stats["curiosity_strength"] == 1.0


def test_normaliser_state_travels_with_the_checkpoint():
    rng = np.random.default_rng(1)
    t = _trainer(1.0, curiosity_schedule="linear")
    t.update(_segments("uav", Policy.from_state(t.policy_state()), rng), 256)
    state = t.state_dict()
    assert state["intrinsic_norm"]["count"] == 256
    fresh = _trainer(1.0, curiosity_schedule="linear")
    fresh.load_state_dict(state)
    assert fresh.intrinsic_norm is not None
    assert fresh.intrinsic_norm.returns.var == pytest.approx(t.intrinsic_norm.returns.var)
    assert fresh.intrinsic_norm.returns.count == 256
