"""Algorithm 1 through LearnerCore with the paper's threshold (5000, unscaled UAV returns).

A controller fed scaled returns (reward_scale 0.001 would make 6000 into 6) or the UGV's
returns would fail these; the distributed tests use threshold -1e9 and cannot tell."""
from __future__ import annotations

import dataclasses

import numpy as np
import torch

from learner.config import default_config
from learner.core import LearnerCore
from minesar.nn.policy import Policy
from minesar.segment import EpisodeStat, Segment
from minesar.sim.spec import OBS_DIM

torch.set_num_threads(1)
T = 64


def core_for(tmp_path, count: int = 2) -> LearnerCore:
    base = default_config()
    agents = {a: dataclasses.replace(c, buffer_size=10_000, batch_size=64, num_epoch=1, hidden_units=8)
              for a, c in base.agents.items()}
    cfg = dataclasses.replace(base, agents=agents,
                              stage=dataclasses.replace(base.stage, window=T, threshold=5000.0, count=count))
    assert cfg.reward_scale != 1.0  # the case that matters: returns must reach the controller unscaled
    return LearnerCore(cfg, tmp_path / "run", tensorboard=False)


def window(core: LearnerCore, uav_return: float | None, ugv_return: float | None = None) -> None:
    """One window of UAV steps with a finished UAV episode of ``uav_return`` (and a UGV one)."""
    rng = np.random.default_rng(core.env_steps)
    pol = Policy.from_state(core.trainers["uav"].policy_state(core.stage))
    obs = rng.normal(size=(T, OBS_DIM["uav"])).astype(np.float32)
    a, logp = pol.act_with_logp(obs)
    eps = []
    if uav_return is not None:
        eps.append(EpisodeStat("uav", uav_return, T, True, False, False, False))
    if ugv_return is not None:
        eps.append(EpisodeStat("ugv", ugv_return, T, True, False, False, True))
    core.add_episodes(eps)
    core.add_segment(Segment("uav", obs, a, logp, np.zeros(T, np.float32), np.zeros(T, bool), np.zeros(T, bool),
                             obs.copy(), policy_version=core.version, stage=core.stage))


def test_good_uav_windows_promote(tmp_path):
    core = core_for(tmp_path)
    window(core, 6000.0)
    assert core.stage == 1 and core.stage_ctl.counter == 1
    window(core, 5000.0)                      # exactly the threshold counts as good
    assert core.stage == 2


def test_returns_below_threshold_never_promote_and_reset_the_counter(tmp_path):
    core = core_for(tmp_path)
    window(core, 6000.0)
    window(core, 4999.0)                      # one bad window resets the counter
    assert core.stage_ctl.counter == 0
    window(core, 6000.0)
    assert core.stage == 1 and core.stage_ctl.counter == 1
    window(core, None)                        # a window with no finished episode resets too
    assert core.stage == 1 and core.stage_ctl.counter == 0


def test_ugv_returns_do_not_count(tmp_path):
    core = core_for(tmp_path)
    for _ in range(4):
        window(core, 100.0, ugv_return=9000.0)
    assert core.stage == 1 and core.stage_ctl.counter == 0
    assert core.stage_ctl.last_window_mean == 100.0
