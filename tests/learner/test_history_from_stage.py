"""A history that starts at promotion (``env.uav_history_from_stage: 2``): in stage 1 the UAV's
past frames are zeros and its policy is a one-frame policy (the weights on them stay exactly
zero through updates); at promotion the actors' envs give the real frames, the normaliser's
statistics of the past frames start as the present frame's, and the policy's actions do not
change until it has learned to use them."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from learner.config import default_config
from learner.core import LearnerCore
from learner.ppo import AgentTrainer
from minesar.collector import Collector
from minesar.nn.policy import Policy
from minesar.segment import EpisodeStat, Segment
from minesar.sim.env_config import EnvConfig, EnvConfigError
from minesar.sim.history import FrameHistory
from minesar.sim.spec import OBS_DIM

torch.set_num_threads(1)
AGES = [0, 10, 20, 40]
D = OBS_DIM["uav"]


def late_env(**kw) -> EnvConfig:
    return EnvConfig.from_dict({"randomize": "obstacles", "uav_history_steps": AGES, "uav_history_from_stage": 2, **kw})


def test_blank_past_keeps_the_width_and_the_present_and_zeros_the_rest():
    h, blank = FrameHistory("uav", tuple(AGES)), FrameHistory("uav", tuple(AGES), blank_past=True)
    rng = np.random.default_rng(0)
    first = rng.normal(size=D).astype(np.float32)
    a, b = h.reset(first), blank.reset(first)
    for _ in range(50):
        f = rng.normal(size=D).astype(np.float32)
        a, b = h.push(f), blank.push(f)
    assert b.shape == a.shape == (4 * D,)
    np.testing.assert_array_equal(b[:D], a[:D])
    assert not b[D:].any() and a[D:].any()


@pytest.mark.parametrize("bad, names", [
    ({"uav_history_from_stage": 3}, "env.uav_history_from_stage: 3 is not 1 or 2"),
    ({"uav_history_from_stage": True}, "env.uav_history_from_stage: True is not 1 or 2"),
    ({"uav_history_steps": [0], "uav_history_from_stage": 2}, "there is no past to start"),
])
def test_a_bad_start_is_refused_naming_the_key(bad, names):
    with pytest.raises(EnvConfigError, match=names):
        EnvConfig.from_dict({"randomize": "obstacles", "uav_history_steps": AGES, **bad})


def test_the_start_travels_with_the_run_and_the_envs_follow_the_stage():
    env = late_env()
    assert EnvConfig.from_dict(env.to_dict()) == env
    assert EnvConfig.from_wire(env.to_wire()).uav_history_from_stage == 2               # to an actor
    assert "uav_history_from_stage" not in EnvConfig.from_dict({"uav_history_steps": AGES}).to_dict()
    assert "steps old from stage 2" in env.describe()
    assert env.env_kwargs(1)["uav_history_blank_past"] and not env.env_kwargs(2)["uav_history_blank_past"]
    col = Collector(env, num_envs=2, stage=1, seed=3)       # an actor's envs, stage 1: the past is blank
    assert all(not o["uav"][D:].any() for o in col.obs)
    hover = {"uav": np.array([0.0, 0.0, 0.3, 0.0], np.float32), "ugv": 0}
    e = col.envs[0]
    for _ in range(15):
        o, *_ = e.step({"uav": hover["uav"]})
    assert o["uav"][:D].any() and not o["uav"][D:].any()
    col._switch_stage(2)                                     # promoted: the real frames from then on
    e = col.envs[0]
    assert e.stage == 2 and e is not col.envs[1]
    for _ in range(15):
        o, *_ = e.step(hover)
    assert o["uav"][D:].any()


def _trainer(env: EnvConfig) -> AgentTrainer:
    cfg = dataclasses.replace(default_config(), env=env)
    ac = cfg.agents["uav"]
    ac.hidden_units, ac.batch_size, ac.buffer_size, ac.num_epoch = 16, 32, 64, 2
    return AgentTrainer("uav", ac, cfg)


def _segment(rng, blank: bool, t: int = 64) -> Segment:
    obs = rng.normal(size=(t + 1, 4 * D)).astype(np.float32)
    if blank:
        obs[:, D:] = 0.0
    return Segment("uav", obs[:-1], rng.uniform(-1, 1, (t, 4)).astype(np.float32), np.zeros(t, np.float32),
                   rng.normal(size=t).astype(np.float32), rng.random(t) < 0.05, np.zeros(t, bool), obs[1:])


def _past_weights(tr: AgentTrainer) -> torch.Tensor:
    return torch.cat([tr.model.trunk.gate.weight[:, D:].flatten(), tr.model.trunk.body[0].weight[:, D:].flatten()])


def test_stage_1_learns_a_one_frame_policy_and_promotion_changes_no_action():
    tr = _trainer(late_env())
    assert _past_weights(tr).abs().max() == 0.0
    rng = np.random.default_rng(1)
    for k in range(3):
        tr.update([_segment(rng, blank=True)], env_steps_total=64 * (k + 1))
    assert _past_weights(tr).abs().max() == 0.0, "blank frames moved their weights"
    assert tr.model.trunk.gate.weight[:, :D].abs().sum() > 0
    assert not tr.normalizer.mean[D:].any()
    # what the policy does in stage 1 does not depend on the past frames at all
    pol = Policy.from_state(tr.policy_state())
    obs = rng.normal(size=(8, 4 * D)).astype(np.float32)
    other = obs.copy()
    other[:, D:] = rng.normal(size=(8, 3 * D)) * 5
    np.testing.assert_array_equal(pol.act(obs, deterministic=True), pol.act(other, deterministic=True))
    tr.begin_stage(2)
    for f in range(1, 4):   # the past frames are normalised as the present is
        np.testing.assert_array_equal(tr.normalizer.mean[f * D:(f + 1) * D], tr.normalizer.mean[:D])
        np.testing.assert_array_equal(tr.normalizer.var[f * D:(f + 1) * D], tr.normalizer.var[:D])
    np.testing.assert_array_equal(pol.act(obs, deterministic=True), Policy.from_state(tr.policy_state()).act(obs, deterministic=True))
    tr.update([_segment(rng, blank=False)], env_steps_total=64 * 4)
    assert _past_weights(tr).abs().max() > 0, "stage 2 does not learn from the past frames"


def test_a_run_with_history_from_the_start_keeps_its_initialisation():
    tr = _trainer(EnvConfig.from_dict({"randomize": "obstacles", "uav_history_steps": AGES}))
    assert _past_weights(tr).abs().max() > 0
    before = tr.normalizer.mean.copy()
    tr.begin_stage(2)
    np.testing.assert_array_equal(tr.normalizer.mean, before)


def test_the_learner_copies_the_statistics_at_promotion(tmp_path):
    base = default_config()
    cfg = dataclasses.replace(base, env=late_env(),
                              stage=dataclasses.replace(base.stage, window=64, threshold=-1e9, count=1))
    for a in cfg.agents.values():
        a.hidden_units, a.batch_size, a.buffer_size = 16, 32, 64
    core = LearnerCore(cfg, tmp_path / "run")
    uav = core.trainers["uav"]
    uav.normalizer.update(np.concatenate([np.random.default_rng(2).normal(3.0, 2.0, (100, D)),
                                          np.zeros((100, 3 * D))], axis=1))
    rng = np.random.default_rng(3)
    for _ in range(4):
        if core.stage == 2:
            break
        core.add_episodes([EpisodeStat("uav", 10.0, 64, True, False, False, True)])
        core.add_segment(_segment(rng, blank=True))
    assert core.stage == 2
    np.testing.assert_array_equal(uav.normalizer.mean[D:2 * D], uav.normalizer.mean[:D])
    assert uav.normalizer.mean[:D].mean() == pytest.approx(3.0, abs=0.5)
