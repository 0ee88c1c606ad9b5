"""The mirror maps against the simulator: the mirror image of a world, driven by the mirrored
actions, must give the mirrored observations at every step (minesar.sim.mirror)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from minesar.sim import make_env
from minesar.sim.layout import load_layout
from minesar.sim.mirror import MirrorMap, action_mirror, observation_mirror
from minesar.rotation import roll_pitch_yaw_rad
from minesar.sim.spec import OBS_DIM, OBS_SLICES, UGV_ACTIONS


def _worlds():
    base = dataclasses.replace(load_layout("original"), start_jitter=0.0, uav_start=(3.0, 1.2, 2.0),
                               ugv_start=(2.0, -0.7), uav_start_yaw_deg=20.0, ugv_start_yaw_deg=-15.0)
    mirrored = dataclasses.replace(
        base, uav_start=(3.0, -1.2, 2.0), ugv_start=(2.0, 0.7), uav_start_yaw_deg=-20.0, ugv_start_yaw_deg=15.0,
        obstacles=tuple(dataclasses.replace(o, y=-o.y) for o in base.obstacles))
    return base, mirrored


def _fly(obs, rng) -> np.ndarray:
    """Level flight nose slightly down (forward), with random roll and yaw: any action sequence
    would do, one that keeps the UAV up for a while tests more of the world."""
    if obs is None:
        return np.zeros(4, np.float32)
    q = obs[OBS_SLICES["uav"]["quaternion"]]
    roll, pitch, _ = roll_pitch_yaw_rad(*(float(v) for v in q))
    alt = float(obs[OBS_SLICES["uav"]["position"]][2])
    a = [-2.0 * roll + rng.normal(0, 0.3), -2.0 * (pitch + 0.1), rng.normal(0, 0.5), 0.5 * (2.0 - alt)]
    return np.clip(a, -1, 1).astype(np.float32)


@pytest.mark.parametrize("branch", [0, 1])
def test_the_mirrored_world_driven_by_mirrored_actions_observes_the_mirror(branch):
    base, mirrored = _worlds()
    a_env, b_env = make_env(base, stage=2), make_env(mirrored, stage=2)
    oa, _ = a_env.reset(seed=3, options={"victim_branch": branch})
    ob, _ = b_env.reset(seed=3, options={"victim_branch": 1 - branch})
    om = {a: observation_mirror(a, OBS_DIM[a]) for a in ("uav", "ugv")}
    am = {a: action_mirror(a) for a in ("uav", "ugv")}
    rng = np.random.default_rng(0)
    steps = 0
    while a_env.agents and steps < 150:
        for agent in a_env.agents:
            np.testing.assert_allclose(ob[agent], om[agent](oa[agent]), atol=2e-4,
                                       err_msg=f"{agent} at step {steps}")
        uav = _fly(oa.get("uav"), rng)
        ugv = int(rng.integers(len(UGV_ACTIONS)))
        acts = {"uav": uav, "ugv": ugv}
        mirrored_acts = {"uav": am["uav"](uav).astype(np.float32), "ugv": int(np.argmax(am["ugv"](np.eye(8)[ugv])))}
        oa, ra, *_ = a_env.step({k: v for k, v in acts.items() if k in a_env.agents})
        ob, rb, *_ = b_env.step({k: v for k, v in mirrored_acts.items() if k in b_env.agents})
        assert set(ra) == set(rb) and all(abs(ra[k] - rb[k]) < 1e-3 * max(1.0, abs(ra[k])) for k in ra)
        steps += 1
    assert steps > 40 and a_env.agents == b_env.agents


def test_maps_are_involutions_over_stacked_frames():
    m = observation_mirror("uav", 4 * OBS_DIM["uav"])
    x = np.random.default_rng(1).normal(size=(5, m.dim)).astype(np.float32)
    np.testing.assert_array_equal(m(m(x)), x)
    # each frame is mirrored alike: the stack of mirrored frames
    one = observation_mirror("uav", OBS_DIM["uav"])
    frames = x.reshape(5, 4, -1)
    np.testing.assert_array_equal(m(x).reshape(5, 4, -1), one(frames))
    assert action_mirror("ugv").perm == (2, 1, 0, 5, 4, 3, 7, 6)


def test_a_width_that_is_not_whole_frames_or_a_map_that_is_not_a_mirror_is_refused():
    with pytest.raises(ValueError, match="per frame"):
        observation_mirror("ugv", OBS_DIM["ugv"] + 1)
    with pytest.raises(ValueError, match="own inverse"):
        MirrorMap((1, 2, 0), (1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="unknown agent"):
        action_mirror("boat")
