import math

import numpy as np
import pytest

from minesar.sim.env import make_env
from minesar.sim.layout import load_layout
from minesar.sim.spec import UAV_OBS_SLICES, UGV_OBS_SLICES, UGV_BEAM_ANGLES_DEG
from minesar.sim.world import MineWorld

EMPTY = dict(obstacles=[], start_jitter=0.0)


def world(**kw):
    return MineWorld(load_layout("original", **{**EMPTY, **kw}))


def test_horizontal_lidar_matches_analytic_wall_distances():
    lay = load_layout("original", **EMPTY)
    w = MineWorld(lay)
    half, r = lay.tunnel_width / 2, lay.wall_thickness / 2
    rng = 10.0
    for y in (-1.0, 0.0, 2.0):
        angles = tuple(math.radians(a) for a in UGV_BEAM_ANGLES_DEG)
        out = w.lidar(10.0, y, 0.0, angles, rng, 0.3)
        for a, frac in zip(angles, out):
            if abs(a) < 1e-9:
                expect = rng  # straight down the tunnel: nothing within 10 m
            else:
                wall_dist = (half - r - y) if a > 0 else (half - r + y)
                expect = min(rng, wall_dist / abs(math.sin(a)))
            assert frac * rng == pytest.approx(expect, abs=1e-6), (y, math.degrees(a))


def test_lidar_sees_pillar_and_low_rocks_depend_on_height():
    lay = load_layout("original", obstacles=[
        {"kind": "pillar", "x": 15.0, "y": 0.0, "radius": 0.5, "height": 4.0},
        {"kind": "rock", "x": 8.0, "y": 2.0, "radius": 0.5, "height": 0.6}], start_jitter=0.0)
    w = MineWorld(lay)
    assert w.lidar(10.0, 0.0, 0.0, (0.0,), 10.0, 1.5)[0] * 10 == pytest.approx(4.5, abs=1e-6)
    # beam from (5, 2) along +x: rock front at x=7.5 blocks a 0.3 m high beam, not a 1.5 m high one
    assert w.lidar(5.0, 2.0, 0.0, (0.0,), 10.0, 0.3)[0] * 10 == pytest.approx(2.5, abs=1e-6)
    assert w.lidar(5.0, 2.0, 0.0, (0.0,), 10.0, 1.5)[0] == 1.0


def test_down_beam_hits_ground_at_analytic_distance():
    w = world()
    tilt = math.radians(15.0)
    for alt in (1.0, 2.0, 2.5):
        d, victim = w.down_beam(5.0, 0.0, alt, 0.0, tilt, 12.0)
        assert not victim
        assert d * 12.0 == pytest.approx(min(12.0, alt / math.sin(tilt)), abs=1e-6)


def test_down_beam_detects_victim_and_reports_its_distance():
    lay = load_layout("original", **EMPTY)
    w = MineWorld(lay)
    vx, vy = w.place_victim(0)
    tilt = math.radians(15.0)
    # stand back along the line to the victim, at altitude where the beam enters the side of the cylinder
    for back, alt in ((4.0, 1.0), (5.0, 1.5)):
        az = math.atan2(vy - 0.0, vx - lay.x_cross)
        px, py = vx - back * math.cos(az), vy - back * math.sin(az)
        d, victim = w.down_beam(px, py, alt, az, tilt, 12.0)
        assert victim
        s_in = back - lay.victim_radius
        beam_h = alt - s_in * math.tan(tilt)
        s_hit = s_in if beam_h <= lay.victim_height else (alt - lay.victim_height) / math.tan(tilt)
        assert d * 12.0 == pytest.approx(s_hit / math.cos(tilt), abs=1e-6)
        # looking the other way sees no victim
        assert not w.down_beam(px, py, alt, az + math.pi, tilt, 12.0)[1]


def test_ugv_observation_never_depends_on_victim_branch():
    """The UGV learns of the victim only through the UAV."""
    obs = []
    for branch in (0, 1):
        env = make_env("original", stage=2, seed=1, start_jitter=0.0)
        o, _ = env.reset(seed=1, options={"victim_branch": branch})
        # put the UGV deep in the fork, looking at both branches
        env.ugv.x, env.ugv.y = 31.0, 0.0
        obs.append(env._observe("ugv"))
    np.testing.assert_array_equal(obs[0], obs[1])


def test_uav_observation_fields():
    env = make_env("original", stage=1, seed=0, start_jitter=0.0)
    o, _ = env.reset(seed=0)
    u = o["uav"]
    assert u[UAV_OBS_SLICES["position"]].tolist() == pytest.approx([3.0, 0.0, 2.0])
    assert u[UAV_OBS_SLICES["quaternion"]].tolist() == pytest.approx([1, 0, 0, 0])
    assert (u[UAV_OBS_SLICES["prev_action"]] == 0).all()
    act = np.array([0.1, -0.2, 0.3, 0.05], np.float32)
    o, *_ = env.step({"uav": act})
    assert o["uav"][UAV_OBS_SLICES["prev_action"]].tolist() == pytest.approx(act.tolist())


def test_ugv_relative_uav_vector_is_in_body_frame():
    env = make_env("original", stage=2, seed=0, start_jitter=0.0)
    env.reset(seed=0)
    env.ugv.yaw = math.pi / 2  # facing +y
    env.ugv.x, env.ugv.y = 2.0, 0.0
    env.uav.x, env.uav.y = 2.0, 3.0  # straight ahead
    o = env._observe("ugv")
    rel = o[UGV_OBS_SLICES["uav_rel"]]
    assert rel.tolist() == pytest.approx([3.0, 0.0], abs=1e-6)
    assert o[UGV_OBS_SLICES["uav_bearing"]][0] == pytest.approx(0.0, abs=1e-6)
    assert o[UGV_OBS_SLICES["heading"]].tolist() == pytest.approx([0.0, 1.0], abs=1e-6)


def test_down_beam_lands_on_a_rock_top():
    lay = load_layout("original", obstacles=[{"kind": "rock", "x": 12.0, "y": 0.0, "radius": 1.0, "height": 0.5}],
                      start_jitter=0.0)
    w = MineWorld(lay)
    tilt = math.radians(15.0)
    alt = 2.0
    # ground hit would be at 7.46 m; the rock spans x in [11, 13] from x0 = 5: entry at 6 m (beam at 0.39 m: side)
    d, _ = w.down_beam(5.0, 0.0, alt, 0.0, tilt, 12.0)
    assert d * 12.0 == pytest.approx(6.0 / math.cos(tilt), abs=1e-6)
    # from x0 = 6.5 the beam enters at 4.5 m above the top (0.79 m) and comes down on it at 5.6 m
    d, _ = w.down_beam(6.5, 0.0, alt, 0.0, tilt, 12.0)
    s_top = (alt - 0.5) / math.tan(tilt)
    assert d * 12.0 == pytest.approx(s_top / math.cos(tilt), abs=1e-6)
