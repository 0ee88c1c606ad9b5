"""The bridge's observation, built from telemetry only, equals the env's for the same state."""
from __future__ import annotations

import numpy as np
import pytest

from deploy.sitl import VehicleTelemetry
from minesar.mavlink import FrameReader, TelemetryDecoder
from minesar.mavlink.observation import SensorGeometry, UAVObserver, UGVObserver
from minesar.sim import make_env
from minesar.sim.spec import UAV_OBS_SLICES, UGV_OBS_SLICES


def _feed(frames: list[bytes], system: int, observer) -> None:
    reader, dec = FrameReader(), TelemetryDecoder(source_system=system)
    for fr in frames:
        for m in reader.read(fr):
            item = dec.convert(m)
            if item is not None:
                observer.update(item)


def _states(layout: str, n_episodes: int = 2, seed: int = 3):
    """Env states along scripted-pair episodes (the UAV searches, detects and reaches the victim,
    the UGV follows), victim in each branch; every 3rd step to keep the test fast."""
    from minesar.sim.pilots import ScriptedUAVPilot, ScriptedUGVFollower
    env = make_env(layout, stage=2)
    for ep in range(n_episodes):
        obs, _ = env.reset(seed=seed + ep, options={"victim_branch": ep % 2})
        pilot, follower = ScriptedUAVPilot(env), ScriptedUGVFollower(env)
        prev_uav, prev_ugv = np.zeros(4, np.float32), -1
        yield env, obs, prev_uav, prev_ugv
        while env.agents:
            acts = {}
            if "uav" in env.agents:
                acts["uav"] = np.clip(pilot.act(obs["uav"]), -1, 1).astype(np.float32)
            if "ugv" in env.agents:
                acts["ugv"] = int(follower.act(obs["ugv"]))
            obs, *_ = env.step(acts)
            prev_uav = acts.get("uav", prev_uav)
            prev_ugv = acts.get("ugv", prev_ugv)
            if env.agents and env.t % 3 == 0:
                yield env, obs, prev_uav, prev_ugv


@pytest.mark.parametrize("layout", ["original", "complex"])
def test_bridge_vector_equals_env_vector(layout: str) -> None:
    checked = 0
    victims = 0
    for env, obs, prev_uav, prev_ugv in _states(layout):
        L = env.layout
        geom = SensorGeometry.from_layout(L)
        t_ms = 100 * (checked + 1)
        uav_tel, ugv_tel = VehicleTelemetry("uav", 1, env, None), VehicleTelemetry("ugv", 2, env, None)
        uo, go = UAVObserver(geom), UGVObserver(geom)
        _feed(uav_tel.frames(env, t_ms), 1, uo)
        _feed(ugv_tel.frames(env, t_ms), 2, go)
        want_uav, want_ugv = env._observe("uav"), env._observe("ugv")
        got_uav = uo.observation(prev_uav)
        got_ugv = go.observation(uo.position, prev_ugv)
        # ranges travel in whole cm: at most half a cm off, as a fraction of the beam's range
        for name, rng_m in (("forward_ranges", L.uav_forward_range), ("down_ranges", L.uav_down_range)):
            s = UAV_OBS_SLICES[name]
            assert np.max(np.abs(got_uav[s] - want_uav[s])) <= 0.005 / rng_m + 1e-6, name
        for name in ("down_victim", "position", "quaternion", "prev_action"):  # float32 on the wire: exact
            s = UAV_OBS_SLICES[name]
            assert np.array_equal(got_uav[s], want_uav[s]), (name, got_uav[s], want_uav[s])
        s = UGV_OBS_SLICES["ranges"]
        assert np.max(np.abs(got_ugv[s] - want_ugv[s])) <= 0.005 / L.ugv_lidar_range + 1e-6
        for name in ("uav_rel", "uav_bearing", "position", "heading"):  # float32 inputs, float64 math
            s = UGV_OBS_SLICES[name]
            assert np.allclose(got_ugv[s], want_ugv[s], rtol=0, atol=2e-5), (name, got_ugv[s], want_ugv[s])
        s = UGV_OBS_SLICES["prev_action"]
        assert np.array_equal(got_ugv[s], want_ugv[s])
        victims += int(want_uav[UAV_OBS_SLICES["down_victim"]].sum() > 0)
        checked += 1
    assert checked > 100
    assert victims > 0, "no state had a victim detection: the LANDING_TARGET path went untested"


def test_observer_refuses_incomplete_telemetry() -> None:
    env = make_env("original")
    env.reset(seed=0)
    uo = UAVObserver(SensorGeometry.from_layout(env.layout))
    frames = VehicleTelemetry("uav", 1, env, None).frames(env, 100)
    _feed(frames[:-1], 1, uo)  # everything but LOCAL_POSITION_NED
    assert not uo.ready()
    with pytest.raises(RuntimeError, match="LOCAL_POSITION_NED"):
        uo.observation(np.zeros(4, np.float32))


def test_victim_flags_need_the_same_tick() -> None:
    """A LANDING_TARGET of an older tick does not make a beam see the victim now."""
    env = make_env("original")
    env.reset(seed=0, options={"victim_branch": 0})
    for env_, _, _, _ in _states("original", 1):  # first state along a scripted flight that sees it
        if env_._observe("uav")[UAV_OBS_SLICES["down_victim"]].sum() > 0:
            break
    want = env_._observe("uav")[UAV_OBS_SLICES["down_victim"]]
    assert want.sum() > 0
    env = env_
    tel = VehicleTelemetry("uav", 1, env, None)
    uo = UAVObserver(SensorGeometry.from_layout(env.layout))
    _feed(tel.frames(env, 100), 1, uo)
    assert np.array_equal(uo.observation(np.zeros(4, np.float32))[UAV_OBS_SLICES["down_victim"]], want)
    env.uav.x, env.uav.y = 3.0, 0.0  # back at the start: no detection in the next tick
    _feed(tel.frames(env, 200), 1, uo)
    assert uo.observation(np.zeros(4, np.float32))[UAV_OBS_SLICES["down_victim"]].sum() == 0
