"""A run whose UAV observes stacked frames trains on them: its networks take the stacked width,
its curiosity sees the present frame, and a segment of another width is refused."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from learner.config import default_config
from learner.ppo import AgentTrainer, curiosity_input_index
from minesar.nn.policy import Policy
from minesar.segment import Segment
from minesar.sim.env_config import EnvConfig
from minesar.sim.spec import OBS_DIM, OBS_SLICES

torch.set_num_threads(1)


def stacked_trainer(ages=(0, 10, 20)):
    cfg = default_config()
    cfg.env = EnvConfig.from_dict({"layout": "original", "uav_history_steps": list(ages)})
    ac = cfg.agents["uav"]
    ac.hidden_units, ac.batch_size, ac.buffer_size = 16, 32, 64
    return AgentTrainer("uav", ac, cfg)


def segment(width, t=64, seed=0, policy=None):
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(t, width)).astype(np.float32)
    a, logp = policy.act_with_logp(obs) if policy else (rng.uniform(-1, 1, (t, 4)).astype(np.float32),
                                                       np.zeros(t, np.float32))
    return Segment("uav", obs, a, logp, rng.normal(size=t).astype(np.float32), rng.random(t) < 0.05,
                   np.zeros(t, bool), rng.normal(size=(t, width)).astype(np.float32))


def test_the_networks_take_the_stacked_width_and_curiosity_the_present_frame():
    tr = stacked_trainer()
    d = OBS_DIM["uav"]
    assert tr.obs_dim == 3 * d and tr.model.obs_dim == 3 * d and tr.normalizer.mean.shape == (3 * d,)
    assert tr.policy_state()["obs_dim"] == 3 * d
    assert tr.icm is not None and tr.icm.input_index.tolist() == list(range(d))
    drop = OBS_SLICES["uav"]["prev_action"]
    assert curiosity_input_index("uav", "without_prev_action", 3) == [i for i in range(d) if not drop.start <= i < drop.stop]
    assert curiosity_input_index("uav", "observation", 1) is None


def test_an_update_takes_stacked_segments_and_refuses_one_frame_ones():
    tr = stacked_trainer()
    pol = Policy.from_state(tr.policy_state())
    stats = tr.update([segment(tr.obs_dim, seed=s, policy=pol) for s in range(2)], env_steps_total=128)
    assert np.isfinite(stats["policy_loss"]) and stats["icm_forward_loss"] > 0
    with pytest.raises(ValueError, match=r"shape \(64, 34\), want \(64, 102\)"):
        tr.update([segment(OBS_DIM["uav"])], env_steps_total=192)
