"""The UAV's observation history: frames at fixed ages, stacked newest first, the same in the env
as in a one-frame env driven alike; bad ages refused; one-frame runs' records unchanged."""
from __future__ import annotations

import numpy as np
import pytest

from minesar.sim import make_env
from minesar.sim.env_config import EnvConfig, EnvConfigError
from minesar.sim.history import FrameHistory, HistoryError, allowed_obs_dims, check_history_steps, stacked_obs_dim
from minesar.sim.spec import OBS_DIM


def test_frames_come_back_at_their_ages_and_the_first_frame_stands_in_before_the_episode_has_them():
    h = FrameHistory("uav", (0, 2, 5))
    frame = lambda t: np.full(OBS_DIM["uav"], float(t), np.float32)  # noqa: E731
    first = h.reset(frame(0)).reshape(3, -1)[:, 0]
    assert first.tolist() == [0.0, 0.0, 0.0]
    got = [h.push(frame(t)).reshape(3, -1)[:, 0].tolist() for t in range(1, 12)]
    assert got[0] == [1.0, 0.0, 0.0]                   # t=1: two steps ago and five are the first frame
    assert got[2] == [3.0, 1.0, 0.0]
    assert got[10] == [11.0, 9.0, 6.0]                 # the ring wraps and keeps the ages
    assert h.reset(frame(7)).reshape(3, -1)[:, 0].tolist() == [7.0, 7.0, 7.0]   # a new episode forgets
    with pytest.raises(HistoryError, match="frame shape"):
        h.push(np.zeros(3, np.float32))
    with pytest.raises(HistoryError, match="reset"):
        FrameHistory("uav", (0, 1)).push(frame(0))


def test_the_stacked_env_observes_what_a_one_frame_env_driven_alike_saw_at_those_ages():
    ages = (0, 3, 8)
    plain, stacked = make_env("original", stage=1), make_env("original", stage=1, uav_history_steps=ages)
    assert stacked.observation_space("uav").shape == (3 * OBS_DIM["uav"],)
    assert stacked.observation_space("ugv").shape == (OBS_DIM["ugv"],)     # the UGV observes one frame
    seen = [plain.reset(seed=4)[0]["uav"]]
    obs = stacked.reset(seed=4)[0]["uav"]
    rng = np.random.default_rng(0)
    for t in range(1, 40):
        want = np.concatenate([seen[max(0, len(seen) - 1 - a)] for a in ages])
        assert np.array_equal(obs, want), t
        act = {"uav": rng.uniform(-0.3, 0.3, 4).astype(np.float32)}
        o_plain, *_ = plain.step(act)
        o_stacked, _, term, trunc, _ = stacked.step(act)
        seen.append(o_plain["uav"])
        obs = o_stacked["uav"]
        if term["uav"] or trunc["uav"]:
            break
    assert t > 10


@pytest.mark.parametrize("ages, needle", [
    ([], "expected a list"), ([1, 5], "the present"), ([0, 5, 5], "increase"), ([0, 2.5], "whole number"),
    (list(range(0, 90, 10)), "at most 8 frames"), ([0, 301], "at most"), ("0,10", "expected a list")])
def test_bad_ages_are_refused_naming_the_key(ages, needle):
    with pytest.raises(EnvConfigError, match=needle) as e:
        EnvConfig.from_dict({"layout": "original", "uav_history_steps": ages})
    assert "env.uav_history_steps" in str(e.value)
    with pytest.raises(HistoryError, match=needle):
        make_env("original", uav_history_steps=ages)


def test_the_history_travels_with_the_run_and_one_frame_records_stay_as_they_were():
    one = EnvConfig.from_dict({"layout": "original", "randomize": "obstacles"})
    assert "uav_history_steps" not in one.to_dict()
    assert one.obs_dims() == {"uav": OBS_DIM["uav"], "ugv": OBS_DIM["ugv"]}
    env = EnvConfig.from_dict({"layout": "original", "randomize": "obstacles", "uav_history_steps": [0, 10, 30]})
    assert env.to_dict()["uav_history_steps"] == [0, 10, 30]
    assert EnvConfig.from_wire(env.to_wire()).uav_history_steps == [0, 10, 30]   # to an actor on another machine
    assert env.obs_dims() == {"uav": 3 * OBS_DIM["uav"], "ugv": OBS_DIM["ugv"]}
    assert "UAV frames [0, 10, 30] steps old" in env.describe()
    assert env.make_env(stage=1, seed=0).reset(seed=0)[0]["uav"].shape == (3 * OBS_DIM["uav"],)


def test_a_policy_of_another_width_is_refused_naming_agent_widths_and_env():
    env = EnvConfig.from_dict({"layout": "original", "uav_history_steps": [0, 10]})
    env.check_obs_widths({"uav": 2 * OBS_DIM["uav"], "ugv": OBS_DIM["ugv"]})     # what it observes: fine
    env.check_obs_widths({"uav": None})                                          # unknown width: not checked
    with pytest.raises(ValueError, match=rf"weights v3\[uav\]: takes {OBS_DIM['uav']} observation values, "
                                         rf"this env \(.*\[0, 10\].*\) observes {2 * OBS_DIM['uav']}: retrain"):
        env.check_obs_widths({"ugv": OBS_DIM["ugv"], "uav": OBS_DIM["uav"]}, "weights v3", hint="retrain")
    with pytest.raises(ValueError, match=r"\[ugv\]: takes 68"):
        env.check_obs_widths({"ugv": 68})


def test_widths_only_the_uav_stacks_and_only_so_far():
    assert check_history_steps([0, 10]) == (0, 10)
    assert stacked_obs_dim("uav", (0, 10)) == 2 * OBS_DIM["uav"]
    with pytest.raises(HistoryError, match="one frame"):
        stacked_obs_dim("ugv", (0, 10))
    assert allowed_obs_dims("ugv") == (OBS_DIM["ugv"],)
    assert allowed_obs_dims("uav") == tuple(OBS_DIM["uav"] * k for k in range(1, 9))
