"""Vehicle randomisation (minesar.sim.vehicle_noise): what a real vehicle varies, applied by the env."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from minesar.sim.env import make_env
from minesar.sim.spec import UAV_OBS_SLICES, UGV_OBS_SLICES
from minesar.sim.vehicle_noise import VehicleRandomization

ROOT = Path(__file__).resolve().parents[2]
ONLY_LATENCY = VehicleRandomization(0.0, 0.0, 0.0, (0.05, 0.05), 2)
ONLY_MASS = VehicleRandomization(0.0, 0.0, 0.3, (0.05, 0.05), 0)
ONLY_LIDAR = VehicleRandomization(0.2, 0.3, 0.0, (0.05, 0.05), 0)


def env_where(vr: VehicleRandomization, pred, stage: int = 1):
    """An env reset to the first seed whose drawn vehicle satisfies ``pred``."""
    env = make_env("original", stage=stage, vehicle_randomization=vr)
    for seed in range(200):
        env.reset(seed=seed)
        if pred(env.vehicle):
            return env, seed
    raise AssertionError("no seed drew such a vehicle")


def test_nominal_ranges_change_nothing():
    a = make_env("original", stage=2)
    b = make_env("original", stage=2, vehicle_randomization=VehicleRandomization.none())
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(60):
        if not a.agents:
            break
        acts = {"uav": rng.uniform(-1, 1, 4).astype(np.float32), "ugv": int(rng.integers(7))}
        acts = {k: v for k, v in acts.items() if k in a.agents}
        oa, *_ = a.step(acts)
        ob, *_ = b.step(acts)
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
    assert (a.uav.x, a.uav.y, a.uav.altitude) == (b.uav.x, b.uav.y, b.uav.altitude)


def test_latency_delays_commands_by_the_drawn_steps():
    env, _ = env_where(ONLY_LATENCY, lambda v: v.latency == 2)
    turn = np.array([0.0, 0.0, 1.0, 0.0], np.float32)   # full yaw rate, hover thrust
    yaws = []
    for _ in range(4):
        env.step({"uav": turn})
        yaws.append(env.uav.yaw)
    assert abs(yaws[0]) < 1e-9 and abs(yaws[1]) < 1e-9      # two steps of the hover sent before
    assert yaws[2] > 0.01 and yaws[3] > yaws[2]


def test_heavier_vehicle_sinks_at_the_nominal_hover_thrust():
    env, _ = env_where(ONLY_MASS, lambda v: v.mass_factor > 1.15)
    nominal = make_env("original", stage=1)
    nominal.reset(seed=0)
    env.uav.z = nominal.uav.z = -2.0
    hover = np.zeros(4, np.float32)
    for _ in range(10):
        env.step({"uav": hover})
        nominal.step({"uav": hover})
    assert abs(nominal.uav.altitude - 2.0) < 1e-6
    assert env.uav.altitude < 2.0 - 0.05


def test_lidar_noise_and_dropouts():
    env, seed = env_where(ONLY_LIDAR, lambda v: v.lidar_sigma > 0.1 and v.dropout > 0.2)
    clean = make_env("original", stage=1)
    o_clean, _ = clean.reset(seed=seed)
    o = env._observe("uav")
    fwd = UAV_OBS_SLICES["forward_ranges"]
    diff = o[fwd] - o_clean["uav"][fwd]
    assert np.all((o[fwd] >= 0) & (o[fwd] <= 1))
    assert np.any(np.abs(diff) > 1e-6)
    ugv_env, _ = env_where(ONLY_LIDAR, lambda v: v.dropout > 0.25, stage=2)
    reads = np.concatenate([ugv_env._observe("ugv")[:19] for _ in range(50)])
    assert 0.1 < np.mean(reads == 1.0) < 0.9       # dropouts read "nothing within range"


def test_down_beam_dropout_hides_the_victim():
    vr = VehicleRandomization(0.0, 0.9, 0.0, (0.05, 0.05), 0)
    env, _ = env_where(vr, lambda v: v.dropout > 0.85)
    vx, vy = env.victim
    poses = [(vx + dx, vy + dy) for dx in np.linspace(-5, 5, 41) for dy in np.linspace(-5, 5, 41)]
    for env.uav.x, env.uav.y in poses:          # a pose near the victim where the nominal sensor sees it
        if clean_sees_victim(env):
            break
    seen = [env._observe("uav") for _ in range(30)]
    vic, down = UAV_OBS_SLICES["down_victim"], UAV_OBS_SLICES["down_ranges"]
    assert clean_sees_victim(env)
    for o in seen:
        assert np.all(o[vic][o[down] == 1.0] == 0.0)  # no return, no detection
    assert any(o[vic].sum() < 7 for o in seen)


def clean_sees_victim(env) -> bool:
    """The nominal sensor at the same pose sees the victim on some down beam."""
    v, env.vehicle = env.vehicle, None
    try:
        return env._observe("uav")[UAV_OBS_SLICES["down_victim"]].sum() > 0
    finally:
        env.vehicle = v


def test_scaled_ranges_and_validation():
    base = VehicleRandomization()
    assert VehicleRandomization().scaled(1.0) == base
    zero = base.scaled(0.0)
    assert zero == VehicleRandomization.none()
    two = base.scaled(2.0)
    assert two.lidar_noise_m == pytest.approx(2 * base.lidar_noise_m)
    assert two.rate_tau_s == pytest.approx((0.01, 0.15))
    assert two.latency_steps == 4
    assert VehicleRandomization.from_dict(base.to_dict()) == base
    with pytest.raises(ValueError, match="unknown fields"):
        VehicleRandomization.from_dict({"lidar_noise": 1})
    with pytest.raises(ValueError, match="lidar_dropout"):
        VehicleRandomization(lidar_dropout=1.0)
    with pytest.raises(ValueError, match="latency_steps"):
        VehicleRandomization(latency_steps=-1)
    with pytest.raises(ValueError, match="rate_tau_s"):
        VehicleRandomization(rate_tau_s=(0.2, 0.1))


def test_falloff_script_writes_points_and_a_plot(tmp_path):
    out = tmp_path / "fo"
    r = subprocess.run([sys.executable, "-m", "experiments.dr_falloff", "--checkpoint", "models/mine-v1", "--layout", "original",
                        "--scales", "0,4", "--factors", "all,latency_steps", "--episodes", "4", "--workers", "1",
                        "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(out.with_suffix(".json").read_text())
    assert [(p["factor"], p["scale"]) for p in res["points"]] == [("all", 0.0), ("all", 4.0),
                                                                  ("latency_steps", 0.0), ("latency_steps", 4.0)]
    lat4 = res["points"][3]["vehicle_randomization"]
    assert lat4["latency_steps"] == 8 and lat4["lidar_noise_m"] == 0.0
    assert out.with_suffix(".png").stat().st_size > 5000
    bad = subprocess.run([sys.executable, "-m", "experiments.dr_falloff", "--checkpoint", "models/mine-v1", "--factors", "wind"],
                         cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "error:" in bad.stderr


def test_dead_time_is_drawn_only_when_its_range_is_set():
    # runs recorded before the range existed draw the same vehicles (it is drawn last, and only when set)
    old, new = VehicleRandomization(), VehicleRandomization(rate_delay_s=(0.0, 0.08))
    a, b = old.draw(np.random.default_rng(7)), new.draw(np.random.default_rng(7))
    assert a.rate_delay == 0.0 and 0.0 <= b.rate_delay <= 0.08 and b.rate_delay > 0
    assert (a.lidar_sigma, a.dropout, a.mass_factor, a.rate_tau, a.latency) == \
        (b.lidar_sigma, b.dropout, b.mass_factor, b.rate_tau, b.latency)
    assert "rate_delay_s" not in old.to_dict() and new.to_dict()["rate_delay_s"] == [0.0, 0.08]
    assert VehicleRandomization.from_dict(new.to_dict()) == new
    assert VehicleRandomization.from_dict(old.to_dict()) == old
    with pytest.raises(ValueError, match="rate_delay_s"):
        VehicleRandomization(rate_delay_s=(0.0, 0.15))
    env, _ = env_where(new, lambda v: v.rate_delay > 0.04)
    assert env.dyn.params.rate_delay_s == env.vehicle.rate_delay


def test_the_yaw_lag_is_drawn_only_when_its_range_is_set_and_reaches_the_dynamics():
    old = VehicleRandomization(rate_delay_s=(0.0, 0.08))
    new = VehicleRandomization(rate_delay_s=(0.0, 0.08), yaw_rate_tau_s=(0.05, 0.45))
    a, b = old.draw(np.random.default_rng(3)), new.draw(np.random.default_rng(3))
    assert a.yaw_rate_tau is None and 0.05 <= b.yaw_rate_tau <= 0.45
    assert (a.lidar_sigma, a.dropout, a.mass_factor, a.rate_tau, a.latency, a.rate_delay) == \
        (b.lidar_sigma, b.dropout, b.mass_factor, b.rate_tau, b.latency, b.rate_delay)
    assert "yaw_rate_tau_s" not in old.to_dict() and new.to_dict()["yaw_rate_tau_s"] == [0.05, 0.45]
    assert VehicleRandomization.from_dict(new.to_dict()) == new
    with pytest.raises(ValueError, match="yaw_rate_tau_s"):
        VehicleRandomization(yaw_rate_tau_s=(0.5, 0.1))
    env, _ = env_where(new, lambda v: v.yaw_rate_tau > 0.3)
    assert env.dyn.params.yaw_rate_tau == env.vehicle.yaw_rate_tau and env.dyn.params.rate_tau == env.vehicle.rate_tau
    env, _ = env_where(old, lambda v: True)
    assert env.dyn.params.yaw_rate_tau is None


ONLY_OFFSET = VehicleRandomization(0.0, 0.0, 0.0, (0.05, 0.05), 0, position_offset_m=(3.0, 2.0))


def test_the_frame_offset_is_drawn_only_when_its_range_is_set():
    old = VehicleRandomization(yaw_rate_tau_s=(0.05, 0.45))
    new = VehicleRandomization(yaw_rate_tau_s=(0.05, 0.45), position_offset_m=(3.0, 2.0))
    a, b = old.draw(np.random.default_rng(5)), new.draw(np.random.default_rng(5))
    assert a.position_offset == (0.0, 0.0)
    assert abs(b.position_offset[0]) <= 3.0 and abs(b.position_offset[1]) <= 2.0 and b.position_offset != (0.0, 0.0)
    assert (a.lidar_sigma, a.dropout, a.mass_factor, a.rate_tau, a.latency, a.rate_delay, a.yaw_rate_tau) == \
        (b.lidar_sigma, b.dropout, b.mass_factor, b.rate_tau, b.latency, b.rate_delay, b.yaw_rate_tau)
    assert "position_offset_m" not in old.to_dict() and new.to_dict()["position_offset_m"] == [3.0, 2.0]
    assert VehicleRandomization.from_dict(new.to_dict()) == new
    assert new.scaled(2.0).position_offset_m == (6.0, 4.0)
    for bad in ((-1.0, 2.0), (3.0,), "3", (3.0, 80.0)):
        with pytest.raises(ValueError, match="position_offset_m"):
            VehicleRandomization(position_offset_m=bad)


def test_the_frame_offset_moves_both_position_estimates_and_nothing_else():
    env, seed = env_where(ONLY_OFFSET, lambda v: abs(v.position_offset[0]) > 1.0 and abs(v.position_offset[1]) > 0.5,
                          stage=2)
    ox, oy = env.vehicle.position_offset
    clean = make_env("original", stage=2)
    clean.reset(seed=seed)
    rng = np.random.default_rng(1)
    for _ in range(20):
        acts = {"uav": rng.uniform(-0.3, 0.3, 4).astype(np.float32), "ugv": int(rng.integers(8))}
        o, r, *_ = env.step(acts)
        oc, rc, *_ = clean.step(acts)
        if set(o) != {"uav", "ugv"}:
            break
        assert r == rc                                              # the world and its rewards are the same
        assert (env.uav.x, env.uav.y) == (clean.uav.x, clean.uav.y)
        pos = UAV_OBS_SLICES["position"]
        np.testing.assert_allclose(o["uav"][pos], oc["uav"][pos] + np.float32([ox, oy, 0.0]), atol=1e-5)
        mask = np.ones(o["uav"].shape, bool)
        mask[pos] = False
        np.testing.assert_array_equal(o["uav"][mask], oc["uav"][mask])
        ugv_pos = UGV_OBS_SLICES["position"]
        np.testing.assert_allclose(o["ugv"][ugv_pos], oc["ugv"][ugv_pos] + np.float32([ox, oy]), atol=1e-5)
        mask = np.ones(o["ugv"].shape, bool)
        mask[ugv_pos] = False
        np.testing.assert_allclose(o["ugv"][mask], oc["ugv"][mask], atol=1e-5)  # the vector to the UAV stays
    uav, ugv = env.sensors("uav"), env.sensors("ugv")
    assert uav.position_m[:2] == pytest.approx((env.uav.x + ox, env.uav.y + oy))
    assert ugv.position_m[:2] == pytest.approx((env.ugv.x + ox, env.ugv.y + oy))
