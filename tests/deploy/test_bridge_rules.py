"""The flight bridge's rules, fast (the mutation selection for ``deploy/bridge.py``).

The bridge is driven in-process: frames packed as each vehicle would send them go through the
side's own reader into ``_on_frame``, what it sends is caught by an in-memory link and parsed
back, and its clock is a hand-moved one (``Clock``), so each retry, timeout and stale rule is
pinned at its exact boundary without sleeping. The models are tiny hand-made ONNX graphs and the
manifest is the export's layout (``deploy.manifest``) for the original mine, written once per
session; a few tests run ``run()`` itself over loopback UDP. The observation is compared with the
env's own, tick by tick, from the SITL's telemetry of a real episode.
"""
from __future__ import annotations

import json
import math
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

pytest.importorskip("onnxruntime")
onnx = pytest.importorskip("onnx")

import deploy.bridge as br  # noqa: E402
from deploy import autopilot as ap  # noqa: E402
from deploy import px4  # noqa: E402
from deploy.bridge import FlightBridge, VehicleLost, VehicleRefused  # noqa: E402
from deploy.link import free_udp_ports  # noqa: E402
from deploy.manifest import SCHEMA, SCHEMA_VERSION, action_mapping, observation_fields, sha256_file  # noqa: E402
from minesar.mavlink import FrameReader, FrameWriter, RateThrustCommand, command_to_action  # noqa: E402
from minesar.mavlink.commands import CommandScales, action_to_command  # noqa: E402
from minesar.mavlink.episode import (AgentDone, AgentOutcome, EpisodeEnd, EpisodeReady, EpisodeStart,  # noqa: E402
                                     encode_episode)
from minesar.mavlink.ids import (AUTOPILOT_COMPONENT, BRIDGE_COMPONENT, BRIDGE_SYSTEM_ID, SENSOR_COMPONENT,  # noqa: E402
                                 UAV_SYSTEM_ID, UGV_SYSTEM_ID)
from minesar.mavlink.observation import SensorGeometry  # noqa: E402
from minesar.mavlink.ugv_setpoint import UGV_FRAME, UGV_TYPE_MASK, decode_ugv_setpoint  # noqa: E402
from minesar.sim.spec import OBS_DIM, UAV_OBS_SLICES, UGV_OBS_SLICES  # noqa: E402

OPSET = 18
SLOT = UAV_OBS_SLICES["prev_action"]


# ---------------------------------------------------------------- the policy folder

def _uav_graph(path: Path) -> None:
    """action = prev_action + 0.25: each tick's action is the previous one's plus 0.25."""
    from onnx import TensorProto, helper
    s = UAV_OBS_SLICES["prev_action"]
    inits = [helper.make_tensor("starts", TensorProto.INT64, [1], [s.start]),
             helper.make_tensor("ends", TensorProto.INT64, [1], [s.stop]),
             helper.make_tensor("axes", TensorProto.INT64, [1], [1]),
             helper.make_tensor("off", TensorProto.FLOAT, [], [0.25])]
    nodes = [helper.make_node("Slice", ["obs", "starts", "ends", "axes"], ["prev"]),
             helper.make_node("Add", ["prev", "off"], ["action"])]
    _save(path, nodes, inits, "uav", TensorProto.FLOAT, ["N", 4])


def _ugv_graph(path: Path) -> None:
    """action = argmax of the first 8 lidar fractions (the index of the farthest of beams 0..7)."""
    from onnx import TensorProto, helper
    inits = [helper.make_tensor("starts", TensorProto.INT64, [1], [0]),
             helper.make_tensor("ends", TensorProto.INT64, [1], [8]),
             helper.make_tensor("axes", TensorProto.INT64, [1], [1])]
    nodes = [helper.make_node("Slice", ["obs", "starts", "ends", "axes"], ["head"]),
             helper.make_node("ArgMax", ["head"], ["action"], axis=1, keepdims=0)]
    _save(path, nodes, inits, "ugv", TensorProto.INT64, ["N"])


def _save(path: Path, nodes, inits, agent: str, out_type, out_shape) -> None:
    from onnx import TensorProto, helper
    obs = helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", OBS_DIM[agent]])
    act = helper.make_tensor_value_info("action", out_type, out_shape)
    model = helper.make_model(helper.make_graph(nodes, agent, [obs], [act], inits),
                              opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = 8
    onnx.save(model, str(path))


def _write_policy(d: Path, agents: tuple[str, ...]) -> Path:
    from minesar.sim import make_env
    env = make_env("original")
    envm = env.manifest()
    geom = SensorGeometry.from_layout(env.layout)
    d.mkdir(parents=True, exist_ok=True)
    spec = {}
    for agent in agents:
        f = d / f"{agent}.onnx"
        (_uav_graph if agent == "uav" else _ugv_graph)(f)
        spec[agent] = {"model": {"file": f.name, "sha256": sha256_file(f)},
                       "observation": observation_fields(agent, geom),
                       "action": action_mapping(agent, env.command_scales, env.ugv_params.turn_rate,
                                                env.ugv_params.speed_scale)}
    manifest = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "control_hz": float(envm["control_hz"]),
                "sensors": {"uav_forward_range": geom.uav_forward_range, "uav_down_range": geom.uav_down_range,
                            "down_beam_tilt_deg": geom.down_beam_tilt_deg, "ugv_lidar_range": geom.ugv_lidar_range},
                "vehicle": {"uav_params": envm["uav_params"]}, "agents": spec,
                "provenance": {"source": "hand-made graphs"}}
    (d / "manifest.json").write_text(json.dumps(manifest))
    return d


@pytest.fixture(scope="session")
def policy_dir(tmp_path_factory) -> Path:
    return _write_policy(tmp_path_factory.mktemp("bridge-rules") / "both", ("uav", "ugv"))


@pytest.fixture(scope="session")
def uav_only_dir(tmp_path_factory) -> Path:
    return _write_policy(tmp_path_factory.mktemp("bridge-rules") / "uav", ("uav",))


# ---------------------------------------------------------------- doubles: link, clock, policies

class FakeLink:
    """An in-memory link: what the bridge sends, parsed back."""

    def __init__(self, spec: str = "fake:0") -> None:
        self.spec, self.frames, self.closed = spec, [], False

    def send(self, frame: bytes) -> bool:
        self.frames.append(frame)
        return True

    def messages(self) -> list:
        r = FrameReader()
        return [m for f in self.frames for m in r.read(f)]

    def close(self) -> None:
        self.closed = True


class Clock:
    """``time`` as the bridge module sees it, moved by hand."""

    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def monotonic(self) -> float:
        return self.t

    def perf_counter(self) -> float:
        return self.t

    def time(self) -> float:
        return self.t


class Scripted:
    """A policy double: records each observation and answers from a script (its last entry
    repeats); ``times_us`` as OnnxPolicy keeps it."""

    def __init__(self, answers: list) -> None:
        self.answers, self.seen, self.times_us = list(answers), [], []

    def act(self, obs):
        self.seen.append(np.array(obs))
        self.times_us.append(1.0)
        return self.answers.pop(0) if len(self.answers) > 1 else self.answers[0]


@pytest.fixture
def clock(monkeypatch) -> Clock:
    c = Clock()
    monkeypatch.setattr(br, "time", c)
    return c


def make_bridge(policy, ugv: bool = True, **kw) -> FlightBridge:
    logs: list[str] = []
    b = FlightBridge(policy, "udpin:127.0.0.1:0", "udpin:127.0.0.1:0" if ugv else None, log=logs.append, **kw)
    for s in b.sides.values():
        s.link.close()
        s.link = FakeLink(s.link.spec)
    b.logs = logs  # type: ignore[attr-defined]
    return b


@pytest.fixture
def bridge(policy_dir, clock):
    b = make_bridge(policy_dir)
    yield b
    b.close()


def feed(b: FlightBridge, side: str, msg, sysid: int | None = None, comp: int = AUTOPILOT_COMPONENT,
         t_recv: float = 0.0) -> None:
    """``msg`` as the bridge receives it: MAVLink 2 bytes from ``sysid``/``comp`` through the side's reader."""
    sysid = b.sides[side].system_id if sysid is None else sysid
    for m in b.sides[side].reader.read(FrameWriter(sysid, comp).pack(msg)):
        b._on_frame(b.sides[side], m, t_recv)


def heartbeat(autopilot: int = M.MAV_AUTOPILOT_PX4, mode: int = px4.MODE_HOLD, armed: bool = False,
              mav_type: int = M.MAV_TYPE_QUADROTOR):
    base = px4.BASE_CUSTOM | (px4.BASE_ARMED if armed else 0)
    return M.MAVLink_heartbeat_message(mav_type, autopilot, base, mode, M.MAV_STATE_STANDBY, 3)


def sent(b: FlightBridge, side: str, kind: str | None = None) -> list:
    ms = b.sides[side].link.messages()
    return [m for m in ms if kind is None or m.get_type() == kind]


def commands(b: FlightBridge, side: str) -> list[tuple]:
    return [(m.command, m.param1, m.param2, m.param3) for m in sent(b, side, "COMMAND_LONG")]


def clear(b: FlightBridge) -> None:
    for s in b.sides.values():
        s.link.frames.clear()


def uav_sensors_frames(b: FlightBridge, tick: int, pos=(1.0, 2.0, -1.5), q=(1.0, 0.0, 0.0, 0.0)) -> list:
    """One tick of UAV telemetry (nothing within range, no victim), position last."""
    L = b.uav_obs.geometry
    out = [M.MAVLink_obstacle_distance_message(tick * 1000, 0, [int(L.uav_forward_range * 100) + 1] * 72, 5,
                                               0, int(L.uav_forward_range * 100), 5.0, 0.0, M.MAV_FRAME_BODY_FRD)]
    for k in range(7):
        out.append(M.MAVLink_distance_sensor_message(tick, 0, int(L.uav_down_range * 100),
                                                     int(L.uav_down_range * 100) + 1, 0, k, 100, 0, 0, 0,
                                                     [1, 0, 0, 0], 0))
    out.append(M.MAVLink_attitude_quaternion_message(tick, *q, 0.0, 0.0, 0.0, [0, 0, 0, 0]))
    out.append(M.MAVLink_local_position_ned_message(tick, *pos, 0.0, 0.0, 0.0))
    return out


def ugv_sensors_frames(b: FlightBridge, tick: int, pos=(3.0, 4.0, 0.0), yaw: float = 0.0,
                       ranges_cm: list[int] | None = None) -> list:
    R = int(b.ugv_obs.geometry.ugv_lidar_range * 100)
    d = [65535] * 72
    for k, a in enumerate(range(-90, 91, 10)):
        d[(a // 5) % 72] = (ranges_cm or [R + 1] * 19)[k]
    return [M.MAVLink_obstacle_distance_message(tick * 1000, 0, d, 5, 0, R, 5.0, 0.0, M.MAV_FRAME_BODY_FRD),
            M.MAVLink_attitude_message(tick, 0.0, 0.0, yaw, 0.0, 0.0, 0.0),
            M.MAVLink_local_position_ned_message(tick, *pos, 0.0, 0.0, 0.0)]


def tick(b: FlightBridge, side: str, t: int, **kw) -> None:
    for m in (uav_sensors_frames if side == "uav" else ugv_sensors_frames)(b, t, **kw):
        feed(b, side, m)


def px4_ready(b: FlightBridge) -> None:
    for name in b.sides:
        feed(b, name, heartbeat())
        b.sides[name].sending = True  # as run() starts


def start_episode(b: FlightBridge, k: int = 0) -> None:
    feed(b, "uav", encode_episode(EpisodeReady(k), 0))
    feed(b, "uav", encode_episode(EpisodeStart(k), 0))


# ---------------------------------------------------------------- construction

def test_construction_ids_policies_and_a_missing_ugv_model(policy_dir, uav_only_dir) -> None:
    b = FlightBridge(policy_dir, "udpin:127.0.0.1:0", "udpin:127.0.0.1:0", log=lambda s: None)
    try:
        assert {a: s.system_id for a, s in b.sides.items()} == {"uav": UAV_SYSTEM_ID, "ugv": UGV_SYSTEM_ID}
        assert [s.link.mode for s in b.sides.values()] == ["udpin", "udpin"]
        assert b.sides["uav"].decoder.source_system == UAV_SYSTEM_ID
        assert b.sides["ugv"].decoder.source_system == UGV_SYSTEM_ID
        assert set(b.policies) == {"uav", "ugv"} and b.policies["ugv"].agent == "ugv"
        assert b.policies["uav"].agent == "uav"
        assert b.scales == CommandScales()  # the manifest's (the env's defaults)
        cmds = b.manifest["agents"]["ugv"]["action"]["commands"]
        assert b.ugv_table == [(c["vx"], c["yaw_rate"]) for c in cmds] and len(b.ugv_table) == 8
        assert b.tilt_guard.max_tilt == pytest.approx(math.radians(b.manifest["vehicle"]["uav_params"]["max_tilt_deg"]))
        assert b.tilt_guard.lookahead == 0.15
        assert (b.stale_s, b.lost_s, b.connect_timeout_s) == (0.5, 3.0, 30.0)
        assert b.sensor_link is None and b.tlog is None and b.reboot_stuck_s is None and b.tilt_guard_mode is None
        assert b.episodes_wanted is None and b.running is False and b.announced is False and b.episode is None
        assert b.latency_ms == {"uav": [], "ugv": []} and b.results == [] and b.episode_outcomes == {}
        assert b.uav_prev.tolist() == [0.0] * 4 and b.ugv_prev == -1 and b.ugv_sent == -1
        assert b.uav_sent.dtype == np.float32 and b.uav_prev.dtype == np.float32
        assert b._ugv_pending is None and b.stop is False
    finally:
        b.close()
    with pytest.raises(ValueError) as e:
        FlightBridge(uav_only_dir, "udpin:127.0.0.1:0", "udpin:127.0.0.1:0")
    assert str(e.value) == f"{uav_only_dir}: no UGV model in the manifest, cannot fly --ugv"
    b = FlightBridge(uav_only_dir, "udpin:127.0.0.1:0", None, episodes=2, stale_s=0.2, lost_s=1.0,
                     connect_timeout_s=4.0, tilt_guard=False, reboot_stuck_s=9.0)
    try:
        assert list(b.sides) == ["uav"] and list(b.policies) == ["uav"] and b.latency_ms == {"uav": []}
        assert (b.episodes_wanted, b.stale_s, b.lost_s, b.connect_timeout_s) == (2, 0.2, 1.0, 4.0)
        assert b.tilt_guard_mode is False and b.reboot_stuck_s == 9.0
    finally:
        b.close()


def test_the_onnx_graphs_are_what_is_flown(policy_dir, clock) -> None:
    """The manifest's models act: the UAV graph adds 0.25 to the previous action each running tick
    (so the action sent grows 0.25, 0.5, 0.75, 1, 1: clipped), the UGV graph picks the farthest beam."""
    b = make_bridge(policy_dir)
    px4_ready(b)
    start_episode(b)
    R = int(b.ugv_obs.geometry.ugv_lidar_range * 100)
    for t in range(1, 6):
        tick(b, "uav", t * 100)
        tick(b, "ugv", t * 100, ranges_cm=[100] * 5 + [R] + [100] * 13)
    got = [command_to_action(RateThrustCommand(m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust),
                             b.scales) for m in sent(b, "uav", "SET_ATTITUDE_TARGET")]
    np.testing.assert_allclose(np.array(got)[:, 0], [0.25, 0.5, 0.75, 1.0, 1.0], atol=1e-6)
    ugv = [decode_ugv_setpoint(m, UGV_SYSTEM_ID) for m in sent(b, "ugv", "SET_POSITION_TARGET_LOCAL_NED")]
    assert [(u.forward_m_s, u.yaw_rate_rad_s) for u in ugv] == [b.ugv_table[5]] * 5
    assert b.ugv_sent == 5 and b.ugv_prev == 5
    s = b.summary()
    assert s["onnx_inference"]["uav"]["n"] == 5 and s["onnx_inference"]["ugv"]["n"] == 5
    assert s["latency_telemetry_to_setpoint"]["uav"]["n"] == 5
    b.close()


# ---------------------------------------------------------------- observations, actions, setpoints

def test_observation_and_actions_equal_the_envs_tick_by_tick(policy_dir, clock) -> None:
    """The SITL's telemetry of a real episode in, the bridge's observation equals the env's at every
    tick (ranges to the wire's half centimetre), previous actions included; what is sent decodes
    to the action the policy chose (clipped), and the env is stepped with it."""
    from deploy.sitl import VehicleTelemetry
    from minesar.sim import make_env
    env = make_env("original")
    obs, _ = env.reset(seed=7)
    tel = {a: VehicleTelemetry(a, sid, env, None) for a, sid in (("uav", UAV_SYSTEM_ID), ("ugv", UGV_SYSTEM_ID))}
    b = make_bridge(policy_dir)
    px4_ready(b)
    rng = np.random.default_rng(3)
    uav_script = [rng.uniform(-1.3, 1.3, 4).astype(np.float32) for _ in range(12)]
    ugv_script = [int(i) for i in rng.integers(0, 8, 12)]
    b.policies = {"uav": Scripted(uav_script), "ugv": Scripted(ugv_script)}
    start_episode(b)
    L = env.layout
    tol = {"uav": np.full(OBS_DIM["uav"], 1e-6), "ugv": np.full(OBS_DIM["ugv"], 2e-5)}
    tol["uav"][UAV_OBS_SLICES["forward_ranges"]] = 0.005 / L.uav_forward_range + 1e-6
    tol["uav"][UAV_OBS_SLICES["down_ranges"]] = 0.005 / L.uav_down_range + 1e-6
    tol["ugv"][UGV_OBS_SLICES["ranges"]] = 0.005 / L.ugv_lidar_range + 1e-6
    n = 0
    for k in range(1, 11):
        t_ms = k * 100
        for agent in ("uav", "ugv"):
            r = FrameReader()
            for f in tel[agent].frames(env, t_ms):
                for m in r.read(f):
                    b._on_frame(b.sides[agent], m, 0.0)
        for agent in ("uav", "ugv"):
            got = b.policies[agent].seen[-1]
            assert len(b.policies[agent].seen) == k
            assert np.all(np.abs(got - obs[agent]) <= tol[agent]), (agent, k, got - obs[agent])
        uav_act = np.clip(uav_script[k - 1], -1, 1)
        (m,) = sent(b, "uav", "SET_ATTITUDE_TARGET")[-1:]
        assert m.time_boot_ms == t_ms
        np.testing.assert_allclose([m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust],
                                   list(vars(action_to_command(uav_act, b.scales)).values()), atol=1e-6)
        (g,) = sent(b, "ugv", "SET_POSITION_TARGET_LOCAL_NED")[-1:]
        sp = decode_ugv_setpoint(g, UGV_SYSTEM_ID)
        assert g.time_boot_ms == t_ms and (sp.forward_m_s, sp.yaw_rate_rad_s) == pytest.approx(
            b.ugv_table[ugv_script[k - 1]], abs=1e-6)
        obs, _, term, trunc, _ = env.step({"uav": uav_act, "ugv": ugv_script[k - 1]})
        n += 1
        if any(term.values()) or any(trunc.values()):
            break
    assert n >= 5
    assert b.summary()["unknown_ranges"] == {}


def test_previous_actions_advance_only_while_running_and_reset_per_episode(bridge) -> None:
    b = bridge
    px4_ready(b)
    a1, a2 = np.array([0.1, -0.2, 0.3, 0.4], np.float32), np.array([-0.5, 0.6, -0.7, 0.8], np.float32)
    b.policies = {"uav": Scripted([a1, a2]), "ugv": Scripted([3, 6])}
    feed(b, "uav", encode_episode(EpisodeReady(0), 0))   # announced, not running
    tick(b, "uav", 100)
    tick(b, "ugv", 100)
    tick(b, "uav", 200)
    tick(b, "ugv", 200)
    # frozen: PX4 flies the policy on the stand, but nothing it sent counts as a previous action
    assert len(b.policies["uav"].seen) == 2 and b.policies["uav"].seen[1][SLOT].tolist() == [0.0] * 4
    assert b.policies["ugv"].seen[1][UGV_OBS_SLICES["prev_action"]].tolist() == [0.0] * 8
    assert b.uav_sent.tolist() == pytest.approx(a2.tolist()) and b.ugv_sent == 6
    feed(b, "uav", encode_episode(EpisodeStart(0), 0))
    tick(b, "uav", 300)
    tick(b, "ugv", 300)
    np.testing.assert_array_equal(b.policies["uav"].seen[2][SLOT], a2)
    onehot = b.policies["ugv"].seen[2][UGV_OBS_SLICES["prev_action"]]
    assert onehot.tolist() == [0, 0, 0, 0, 0, 0, 1, 0]
    tick(b, "uav", 300)   # the same tick again: nothing acts twice
    tick(b, "ugv", 250)   # an older tick: nothing
    assert len(b.policies["uav"].seen) == 3 and len(b.policies["ugv"].seen) == 3
    assert b.sides["uav"].acted_tick == 300 and b.sides["ugv"].acted_tick == 300
    tick(b, "uav", 400)
    np.testing.assert_array_equal(b.policies["uav"].seen[3][SLOT], a2)  # the script repeats a2
    feed(b, "uav", encode_episode(EpisodeEnd(0, True), 0))
    feed(b, "uav", encode_episode(EpisodeReady(1), 0))  # a new episode: previous actions are none again
    assert b.uav_prev.tolist() == [0.0] * 4 and b.uav_sent.tolist() == [0.0] * 4
    assert b.ugv_prev == -1 and b.ugv_sent == -1
    feed(b, "uav", encode_episode(EpisodeStart(1), 0))
    tick(b, "uav", 500)
    tick(b, "ugv", 500)
    assert b.policies["uav"].seen[-1][SLOT].tolist() == [0.0] * 4
    assert b.policies["ugv"].seen[-1][UGV_OBS_SLICES["prev_action"]].tolist() == [0.0] * 8


def test_uav_setpoint_encoding(bridge) -> None:
    b = bridge
    px4_ready(b)
    b.policies["uav"] = Scripted([np.array([2.0, -0.5, 0.25, -3.0], np.float32)])
    start_episode(b)
    tick(b, "uav", 1234)
    (m,) = sent(b, "uav", "SET_ATTITUDE_TARGET")
    assert (m.get_srcSystem(), m.get_srcComponent()) == (BRIDGE_SYSTEM_ID, BRIDGE_COMPONENT)
    assert (m.target_system, m.target_component, m.type_mask) == (UAV_SYSTEM_ID, AUTOPILOT_COMPONENT, 128)
    assert m.time_boot_ms == 1234 and list(m.q) == [1.0, 0.0, 0.0, 0.0]
    s = b.scales
    assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust) == pytest.approx(
        (s.max_roll_rate, -0.5 * s.max_pitch_rate, 0.25 * s.max_yaw_rate, 0.0))
    assert b.uav_sent.tolist() == [1.0, -0.5, 0.25, -1.0] and b.uav_sent.dtype == np.float32
    assert b.sides["uav"].setpoints_sent == 1 and len(b.latency_ms["uav"]) == 1
    b._send_uav(2**32 + 77, 0.0)  # the wire's uint32 wraps
    assert sent(b, "uav", "SET_ATTITUDE_TARGET")[-1].time_boot_ms == 77 and b.sides["uav"].setpoints_sent == 2


def test_uav_sends_nothing_until_its_telemetry_is_complete_or_when_not_sending(bridge) -> None:
    b = bridge
    px4_ready(b)
    for m in uav_sensors_frames(b, 100)[1:]:  # no OBSTACLE_DISTANCE yet
        feed(b, "uav", m)
    assert sent(b, "uav", "SET_ATTITUDE_TARGET") == [] and b.sides["uav"].acted_tick == 100
    b.sides["uav"].sending = False
    tick(b, "uav", 200)
    assert sent(b, "uav", "SET_ATTITUDE_TARGET") == []
    b.sides["uav"].sending = True
    tick(b, "uav", 300)
    assert len(sent(b, "uav", "SET_ATTITUDE_TARGET")) == 1


def test_ugv_setpoint_encoding_and_the_wait_for_the_uavs_tick(bridge) -> None:
    b = bridge
    px4_ready(b)
    b.policies = {"uav": Scripted([np.zeros(4, np.float32)]), "ugv": Scripted([7])}
    start_episode(b)
    tick(b, "ugv", 100, pos=(3.0, 4.0, 0.0))  # before the UAV has any position: waits for it
    assert b._ugv_pending == (100, 0.0) and sent(b, "ugv", "SET_POSITION_TARGET_LOCAL_NED") == []
    tick(b, "uav", 100, pos=(6.0, 8.0, -1.0))  # the UAV's tick 100 releases it
    assert b._ugv_pending is None
    (m,) = sent(b, "ugv", "SET_POSITION_TARGET_LOCAL_NED")
    assert (m.get_srcSystem(), m.get_srcComponent()) == (BRIDGE_SYSTEM_ID, BRIDGE_COMPONENT)
    assert (m.target_system, m.target_component) == (UGV_SYSTEM_ID, AUTOPILOT_COMPONENT)
    assert (m.coordinate_frame, m.type_mask, m.time_boot_ms) == (UGV_FRAME, UGV_TYPE_MASK, 100)
    vx, w = b.ugv_table[7]
    assert (m.vx, m.vy, m.vz, m.yaw_rate) == pytest.approx((vx, 0.0, 0.0, w))
    assert b.ugv_sent == 7 and b.sides["ugv"].setpoints_sent == 1 and len(b.latency_ms["ugv"]) == 1
    obs = b.policies["ugv"].seen[0]
    np.testing.assert_allclose(obs[UGV_OBS_SLICES["uav_rel"]], [3.0, 4.0], atol=1e-6)  # the UAV of tick 100
    tick(b, "ugv", 200)
    tick(b, "uav", 150)  # an older UAV tick does not release the UGV's 200
    assert b._ugv_pending == (200, 0.0)
    tick(b, "uav", 250)
    assert b._ugv_pending is None and len(sent(b, "ugv", "SET_POSITION_TARGET_LOCAL_NED")) == 2
    assert b.sides["ugv"].setpoints_sent == 2
    tick(b, "uav", 300)
    tick(b, "ugv", 300)  # the UAV already has tick 300: the UGV acts at once
    assert b._ugv_pending is None and len(sent(b, "ugv", "SET_POSITION_TARGET_LOCAL_NED")) == 3


def test_ugv_without_a_uav_position_uses_the_origin(bridge) -> None:
    b = bridge
    px4_ready(b)
    b.policies["ugv"] = Scripted([1])
    start_episode(b)
    tick(b, "ugv", 100, pos=(3.0, 4.0, 0.0))
    b._act_ugv(*b._ugv_pending)  # the wait is over (run() after 50 ms)
    np.testing.assert_allclose(b.policies["ugv"].seen[0][UGV_OBS_SLICES["uav_rel"]], [-3.0, -4.0], atol=1e-6)
    b.sides["ugv"].sending = False
    tick(b, "ugv", 200)
    b._act_ugv(*b._ugv_pending)
    assert len(b.policies["ugv"].seen) == 1


def test_ugv_waits_at_most_50_ms_in_run(policy_dir) -> None:
    """run(): a UGV tick the UAV never matches is acted on once 50 ms have passed."""
    pu, pg = free_udp_ports(2)
    b = FlightBridge(policy_dir, f"udpin:127.0.0.1:{pu}", f"udpin:127.0.0.1:{pg}", log=lambda s: None)
    b.policies["ugv"] = Scripted([2])
    feed(b, "ugv", heartbeat())
    got: list[float] = []
    real = b._act_ugv

    def act(t, t_recv):
        got.append(time.perf_counter() - t_recv)
        real(t, t_recv)
        b.stop = True
    b._act_ugv = act
    for m in ugv_sensors_frames(b, 100):
        feed(b, "ugv", m, t_recv=time.perf_counter())
    assert b._ugv_pending is not None
    t0 = time.perf_counter()
    waker = Peer(pu, UAV_SYSTEM_ID)

    def wake() -> None:  # a loop that blocks in select until a frame comes still ends, and fails below
        b.stop = True
        waker.send(heartbeat())
    timer = threading.Timer(2.0, wake)
    timer.start()
    try:
        b.run()
    finally:
        timer.cancel()
        b.close()
        waker.close()
    # select wakes every 10 ms: the UGV acts soon after its 50 ms, never seconds later
    assert len(got) == 1 and 0.05 < got[0] < 0.5 and time.perf_counter() - t0 < 0.5


# ---------------------------------------------------------------- ArduPilot: the frozen stand, the tilt guard

def test_ardupilot_holds_level_at_hover_thrust_until_the_start(bridge) -> None:
    b = bridge
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, mode=0))
    b.sides["uav"].sending = True
    b.policies["uav"] = Scripted([np.array([0.9, 0.9, 0.9, 0.9], np.float32)])
    tick(b, "uav", 100)  # a sortie (nothing announced): the policy flies
    feed(b, "uav", encode_episode(EpisodeReady(0), 0))
    tick(b, "uav", 200)  # announced, not started: level, hover thrust, no policy
    feed(b, "uav", encode_episode(EpisodeStart(0), 0))
    tick(b, "uav", 300)
    ms = sent(b, "uav", "SET_ATTITUDE_TARGET")
    assert len(ms) == 3 and len(b.policies["uav"].seen) == 2
    m = ms[1]
    assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate) == (0.0, 0.0, 0.0)
    assert m.thrust == pytest.approx(b.scales.hover_thrust) and m.time_boot_ms == 200
    assert ms[2].thrust == pytest.approx(0.95) and ms[2].body_roll_rate == pytest.approx(0.9 * b.scales.max_roll_rate)
    # what was sent on the stand counts as no action
    np.testing.assert_array_equal(b.policies["uav"].seen[1][SLOT], [0.0] * 4)
    feed(b, "uav", encode_episode(AgentDone("uav", AgentOutcome.COLLIDED), 0))
    tick(b, "uav", 350)  # its part ended: back on the stand (level, hover thrust), no policy
    m = sent(b, "uav", "SET_ATTITUDE_TARGET")[-1]
    assert (m.time_boot_ms, m.type_mask) == (350, 0) and m.thrust == pytest.approx(b.scales.hover_thrust)
    assert len(b.policies["uav"].seen) == 2
    feed(b, "uav", encode_episode(EpisodeReady(1), 0))
    tick(b, "uav", 400)
    assert b.uav_sent.tolist() == [0.0] * 4 and b.uav_sent.dtype == np.float32


def test_ardupilot_on_the_stand_targets_level_at_its_heading_and_scales_thrust_to_its_hover(bridge) -> None:
    # a zero-rate command would leave ArduCopter's attitude target wherever BRAKE left it while the
    # stand holds the vehicle level: the error winds up its integrators until the motors saturate
    b = bridge
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, mode=0))
    b.sides["uav"].sending = True
    b.thrust_scale = 0.5          # MOT_THST_HOVER 0.25 read in the preflight
    b.sides["uav"].frame_offset = (1.0, 2.0, 0.0, math.radians(50))   # the firmware's frame: turned 50 deg
    b.policies["uav"] = Scripted([np.array([0.0, 0.0, 0.0, 1.0], np.float32)])
    feed(b, "uav", encode_episode(EpisodeReady(0), 0))
    yawed_tilted = (math.cos(math.radians(15)) * math.cos(math.radians(5)), math.sin(math.radians(5)), 0.0,
                    math.sin(math.radians(15)) * math.cos(math.radians(5)))   # about 30 deg yaw, 10 deg roll (local)
    tick(b, "uav", 100, q=yawed_tilted)
    feed(b, "uav", encode_episode(EpisodeStart(0), 0))
    tick(b, "uav", 200, q=yawed_tilted)
    stand, flying = sent(b, "uav", "SET_ATTITUDE_TARGET")
    assert stand.type_mask == 0 and flying.type_mask == 128
    w, x, y, z = stand.q
    assert abs(x) < 1e-6 and abs(y) < 1e-6                     # level
    local_yaw = math.degrees(2 * math.atan2(z, w))
    want = math.degrees(math.atan2(2 * (yawed_tilted[0] * yawed_tilted[3] + yawed_tilted[1] * yawed_tilted[2]),
                                   1 - 2 * (yawed_tilted[2] ** 2 + yawed_tilted[3] ** 2)))
    assert local_yaw == pytest.approx(want, abs=1e-3)           # the heading it stands at, in its own frame
    assert stand.thrust == pytest.approx(0.5 * b.scales.hover_thrust)   # its hover, not the policy's
    assert flying.thrust == pytest.approx(0.5 * 1.0)            # full policy thrust (1.0) scaled alike


def test_before_its_heartbeat_a_vehicle_gets_the_contracts_rates_not_an_attitude(bridge) -> None:
    b = bridge
    b.sides["uav"].sending = True
    feed(b, "uav", encode_episode(EpisodeReady(0), 0))
    tick(b, "uav", 100)
    (m,) = sent(b, "uav", "SET_ATTITUDE_TARGET")
    assert b.sides["uav"].profile is None and m.type_mask == 128   # a PX4 vehicle refuses any other mask


TILTED = (math.cos(math.radians(13)), math.sin(math.radians(13)), 0.0, 0.0)  # rolled 26 deg right


@pytest.mark.parametrize("autopilot, mode, want_limited", [
    (M.MAV_AUTOPILOT_ARDUPILOTMEGA, None, True), (M.MAV_AUTOPILOT_PX4, None, False),
    (M.MAV_AUTOPILOT_PX4, True, True), (M.MAV_AUTOPILOT_ARDUPILOTMEGA, False, False)])
def test_tilt_guard_by_autopilot_unless_told(policy_dir, clock, autopilot, mode, want_limited) -> None:
    b = make_bridge(policy_dir, ugv=False, tilt_guard=mode)
    feed(b, "uav", heartbeat(autopilot, mode=0))
    b.sides["uav"].sending = True
    b.policies["uav"] = Scripted([np.array([1.0, 0.0, 0.0, 0.0], np.float32)])  # roll further right
    tick(b, "uav", 100, q=TILTED)
    (m,) = sent(b, "uav", "SET_ATTITUDE_TARGET")
    assert b.tilt_guard.limited == int(want_limited)
    if want_limited:
        assert m.body_roll_rate < 0.0  # past the 25 deg cone: a rate back towards it
    else:
        assert m.body_roll_rate == pytest.approx(b.scales.max_roll_rate)
    b.close()


# ---------------------------------------------------------------- frames: who is heard

def test_frames_from_other_systems_and_components(bridge) -> None:
    b = bridge
    uav = b.sides["uav"]
    feed(b, "uav", heartbeat(), sysid=UGV_SYSTEM_ID)
    feed(b, "uav", M.MAVLink_local_position_ned_message(100, 1, 2, 3, 0, 0, 0), sysid=9)
    assert uav.heard is None and uav.profile is None and uav.seen_ids is None and b.uav_obs.position is None
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_INVALID))  # a ground station's / companion's heartbeat
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA), comp=SENSOR_COMPONENT)  # another component
    assert uav.profile is None and uav.mode == -1 and uav.heard == 1000.0
    assert uav.seen_ids == {M.MAVLINK_MSG_ID_HEARTBEAT}
    feed(b, "uav", M.MAVLink_attitude_message(1, 0, 0, 0, 0, 0, 0), comp=SENSOR_COMPONENT)
    assert uav.seen_ids == {M.MAVLINK_MSG_ID_HEARTBEAT}  # ids heard from the autopilot itself only
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_PX4, mode=px4.MODE_HOLD, armed=True))
    assert uav.profile is ap.PX4 and uav.armed and uav.mode == px4.MODE_HOLD
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, mode=0))  # the profile is the first heartbeat's
    assert uav.profile is ap.PX4 and not uav.armed and uav.mode == 0


def test_an_unknown_autopilot_is_refused(bridge) -> None:
    with pytest.raises(VehicleRefused) as e:
        feed(bridge, "ugv", heartbeat(M.MAV_AUTOPILOT_GENERIC))
    assert str(e.value) == (f"ugv (system 2): autopilot {M.MAV_AUTOPILOT_GENERIC} is neither PX4 "
                            f"({M.MAV_AUTOPILOT_PX4}) nor ArduPilot ({M.MAV_AUTOPILOT_ARDUPILOTMEGA})")


def test_heartbeat_profiles_modes_and_the_sortie_start(bridge) -> None:
    b = bridge
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, mode=0))
    feed(b, "ugv", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, mode=0, mav_type=M.MAV_TYPE_GROUND_ROVER))
    assert b.sides["uav"].profile is ap.ARDUCOPTER and b.sides["ugv"].profile is ap.ARDUROVER
    assert b.logs == [f"[bridge] uav: ArduCopter (MAV_TYPE {M.MAV_TYPE_QUADROTOR}), flying in GUIDED_NOGPS",
                      f"[bridge] ugv: ArduRover (MAV_TYPE {M.MAV_TYPE_GROUND_ROVER}), flying in GUIDED"]
    b.logs.clear()
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, mode=0))  # unchanged: nothing logged
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, mode=ap.COPTER_GUIDED_NOGPS))
    assert b.logs == ["[bridge] uav mode GUIDED_NOGPS"] and not b.running
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, mode=ap.COPTER_GUIDED_NOGPS, armed=True))
    assert b.logs == ["[bridge] uav mode GUIDED_NOGPS"]  # the mode is unchanged: nothing logged
    assert b.running  # nothing announced: armed in the flying mode is the sortie's start
    b.running = False
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, mode=ap.COPTER_BRAKE, armed=True))
    assert b.logs[-1] == "[bridge] uav mode BRAKE armed" and not b.running
    feed(b, "ugv", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, mode=ap.ROVER_HOLD, armed=True,
                             mav_type=M.MAV_TYPE_GROUND_ROVER))
    assert not b.running  # armed, not in its flying mode
    feed(b, "uav", encode_episode(EpisodeReady(0), 0))
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, mode=ap.COPTER_GUIDED_NOGPS, armed=True))
    assert not b.running  # announced: only ep_start starts


def test_px4_logs_no_profile_line(bridge) -> None:
    feed(bridge, "uav", heartbeat())
    assert bridge.logs == [] and bridge.sides["uav"].profile is ap.PX4


def test_frame_offset_maps_the_autopilots_frame_into_the_mines(bridge) -> None:
    b = bridge
    uav = b.sides["uav"]
    yaw = math.radians(30)
    feed(b, "uav", M.MAVLink_local_position_ned_system_global_offset_message(0, 10.0, 20.0, -1.0, 0.0, 0.0, yaw))
    assert uav.frame_offset == pytest.approx((10.0, 20.0, -1.0, yaw))
    c, s = math.cos(yaw), math.sin(yaw)
    # mine (2, 3) and velocity (1, -2) are, in the autopilot's frame, R(yaw) of them plus the offset
    feed(b, "uav", M.MAVLink_local_position_ned_message(100, 10.0 + 2 * c - 3 * s, 20.0 + 2 * s + 3 * c, -3.0,
                                                        c + 2 * s, s - 2 * c, 0.5))
    p = b.uav_obs.position
    assert (p.x, p.y, p.z, p.vx, p.vy, p.vz, p.time_boot_ms) == pytest.approx((2.0, 3.0, -2.0, 1.0, -2.0, 0.5, 100),
                                                                             abs=1e-5)
    hq = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))  # heading 30 deg in the autopilot's frame
    feed(b, "uav", M.MAVLink_attitude_quaternion_message(100, *hq, 0.1, 0.2, 0.3, [0, 0, 0, 0]))
    a = b.uav_obs.attitude
    assert (a.w, a.x, a.y, a.z, a.rollspeed, a.pitchspeed, a.yawspeed, a.time_boot_ms) == pytest.approx(
        (1, 0, 0, 0, 0.1, 0.2, 0.3, 100), abs=1e-6)
    rq = (math.cos(0.1), math.sin(0.1), 0.0, 0.0)  # a roll keeps its body axis; turned by -yaw about NED z
    feed(b, "uav", M.MAVLink_attitude_quaternion_message(100, *[rq[0] * hq[0], rq[1] * hq[0], rq[1] * hq[3],
                                                                 rq[0] * hq[3]], 0, 0, 0, [0, 0, 0, 0]))
    a = b.uav_obs.attitude
    assert (a.w, a.x, a.y, a.z) == pytest.approx(rq, abs=1e-6)
    feed(b, "ugv", M.MAVLink_local_position_ned_system_global_offset_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, yaw))
    feed(b, "ugv", M.MAVLink_attitude_message(100, 0.1, 0.2, math.radians(-170), 1.0, 2.0, 3.0))
    g = b.ugv_obs.attitude
    assert (g.roll, g.pitch, g.yaw, g.rollspeed, g.pitchspeed, g.yawspeed, g.time_boot_ms) == pytest.approx(
        (0.1, 0.2, math.radians(160), 1.0, 2.0, 3.0, 100), abs=1e-6)  # wrapped into (-pi, pi]
    feed(b, "ugv", M.MAVLink_attitude_message(100, 0.0, 0.0, math.radians(40), 0, 0, 0))
    assert b.ugv_obs.attitude.yaw == pytest.approx(math.radians(10), abs=1e-6)
    assert br._to_mine("other", (1.0, 2.0, 3.0, 0.4)) == "other"


def test_the_policy_sees_the_training_worlds_quaternion_sign_whatever_the_frame_map(bridge) -> None:
    """q and -q are one attitude but two observations. The world starts each episode at w > 0 and
    integrates on; ArduCopter's frame map, turned past 180 deg by earlier episodes, handed the
    policy -q, and recipe-vdr-s0 then failed every episode (0 of 25) until the map turned back."""
    b = bridge
    px4_ready(b)
    b.policies = {"uav": Scripted([np.zeros(4, np.float32)]), "ugv": Scripted([0])}
    Q = UAV_OBS_SLICES["quaternion"]
    off = math.radians(215)   # the firmware's frame is turned 215 deg from the mine's
    feed(b, "uav", M.MAVLink_local_position_ned_system_global_offset_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, off))

    def heading_q(mine_yaw_deg: float, sign: float = 1.0) -> tuple:  # as the firmware reports it, either sign
        h = math.radians(mine_yaw_deg) + off
        return tuple(sign * v for v in (math.cos(h / 2), 0.0, 0.0, math.sin(h / 2)))
    feed(b, "uav", encode_episode(EpisodeReady(0), 0))
    for t, sign in ((100, 1.0), (200, -1.0)):   # on the stand at mine heading 0, either sign from the firmware
        tick(b, "uav", t, q=heading_q(0.0, sign))
        assert b.policies["uav"].seen[-1][Q].tolist() == pytest.approx([1.0, 0.0, 0.0, 0.0], abs=1e-6)
    feed(b, "uav", encode_episode(EpisodeStart(0), 0))
    seen_w = []
    for i, yaw in enumerate(range(0, 271, 30)):   # the UAV turns on through 180 deg: the sign stays continuous
        tick(b, "uav", 300 + 100 * i, q=heading_q(yaw, 1.0 if i % 2 else -1.0))
        q = b.policies["uav"].seen[-1][Q]
        want = (math.cos(math.radians(yaw) / 2), 0.0, 0.0, math.sin(math.radians(yaw) / 2))  # the world's q
        assert q.tolist() == pytest.approx(want, abs=1e-6)
        seen_w.append(q[0])
    assert seen_w[-1] < 0   # past 180 deg the world's w is negative, and so is the policy's
    feed(b, "uav", encode_episode(EpisodeEnd(0, True), 0))
    feed(b, "uav", encode_episode(EpisodeReady(1), 0))   # a new episode starts at w >= 0 again
    tick(b, "uav", 2000, q=heading_q(200.0))
    assert b.policies["uav"].seen[-1][Q][0] > 0


def test_telemetry_updates_only_its_own_vehicles_observer(bridge) -> None:
    b = bridge
    feed(b, "ugv", M.MAVLink_local_position_ned_message(100, 1.0, 2.0, 0.0, 0, 0, 0))
    assert b.ugv_obs.position.x == 1.0 and b.uav_obs.position is None
    assert b.sides["ugv"].telemetry == 1000.0 and b.sides["uav"].telemetry is None
    feed(b, "uav", M.MAVLink_local_position_ned_message(100, 5.0, 6.0, -1.0, 0, 0, 0))
    assert b.uav_obs.position.x == 5.0 and b.ugv_obs.position.x == 1.0
    feed(b, "uav", M.MAVLink_local_position_ned_message(200, math.nan, 6.0, -1.0, 0, 0, 0))  # dropped
    assert b.uav_obs.position.x == 5.0 and b.sides["uav"].acted_tick == 100


# ---------------------------------------------------------------- PX4: streaming, arming, OFFBOARD

def test_px4_streams_then_arms_then_offboard_with_retries(bridge, clock) -> None:
    b = bridge
    px4_ready(b)
    uav = b.sides["uav"]
    clock.t += 1.0
    b._sequence(uav)
    assert commands(b, "uav") == []  # no setpoint yet: PX4 would refuse; nothing asked
    tick(b, "uav", 100)
    b._sequence(uav)
    assert commands(b, "uav") == [(px4.CMD_ARM_DISARM, 1.0, 0.0, 0.0)]
    (cmd,) = sent(b, "uav", "COMMAND_LONG")
    assert (cmd.target_system, cmd.target_component, cmd.confirmation) == (UAV_SYSTEM_ID, AUTOPILOT_COMPONENT, 0)
    assert (cmd.param4, cmd.param5, cmd.param6, cmd.param7) == (0.0, 0.0, 0.0, 0.0)
    assert uav.last_request == clock.t
    clock.t += 0.49
    b._sequence(uav)
    assert len(commands(b, "uav")) == 1  # retried no sooner than 0.5 s
    clock.t += 0.01
    b._sequence(uav)
    assert len(commands(b, "uav")) == 2
    feed(b, "uav", M.MAVLink_command_ack_message(px4.CMD_ARM_DISARM, px4.ACCEPTED, 0, 0, 255, 0))
    assert uav.armed and uav.arm_refused_since is None
    clock.t += 0.5
    b._sequence(uav)
    assert len(commands(b, "uav")) == 2  # armed, two setpoints so far: OFFBOARD waits for three
    tick(b, "uav", 200)
    b._sequence(uav)
    assert len(commands(b, "uav")) == 2
    tick(b, "uav", 300)
    b._sequence(uav)
    assert commands(b, "uav")[-1] == (px4.CMD_DO_SET_MODE, 1.0, 6.0, 0.0) and uav.requested_mode == px4.MODE_OFFBOARD
    feed(b, "uav", M.MAVLink_command_ack_message(px4.CMD_DO_SET_MODE, px4.ACCEPTED, 0, 0, 255, 0))
    assert uav.offboard_done and uav.requested_mode is None
    clock.t += 1.0
    b._sequence(uav)
    assert len(commands(b, "uav")) == 3  # done: not asked again


def test_px4_mode_ack_counts_only_for_the_flying_mode_and_while_sending(bridge, clock) -> None:
    b = bridge
    px4_ready(b)
    uav = b.sides["uav"]
    ack = lambda r: M.MAVLink_command_ack_message(px4.CMD_DO_SET_MODE, r, 0, 0, 255, 0)  # noqa: E731
    uav.requested_mode = px4.MODE_OFFBOARD
    feed(b, "uav", ack(px4.DENIED))
    assert not uav.offboard_done and uav.requested_mode is None
    uav.requested_mode = px4.MODE_HOLD
    feed(b, "uav", ack(px4.ACCEPTED))
    assert not uav.offboard_done
    uav.requested_mode, uav.sending = px4.MODE_OFFBOARD, False
    feed(b, "uav", ack(px4.ACCEPTED))
    assert not uav.offboard_done and uav.requested_mode is None
    uav.requested_mode, uav.sending = px4.MODE_OFFBOARD, True
    feed(b, "uav", M.MAVLink_command_ack_message(px4.CMD_ARM_DISARM, px4.ACCEPTED, 0, 0, 255, 0))
    assert uav.requested_mode == px4.MODE_OFFBOARD  # another command's ACK
    feed(b, "uav", ack(px4.ACCEPTED))
    assert uav.offboard_done
    # an ACK before any heartbeat (no profile) changes nothing
    ugv = b.sides["ugv"]
    ugv.profile, ugv.requested_mode = None, 5
    feed(b, "ugv", ack(px4.ACCEPTED))
    assert ugv.requested_mode == 5 and not ugv.offboard_done


def test_arm_acks(bridge, clock) -> None:
    b = bridge
    px4_ready(b)
    uav = b.sides["uav"]
    arm = lambda r: M.MAVLink_command_ack_message(px4.CMD_ARM_DISARM, r, 0, 0, 255, 0)  # noqa: E731
    feed(b, "uav", arm(px4.DENIED))
    assert not uav.armed and uav.arm_refused_since == 1000.0
    clock.t += 3
    feed(b, "uav", arm(px4.TEMPORARILY_REJECTED))
    assert uav.arm_refused_since == 1000.0  # since the first refusal
    uav.sending = False
    feed(b, "uav", arm(px4.ACCEPTED))
    assert not uav.armed and uav.arm_refused_since == 1000.0  # not flying this vehicle now
    uav.sending = True
    feed(b, "uav", arm(px4.ACCEPTED))
    assert uav.armed and uav.arm_refused_since is None
    feed(b, "uav", M.MAVLink_command_ack_message(px4.CMD_DO_SET_MODE, px4.DENIED, 0, 0, 255, 0))
    assert uav.arm_refused_since is None  # another command's refusal


def test_sequence_waits_for_profile_sending_and_asks_again_after_a_fall_out(bridge, clock) -> None:
    b = bridge
    uav = b.sides["uav"]
    b._sequence(uav)  # no heartbeat: no profile
    assert commands(b, "uav") == []
    px4_ready(b)
    uav.sending = False
    uav.setpoints_sent = 5
    clock.t += 1
    b._sequence(uav)
    assert commands(b, "uav") == []
    uav.sending, uav.armed, uav.offboard_done = True, True, True
    uav.mode = px4.MODE_HOLD
    uav.last_request = clock.t - 2.0
    b._sequence(uav)
    assert commands(b, "uav") == []  # 2 s since the request: the heartbeat may be behind
    uav.last_request = clock.t - 2.01
    b._sequence(uav)  # fell out of OFFBOARD before the start: asked again
    assert commands(b, "uav") == [(px4.CMD_DO_SET_MODE, 1.0, 6.0, 0.0)] and uav.offboard_done is False
    clear(b)
    uav.offboard_done, uav.last_request = True, clock.t - 3.0
    uav.mode = px4.MODE_OFFBOARD
    b._sequence(uav)
    assert commands(b, "uav") == []  # in OFFBOARD: nothing
    uav.mode, b.running = px4.MODE_HOLD, True
    b._sequence(uav)
    assert commands(b, "uav") == []  # running: a mode change it did not ask for is never fought


# ---------------------------------------------------------------- ArduPilot: parameters, streams, mode then arm

def ardu(b: FlightBridge, clock: Clock) -> None:
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, mode=0))
    b.sides["uav"].sending = True


def param_value(name: str, value: float):
    return M.MAVLink_param_value_message(name.encode(), value, M.MAV_PARAM_TYPE_INT8, 3, 0)


def test_ardupilot_streams_requested_at_the_control_rate(bridge, clock) -> None:
    b = bridge
    uav = b.sides["uav"]
    b._preflight(uav)  # no profile: nothing
    assert commands(b, "uav") == []
    ardu(b, clock)
    b._preflight(uav)
    hz = b.manifest["control_hz"]
    want = [(px4.CMD_SET_MESSAGE_INTERVAL, float(i), 1e6 / hz, 0.0) for i in ap.ARDUCOPTER.streams]
    assert [c for c in commands(b, "uav") if c[0] == px4.CMD_SET_MESSAGE_INTERVAL] == want
    assert uav.streams_asked == clock.t
    clear(b)
    clock.t += 1.0
    b._preflight(uav)
    assert [c for c in commands(b, "uav") if c[0] == px4.CMD_SET_MESSAGE_INTERVAL] == []  # every 2 x 0.5 s
    clock.t += 0.01
    feed(b, "uav", M.MAVLink_attitude_message(1, 0, 0, 0, 0, 0, 0))
    feed(b, "uav", M.MAVLink_local_position_ned_message(1, 0, 0, 0, 0, 0, 0))
    b._preflight(uav)
    assert [c[1] for c in commands(b, "uav") if c[0] == px4.CMD_SET_MESSAGE_INTERVAL] == [
        float(M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION), float(M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)]  # the missing ones


def test_ardupilot_parameters_read_set_then_mode_then_arm(bridge, clock) -> None:
    b = bridge
    uav = b.sides["uav"]
    ardu(b, clock)
    clock.t += 1.0
    b._sequence(uav)
    assert commands(b, "uav") == []  # parameters not checked yet: no mode, no arming
    b._preflight(uav)
    reads = sent(b, "uav", "PARAM_REQUEST_READ")
    assert [(m.param_id, m.param_index, m.target_system, m.target_component) for m in reads] == [
        ("GUID_OPTIONS", -1, UAV_SYSTEM_ID, AUTOPILOT_COMPONENT), ("ATC_ANGLE_BOOST", -1, UAV_SYSTEM_ID, 1),
        ("MOT_THST_HOVER", -1, UAV_SYSTEM_ID, 1)]
    assert uav.param_attempts == 1 and uav.param_asked == clock.t
    clear(b)
    clock.t += 0.49
    b._preflight(uav)
    assert sent(b, "uav", "PARAM_REQUEST_READ") == []  # retried every 0.5 s
    feed(b, "uav", param_value("GUID_OPTIONS", 3.0))
    feed(b, "uav", param_value("ATC_ANGLE_BOOST", 1.0))
    feed(b, "uav", param_value("MOT_THST_HOVER", 0.25))
    assert uav.params == {"GUID_OPTIONS": 3.0, "ATC_ANGLE_BOOST": 1.0, "MOT_THST_HOVER": 0.25}
    clock.t += 0.01
    b._preflight(uav)
    sets = sent(b, "uav", "PARAM_SET")
    assert [(m.param_id, m.param_value, m.param_type, m.target_system, m.target_component) for m in sets] == [
        ("GUID_OPTIONS", 11.0, M.MAV_PARAM_TYPE_INT32, UAV_SYSTEM_ID, 1),  # bit 3 added, bits 0-1 kept
        ("ATC_ANGLE_BOOST", 0.0, M.MAV_PARAM_TYPE_INT32, UAV_SYSTEM_ID, 1)]  # the hover throttle is only read
    assert not uav.params_ok and uav.param_attempts == 2 and b.thrust_scale == 1.0
    feed(b, "uav", param_value("GUID_OPTIONS", 11.0))
    feed(b, "uav", param_value("ATC_ANGLE_BOOST", 0.0))
    clock.t += 0.5
    clear(b)
    b._preflight(uav)
    assert uav.params_ok and sent(b, "uav", "PARAM_SET") == [] and sent(b, "uav", "PARAM_REQUEST_READ") == []
    done = ("[bridge] uav: GUID_OPTIONS=11, ATC_ANGLE_BOOST=0, MOT_THST_HOVER=0.25 "
            "(thrust x0.5: the policy hovers at 0.5)")
    assert b.logs[-1] == done and b.thrust_scale == 0.5
    clock.t += 0.5
    b._preflight(uav)
    assert b.logs[-1] == done and len(b.logs) == 2
    clear(b)
    b._sequence(uav)
    assert commands(b, "uav") == []  # the stream requests were commands too: 0.5 s between requests
    clock.t += 0.5
    b._sequence(uav)  # mode before arming, even with no setpoint sent
    assert commands(b, "uav") == [(px4.CMD_DO_SET_MODE, 1.0, 20.0, 0.0)]
    clock.t += 0.5
    b._sequence(uav)
    assert len(commands(b, "uav")) == 2  # not yet accepted: asked again, not armed
    feed(b, "uav", M.MAVLink_command_ack_message(px4.CMD_DO_SET_MODE, px4.ACCEPTED, 0, 0, 255, 0))
    clock.t += 0.5
    b._sequence(uav)
    assert commands(b, "uav")[-1] == (px4.CMD_ARM_DISARM, 1.0, 0.0, 0.0)
    feed(b, "uav", M.MAVLink_command_ack_message(px4.CMD_ARM_DISARM, px4.ACCEPTED, 0, 0, 255, 0))
    clock.t += 0.5
    b._sequence(uav)
    assert len(commands(b, "uav")) == 3


def test_a_real32_parameter_is_set_as_real32(bridge, clock) -> None:
    b = bridge
    req = ap.RequiredParam("X_GAIN", lambda v: v == 0.5, lambda v: 0.5, "why", integer=False)
    prof = ap.Profile("ArduCopter", 20, 17, ap.ARDUCOPTER.mode_names, ap.ARDUCOPTER.mode_params, True, False,
                      required=(req,))
    ardu(b, clock)
    b.sides["uav"].profile = prof
    feed(b, "uav", param_value("X_GAIN", 2.0))
    b._preflight(b.sides["uav"])
    (m,) = sent(b, "uav", "PARAM_SET")
    assert (m.param_id, m.param_value, m.param_type) == ("X_GAIN", 0.5, M.MAV_PARAM_TYPE_REAL32)


def refusal_after_every_attempt(b: FlightBridge, clock: Clock, answered: dict[str, float]) -> VehicleRefused:
    """What the preflight raises when only ``answered`` ever come back, after all its attempts."""
    uav = b.sides["uav"]
    ardu(b, clock)
    for name, v in answered.items():
        feed(b, "uav", param_value(name, v))
    for _ in range(br.PARAM_ATTEMPTS):
        b._preflight(uav)
        clock.t += br.RETRY_S
    assert uav.param_attempts == br.PARAM_ATTEMPTS
    assert len(sent(b, "uav", "PARAM_REQUEST_READ")) == br.PARAM_ATTEMPTS
    with pytest.raises(VehicleRefused) as e:
        b._preflight(uav)
    return e.value


def test_ardupilot_refuses_when_a_parameter_is_never_answered(bridge, clock) -> None:
    err = refusal_after_every_attempt(bridge, clock, {"ATC_ANGLE_BOOST": 0.0, "MOT_THST_HOVER": 0.5})
    g = ap.ARDUCOPTER.required[0]
    assert str(err) == (
        "uav (ArduCopter): GUID_OPTIONS never reported and could not be set to 8 (no PARAM_VALUE answered within "
        f"4 s). {g.why}. Refusing to fly: set it on the vehicle (e.g. MAVProxy: param set GUID_OPTIONS 8)")


@pytest.mark.parametrize("hover", [0.02, 0.95])
def test_ardupilot_refuses_a_hover_throttle_it_cannot_scale_to_and_never_sets_it(bridge, clock, hover) -> None:
    b = bridge
    uav = b.sides["uav"]
    ardu(b, clock)
    for name, v in (("GUID_OPTIONS", 8.0), ("ATC_ANGLE_BOOST", 0.0), ("MOT_THST_HOVER", hover)):
        feed(b, "uav", param_value(name, v))
    with pytest.raises(VehicleRefused, match=f"MOT_THST_HOVER is {hover:g}, outside what the bridge can fly with"):
        b._preflight(uav)
    assert sent(b, "uav", "PARAM_SET") == [] and b.thrust_scale == 1.0


def test_ardupilot_refuses_when_the_hover_throttle_is_never_answered(bridge, clock) -> None:
    err = str(refusal_after_every_attempt(bridge, clock, {"GUID_OPTIONS": 8.0, "ATC_ANGLE_BOOST": 0.0}))
    assert err.startswith("uav (ArduCopter): MOT_THST_HOVER never reported (no PARAM_VALUE answered within 4 s)")
    assert err.endswith("Refusing to fly: check it on the vehicle (e.g. MAVProxy: param show MOT_THST_HOVER)")


def test_ardupilot_refuses_when_a_parameter_keeps_its_value(bridge, clock) -> None:
    b = bridge
    uav = b.sides["uav"]
    ardu(b, clock)
    feed(b, "uav", param_value("GUID_OPTIONS", 8.0))
    feed(b, "uav", param_value("ATC_ANGLE_BOOST", 2.5))
    uav.param_attempts = br.PARAM_ATTEMPTS - 1
    b._preflight(uav)
    assert len(sent(b, "uav", "PARAM_SET")) == 1
    clock.t += 0.5
    with pytest.raises(VehicleRefused) as e:
        b._preflight(uav)
    assert str(e.value) == (
        "uav (ArduCopter): ATC_ANGLE_BOOST is 2.5 and could not be set to 0 (the vehicle kept the old value within "
        f"4 s). {ap.ARDUCOPTER.required[1].why}. Refusing to fly: set it on the vehicle "
        "(e.g. MAVProxy: param set ATC_ANGLE_BOOST 0)")
    assert commands(b, "uav") == [c for c in commands(b, "uav") if c[0] == px4.CMD_SET_MESSAGE_INTERVAL]


@pytest.mark.parametrize("error", [M.MAV_PARAM_ERROR_READ_ONLY, M.MAV_PARAM_ERROR_PERMISSION_DENIED,
                                   M.MAV_PARAM_ERROR_DOES_NOT_EXIST])
def test_param_error_on_a_required_parameter_refuses(bridge, clock, error) -> None:
    b = bridge
    ardu(b, clock)
    feed(b, "uav", param_value("GUID_OPTIONS", 1.0))
    with pytest.raises(VehicleRefused) as e:
        feed(b, "uav", M.MAVLink_param_error_message(255, 0, b"GUID_OPTIONS", -1, error))
    assert str(e.value) == (
        f"uav (ArduCopter): GUID_OPTIONS is 1 and could not be set to 9 (the vehicle answered PARAM_ERROR {error}). "
        f"{ap.ARDUCOPTER.required[0].why}. Refusing to fly: set it on the vehicle "
        "(e.g. MAVProxy: param set GUID_OPTIONS 9)")


def test_param_errors_that_do_not_refuse(bridge, clock) -> None:
    b = bridge
    feed(b, "uav", M.MAVLink_param_error_message(255, 0, b"GUID_OPTIONS", -1, M.MAV_PARAM_ERROR_READ_ONLY))  # no profile
    ardu(b, clock)
    feed(b, "uav", M.MAVLink_param_error_message(255, 0, b"GUID_TIMEOUT", -1, M.MAV_PARAM_ERROR_READ_ONLY))
    feed(b, "uav", M.MAVLink_param_error_message(255, 0, b"GUID_OPTIONS", -1, M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE))
    feed(b, "uav", M.MAVLink_param_error_message(255, 0, b"GUID_OPTIONS", -1, M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE))
    feed(b, "uav", M.MAVLink_param_error_message(255, 0, b"GUID_OPTIONS", -1, M.MAV_PARAM_ERROR_NO_ERROR))
    assert b.sides["uav"].profile is ap.ARDUCOPTER


def test_px4_needs_no_parameters(bridge, clock) -> None:
    b = bridge
    px4_ready(b)
    b._preflight(b.sides["uav"])
    assert b.sides["uav"].link.frames == [] and b.sides["uav"].param_attempts == 0


def test_stuck_ardupilot_is_rebooted_only_when_asked(policy_dir, clock) -> None:
    b = make_bridge(policy_dir, ugv=False, reboot_stuck_s=10.0)
    uav = b.sides["uav"]
    ardu(b, clock)
    uav.params_ok, uav.offboard_done, uav.mode, uav.param_attempts, uav.seen_ids = True, True, 20, 3, {1}
    feed(b, "uav", M.MAVLink_command_ack_message(px4.CMD_ARM_DISARM, px4.FAILED, 0, 0, 255, 0))
    clock.t += 10.0
    b._sequence(uav)
    assert commands(b, "uav") == [(px4.CMD_ARM_DISARM, 1.0, 0.0, 0.0)]  # 10 s: not yet
    clock.t += 0.5
    b._sequence(uav)
    assert commands(b, "uav")[-1] == (M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1.0, 0.0, 0.0)
    assert b.logs[-1] == "[bridge] uav: arming refused for 10 s: rebooting the autopilot"
    assert uav.reboots == 1 and uav.arm_refused_since is None and not uav.params_ok and uav.param_attempts == 0
    assert uav.seen_ids is None and not uav.offboard_done and uav.mode == -1
    assert uav.last_request == clock.t + 5.0
    clock.t += 5.0
    b._sequence(uav)
    assert len(commands(b, "uav")) == 2  # booting, and parameters to check again
    assert b.summary()["autopilot_reboots"] == {"uav": 1}
    uav.params_ok, uav.offboard_done, uav.mode = True, True, ap.COPTER_GUIDED_NOGPS
    feed(b, "uav", M.MAVLink_command_ack_message(px4.CMD_ARM_DISARM, px4.FAILED, 0, 0, 255, 0))
    clock.t += 10.5
    b._sequence(uav)
    assert uav.reboots == 2 and b.summary()["autopilot_reboots"] == {"uav": 2}
    b.close()
    # without reboot_stuck_s (a real vehicle): never rebooted
    b = make_bridge(policy_dir, ugv=False)
    uav = b.sides["uav"]
    ardu(b, clock)
    uav.params_ok, uav.offboard_done, uav.mode = True, True, ap.COPTER_GUIDED_NOGPS
    uav.arm_refused_since = clock.t - 1000
    clock.t += 1
    b._sequence(uav)
    assert commands(b, "uav") == [(px4.CMD_ARM_DISARM, 1.0, 0.0, 0.0)]
    uav.armed = True  # armed: even with reboot_stuck_s, nothing to do
    b.reboot_stuck_s = 1.0
    clock.t += 1
    b._sequence(uav)
    assert len(commands(b, "uav")) == 1
    b.close()


# ---------------------------------------------------------------- the episode protocol

def test_a_whole_episode(bridge) -> None:
    b = bridge
    px4_ready(b)
    uav, ugv = b.sides["uav"], b.sides["ugv"]
    uav.offboard_done = ugv.offboard_done = True
    uav.last_request = ugv.last_request = 5.0
    uav.setpoints_sent = ugv.setpoints_sent = 4
    uav.requested_mode = 3
    uav.sending = ugv.sending = False
    feed(b, "uav", encode_episode(EpisodeReady(0), 0))
    assert b.announced and b.episode == 0 and not b.running and b.episode_outcomes == {}
    for s in (uav, ugv):
        assert (s.sending, s.offboard_done, s.last_request, s.setpoints_sent, s.requested_mode) == (
            True, False, 0.0, 0, None)
    uav.setpoints_sent = 2
    feed(b, "uav", encode_episode(EpisodeReady(0), 1))  # a repeat: nothing new
    assert uav.setpoints_sent == 2
    feed(b, "uav", encode_episode(EpisodeStart(0), 2))
    assert b.running
    feed(b, "uav", encode_episode(AgentDone("uav", AgentOutcome.ARRIVED), 3))
    assert uav.sending is False and uav.requested_mode == px4.MODE_HOLD
    assert commands(b, "uav")[-1] == (px4.CMD_DO_SET_MODE, 1.0, 4.0, 3.0)  # PX4 AUTO.LOITER
    assert ugv.sending and ugv.requested_mode is None
    feed(b, "uav", encode_episode(AgentDone("ugv", AgentOutcome.COLLIDED), 4))
    assert not ugv.sending and ugv.requested_mode is None and commands(b, "ugv") == []
    assert b.episode_outcomes == {"uav": AgentOutcome.ARRIVED, "ugv": AgentOutcome.COLLIDED}
    ugv.sending = True
    feed(b, "uav", encode_episode(EpisodeEnd(0, False), 5))
    assert b.running is False and uav.sending is False and ugv.sending is False
    assert b.results == [{"episode": 0, "success": False, "outcomes": {"uav": "arrived", "ugv": "collided"}}]
    assert b.logs[-1] == "[bridge] episode 0: failure (uav=arrived ugv=collided) | 0/1 = 0.0%"
    feed(b, "uav", encode_episode(EpisodeEnd(0, True), 6))  # the same episode again: kept once
    assert len(b.results) == 1 and len(b.logs) == 1
    feed(b, "uav", encode_episode(EpisodeReady(1), 7))
    assert b.episode == 1 and b.episode_outcomes == {} and uav.sending and ugv.sending
    feed(b, "uav", encode_episode(EpisodeStart(1), 8))
    feed(b, "uav", encode_episode(AgentDone("uav", AgentOutcome.ARRIVED), 9))
    feed(b, "uav", encode_episode(EpisodeEnd(1, True), 10))
    assert b.results[1] == {"episode": 1, "success": True, "outcomes": {"uav": "arrived"}}
    assert b.logs[-1] == "[bridge] episode 1: success (uav=arrived) | 1/2 = 50.0%"
    s = b.summary()
    assert (s["episodes"], s["successes"], s["success_rate"]) == (2, 1, 0.5)
    lo, hi = s["ci95"]
    assert 0.0 < lo < 0.5 < hi < 1.0
    assert s["results"] == b.results and s["provenance"] == {"source": "hand-made graphs"}


def test_done_for_an_agent_not_flown_or_not_sending(policy_dir, clock) -> None:
    b = make_bridge(policy_dir, ugv=False)
    px4_ready(b)
    feed(b, "uav", encode_episode(EpisodeReady(0), 0))
    feed(b, "uav", encode_episode(AgentDone("ugv", AgentOutcome.ARRIVED), 0))  # no UGV here
    assert b.episode_outcomes == {}
    b.sides["uav"].sending = False
    feed(b, "uav", encode_episode(AgentDone("uav", AgentOutcome.ARRIVED), 0))
    assert b.episode_outcomes == {"uav": AgentOutcome.ARRIVED} and commands(b, "uav") == []  # not held twice
    b.close()


@pytest.mark.parametrize("outcome", [AgentOutcome.TIMEOUT, AgentOutcome.CUT])
def test_only_an_arrived_vehicle_is_held(bridge, outcome) -> None:
    b = bridge
    px4_ready(b)
    feed(b, "uav", encode_episode(EpisodeReady(0), 0))
    feed(b, "uav", encode_episode(AgentDone("uav", outcome), 0))
    assert commands(b, "uav") == [] and not b.sides["uav"].sending


@pytest.mark.parametrize("outcome", list(AgentOutcome))
def test_ardupilot_stands_after_any_end(bridge, clock, outcome) -> None:
    """After the UAV's part ends, whatever the outcome, ArduCopter gets the stand's level target at
    hover thrust until the next start: stopping the setpoints left it flying the last rates for 3 s
    against the stand, and BRAKE tilted to stop a vehicle already held; either wound up its
    integrators for the next start. No mode change."""
    b = bridge
    ardu(b, clock)
    feed(b, "uav", encode_episode(EpisodeReady(0), 0))
    feed(b, "uav", encode_episode(EpisodeStart(0), 0))
    assert b.running
    feed(b, "uav", encode_episode(AgentDone("uav", outcome), 0))
    assert commands(b, "uav") == []
    side = b.sides["uav"]
    assert side.sending and side.standing
    feed(b, "uav", encode_episode(EpisodeEnd(0, outcome is AgentOutcome.ARRIVED), 0))
    assert side.sending  # still on the stand until the next ready
    feed(b, "uav", encode_episode(EpisodeReady(1), 0))
    assert side.sending and not side.standing


@pytest.mark.parametrize("name, value", [(b"ep_ready", -1), (b"ep_ok", -3), (b"uav_done", 9), (b"ugv_done", 0)])
def test_malformed_episode_messages_are_dropped_counted_and_logged(bridge, name, value) -> None:
    b = bridge
    feed(b, "uav", M.MAVLink_named_value_int_message(0, name, value))
    assert not b.announced and b.results == []
    assert b.summary()["refused"] == {"uav": {"bad_episode_message": 1}, "ugv": {}}
    assert len(b.logs) == 1 and b.logs[0].startswith("[bridge] uav: dropped a malformed episode message (")
    feed(b, "uav", M.MAVLink_named_value_int_message(0, b"rpm", 3))  # not the protocol's: ignored
    assert not b.announced and len(b.logs) == 1
    feed(b, "uav", M.MAVLink_named_value_int_message(0, name, value))
    assert b.summary()["refused"]["uav"] == {"bad_episode_message": 2}


def test_statustext_is_only_logged(bridge, clock) -> None:
    b = bridge
    px4_ready(b)
    st = lambda s: M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, s.encode(), 0, 0)  # noqa: E731
    for s in ("ep 0 ready: arm, OFFBOARD to start", "ep 0 start", "ep 0 end ok uav=arr ugv=arr t=1.0",
              "PreArm: nothing"):
        feed(b, "uav", st(s))
    assert b.logs == [] and not b.announced and b.episode is None  # PX4's own prose is not logged
    feed(b, "uav", st("uav arrived at victim, holding"))
    feed(b, "ugv", st("ugv collided"))
    feed(b, "uav", st("Failsafe enabled: no offboard"))
    assert b.logs == ["[vehicle] uav arrived at victim, holding", "[vehicle] ugv collided",
                      "[vehicle] Failsafe enabled: no offboard"]
    b.logs.clear()
    feed(b, "uav", heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA), sysid=UAV_SYSTEM_ID)  # profile stays PX4
    b.sides["ugv"].profile = ap.ARDUROVER
    feed(b, "ugv", st("PreArm: EKF not ready"))
    feed(b, "ugv", st("PreArm: EKF not ready"))  # once each
    feed(b, "ugv", st("ep 1 start"))
    feed(b, "ugv", st("Arming motors"))
    feed(b, "ugv", st("PreArm: EKF not ready"))
    assert b.logs == ["[ugv] PreArm: EKF not ready", "[ugv] Arming motors", "[ugv] PreArm: EKF not ready"]
    assert all(s.sending for s in b.sides.values())


# ---------------------------------------------------------------- links: connect, stale, lost

def test_connect_timeout_lost_and_stale(bridge, clock) -> None:
    b = bridge
    started = clock.t
    clock.t += 30.0
    b._check_links(started)  # 30 s: not yet
    clock.t += 0.01
    with pytest.raises(VehicleLost) as e:
        b._check_links(started)
    assert str(e.value) == "no MAVLink from uav (system 1) on udpin:127.0.0.1:0 within 30 s"
    feed(b, "uav", heartbeat())
    with pytest.raises(VehicleLost) as e:
        b._check_links(started)
    assert str(e.value) == "no MAVLink from ugv (system 2) on udpin:127.0.0.1:0 within 30 s"
    feed(b, "ugv", heartbeat())
    feed(b, "uav", M.MAVLink_local_position_ned_message(100, 0, 0, 0, 0, 0, 0))
    assert b._fresh(b.sides["uav"]) and not b._fresh(b.sides["ugv"])  # no telemetry yet
    clock.t += 0.5
    b._check_links(started)
    assert b.logs == [] and b._fresh(b.sides["uav"])
    clock.t += 0.01
    b._check_links(started)
    assert not b._fresh(b.sides["uav"])
    assert b.logs == ["[bridge] uav telemetry stale (> 0.5 s): not sending setpoints"]
    b._check_links(started)
    assert len(b.logs) == 1  # said once
    feed(b, "uav", M.MAVLink_local_position_ned_message(200, 0, 0, 0, 0, 0, 0))
    assert b.logs[-1] == "[bridge] uav telemetry back" and b.sides["uav"].stale_reported is False
    feed(b, "uav", M.MAVLink_local_position_ned_message(300, 0, 0, 0, 0, 0, 0))
    assert len(b.logs) == 2
    clock.t += 3.0
    feed(b, "uav", heartbeat())
    with pytest.raises(VehicleLost) as e:
        b._check_links(started)
    assert str(e.value) == "ugv lost: nothing heard for 3.5 s on udpin:127.0.0.1:0"
    b.sides["ugv"].heard = clock.t - 3.0  # 3 s exactly: not yet
    b._check_links(started)
    b.sides["uav"].heard, b.sides["ugv"].heard = None, clock.t - 3.5  # a silent UAV (waited for) hides nothing
    with pytest.raises(VehicleLost, match="ugv lost"):
        b._check_links(clock.t)


# ---------------------------------------------------------------- run(): loopback UDP

def until(cond, timeout_s: float = 3.0) -> bool:
    """Wait (polling) for ``cond()``; a loaded machine may take its time, a broken rule never gets there."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


class Peer:
    """A vehicle on loopback: sends frames from ``sysid`` to the bridge's udpin port."""

    def __init__(self, port: int, sysid: int, comp: int = AUTOPILOT_COMPONENT) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.5)
        self.port, self.w, self.r, self.got = port, FrameWriter(sysid, comp), FrameReader(), []

    def send(self, *msgs) -> None:
        for m in msgs:
            self.sock.sendto(self.w.pack(m), ("127.0.0.1", self.port))

    def received(self) -> list:
        """Everything the bridge has sent this peer so far."""
        self.sock.settimeout(0.0)
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except (BlockingIOError, socket.timeout):
                return self.got
            self.got += self.r.read(data)

    def close(self) -> None:
        self.sock.close()


def test_run_flies_announced_episodes_and_stops_after_the_number_wanted(policy_dir, tmp_path) -> None:
    pu, ps = free_udp_ports(2)
    logs: list[str] = []
    b = FlightBridge(policy_dir, f"udpin:127.0.0.1:{pu}", None, episodes=2, tlog=tmp_path / "f.tlog",
                     log=logs.append, uav_sensors=f"udpin:127.0.0.1:{ps}", connect_timeout_s=5)
    vehicle, sensors = Peer(pu, UAV_SYSTEM_ID), Peer(ps, UAV_SYSTEM_ID, SENSOR_COMPONENT)
    frames = uav_sensors_frames(b, 100)
    out: dict = {}

    def fly() -> None:
        try:
            out["summary"] = b.run()
        except Exception as e:  # noqa: BLE001
            out["error"] = e
    t = threading.Thread(target=fly, daemon=True)
    t.start()
    try:
        vehicle.send(heartbeat(), frames[-2])
        sensors.send(*frames[:-2])  # mine sensors on the second link, for the UAV
        assert until(lambda: b.uav_obs.scan is not None and b.uav_obs.attitude is not None)
        assert b.sides["uav"].sending  # a vehicle that never announced is flown as one sortie
        vehicle.send(frames[-1])  # the tick
        assert until(lambda: any(m.get_type() == "SET_ATTITUDE_TARGET" for m in vehicle.received()))
        time.sleep(0.05)
        got = vehicle.received()
        assert [m.get_type() for m in got].count("SET_ATTITUDE_TARGET") == 1
        assert any(m.get_type() == "COMMAND_LONG" and m.command == px4.CMD_ARM_DISARM for m in got)
        assert sensors.received() == []  # nothing is sent on the sensor link
        for k in range(2):
            sensors.send(encode_episode(EpisodeReady(k), 0), encode_episode(EpisodeStart(k), 0))
            assert until(lambda: b.running and b.episode == k)
            sensors.send(encode_episode(EpisodeEnd(k, k == 1), 0))
        t.join(3.0)
        assert not t.is_alive() and "error" not in out
    finally:
        b.stop = True
        t.join(2.0)
        vehicle.close()
        sensors.close()
    s = out["summary"]
    assert s["episodes"] == 2 and s["successes"] == 1 and [r["episode"] for r in s["results"]] == [0, 1]
    b.close()
    assert b.tlog.frames >= 14  # both ways: received and sent frames
    assert all(s.link.sock.fileno() == -1 for s in b.sides.values()) and b.sensor_link.sock.fileno() == -1
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(tmp_path / "f.tlog"))
    types = set()
    while (m := log.recv_match()) is not None:
        types.add(m.get_type())
    assert {"HEARTBEAT", "SET_ATTITUDE_TARGET", "NAMED_VALUE_INT", "OBSTACLE_DISTANCE"} <= types


def test_run_gives_up_when_a_vehicle_never_speaks(policy_dir) -> None:
    (pu,) = free_udp_ports(1)
    b = FlightBridge(policy_dir, f"udpin:127.0.0.1:{pu}", None, connect_timeout_s=0.3, log=lambda s: None)
    t0 = time.monotonic()
    waker = Peer(pu, 9)  # another system, 2 s on: wakes a loop that would block in select, and is not heard
    timer = threading.Timer(2.0, lambda: waker.send(heartbeat()))
    timer.start()
    try:
        with pytest.raises(VehicleLost, match="no MAVLink from uav"):
            b.run()
    finally:
        timer.cancel()
        waker.close()
        b.close()
    assert 0.3 <= time.monotonic() - t0 < 1.5


def test_run_arms_px4_from_fresh_telemetry_only(policy_dir) -> None:
    """run(): preflight once heard, the arming sequence only while telemetry is fresh."""
    pu, = free_udp_ports(1)
    b = FlightBridge(policy_dir, f"udpin:127.0.0.1:{pu}", None, stale_s=0.2, log=lambda s: None)
    vehicle = Peer(pu, UAV_SYSTEM_ID)
    seq: list[str] = []
    real_seq = b._sequence
    b._sequence = lambda s: (seq.append(s.name), real_seq(s))[1]
    t = threading.Thread(target=b.run, daemon=True)
    t.start()
    try:
        vehicle.send(heartbeat())
        assert until(lambda: b.sides["uav"].profile is not None)
        time.sleep(0.05)
        assert seq == []  # heard, but no telemetry: not fresh
        vehicle.send(*uav_sensors_frames(b, 100))
        assert until(lambda: any(m.get_type() == "COMMAND_LONG" for m in vehicle.received()))
        assert seq and set(seq) == {"uav"}
        got = vehicle.received()
        assert [m.command for m in got if m.get_type() == "COMMAND_LONG"][:1] == [px4.CMD_ARM_DISARM]
        assert until(lambda: not b._fresh(b.sides["uav"]))
        time.sleep(0.05)
        n = len(seq)
        time.sleep(0.1)
        assert len(seq) == n  # stale: nothing
    finally:
        b.stop = True
        t.join(2.0)
        vehicle.close()
        b.close()


# ---------------------------------------------------------------- signing, STATUSTEXT bytes, latency, summary

def test_signing_key_signs_every_frame_and_refuses_unsigned_ones(policy_dir, clock) -> None:
    key = bytes(range(32))
    b = make_bridge(policy_dir, signing_key=key)
    px4_ready(b)  # unsigned heartbeats: refused, so nothing known
    assert b.sides["uav"].profile is None and b.sides["uav"].reader.rejected["unsigned"] == 1
    assert b.sides["ugv"].reader.rejected["unsigned"] == 1
    for name, sysid in (("uav", UAV_SYSTEM_ID), ("ugv", UGV_SYSTEM_ID)):
        for m in b.sides[name].reader.read(FrameWriter(sysid, AUTOPILOT_COMPONENT, key).pack(heartbeat())):
            b._on_frame(b.sides[name], m, 0.0)
        assert b.sides[name].profile is ap.PX4
    assert b.sensor_reader.read(FrameWriter(UAV_SYSTEM_ID, SENSOR_COMPONENT).pack(heartbeat())) == []
    assert b.sensor_reader.rejected["unsigned"] == 1
    start_episode(b)  # (unsigned: refused) so this is a sortie
    b.policies = {"uav": Scripted([np.zeros(4, np.float32)]), "ugv": Scripted([1])}
    for name in ("uav", "ugv"):
        for m in (uav_sensors_frames if name == "uav" else ugv_sensors_frames)(b, 100):
            for f in b.sides[name].reader.read(FrameWriter(b.sides[name].system_id, AUTOPILOT_COMPONENT, key).pack(m)):
                b._on_frame(b.sides[name], f, 0.0)
        b._command(b.sides[name], px4.CMD_ARM_DISARM, 1.0)
    for name, kinds in (("uav", {"SET_ATTITUDE_TARGET", "COMMAND_LONG"}),
                        ("ugv", {"SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG"})):
        frames = b.sides[name].link.frames
        signed = FrameReader(key)
        got = [m.get_type() for f in frames for m in signed.read(f)]
        assert set(got) == kinds and len(got) == len(frames)  # every frame signed with the key
        other = FrameReader(bytes(32))
        assert [m for f in frames for m in other.read(f)] == []  # and not with another
    b.close()


def test_statustext_as_bytes_is_decoded_with_replacement(bridge) -> None:
    """A pymavlink that hands STATUSTEXT.text as bytes: decoded, bad bytes replaced."""
    (m,) = FrameReader().read(FrameWriter(UAV_SYSTEM_ID, AUTOPILOT_COMPONENT).pack(
        M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"x", 0, 0)))
    m.text = b"Failsafe \xff on\x00\x00"
    bridge._on_frame(bridge.sides["uav"], m, 0.0)
    assert bridge.logs == ["[vehicle] Failsafe \ufffd on"]


def test_statustext_strips_only_trailing_nuls(bridge) -> None:
    bridge.sides["ugv"].profile = ap.ARDUROVER
    bridge._on_status(bridge.sides["ugv"], "Arming motors \x00\x00")
    bridge._on_status(bridge.sides["ugv"], "\x00X")
    assert bridge.logs == ["[ugv] Arming motors ", "[ugv] \x00X"]


def test_latency_from_receipt_to_setpoint(bridge, clock) -> None:
    b = bridge
    px4_ready(b)
    start_episode(b)
    for m in uav_sensors_frames(b, 100):
        feed(b, "uav", m, t_recv=clock.t - 0.002)
    for m in ugv_sensors_frames(b, 100):
        feed(b, "ugv", m, t_recv=clock.t - 0.003)
    assert b.latency_ms["uav"] == [pytest.approx(2.0)] and b.latency_ms["ugv"] == [pytest.approx(3.0)]


def test_tilt_guard_looks_ahead_with_the_measured_rates(policy_dir, clock) -> None:
    """Rolled 20 deg (inside the guard's 22 deg) but rolling on at 1 rad/s: 0.15 s ahead it is past
    the cone, so the outward command is limited; without the rate it would not be."""
    b = make_bridge(policy_dir, ugv=False, tilt_guard=True)
    feed(b, "uav", heartbeat())
    b.sides["uav"].sending = True
    b.policies["uav"] = Scripted([np.array([0.5, 0.0, 0.0, 0.0], np.float32)])
    q = (math.cos(math.radians(10)), math.sin(math.radians(10)), 0.0, 0.0)
    for m in uav_sensors_frames(b, 100, q=q)[:-2]:
        feed(b, "uav", m)
    feed(b, "uav", M.MAVLink_attitude_quaternion_message(100, *q, 1.0, 0.0, 0.0, [0, 0, 0, 0]))
    feed(b, "uav", uav_sensors_frames(b, 100)[-1])
    (m,) = sent(b, "uav", "SET_ATTITUDE_TARGET")
    assert b.tilt_guard.limited == 1 and m.body_roll_rate < 0.5 * b.scales.max_roll_rate - 1e-3
    b.close()


def test_ugv_wait_is_strictly_longer_than_50_ms(bridge, clock, monkeypatch) -> None:
    """run()'s wait for the UAV's tick: acted on only once more than the wait has passed."""
    b = bridge
    monkeypatch.setattr(br, "_UGV_WAIT_S", 0.5)
    b.sides.pop("uav")
    acted: list = []
    b._act_ugv = lambda t, t_recv: acted.append(t)
    socket_pair = socket.socketpair()  # a descriptor for run()'s select, readable only after 2 s
    b.sides["ugv"].link.fileno = socket_pair[0].fileno
    timer = threading.Timer(2.0, lambda: socket_pair[1].send(b"x"))  # wakes (and fails) a loop blocked in select
    timer.start()
    try:
        b._check_links = lambda started: setattr(b, "stop", True)
        clock.t = 1.5
        b._ugv_pending = (100, 1.0)  # exactly 0.5 s
        b.run()
        assert acted == []
        b.stop, b._ugv_pending = False, (100, 0.99)
        b.run()
        assert acted == [100]
    finally:
        timer.cancel()
        for x in socket_pair:
            x.close()


def test_run_preflights_a_heard_ardupilot(policy_dir) -> None:
    (pu,) = free_udp_ports(1)
    b = FlightBridge(policy_dir, f"udpin:127.0.0.1:{pu}", None, log=lambda s: None)
    vehicle = Peer(pu, UAV_SYSTEM_ID)
    t = threading.Thread(target=b.run, daemon=True)
    t.start()
    try:
        vehicle.send(heartbeat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, mode=0))
        assert until(lambda: {"PARAM_REQUEST_READ", "COMMAND_LONG"} <= {m.get_type() for m in vehicle.received()})
    finally:
        b.stop = True
        t.join(2.0)
        vehicle.close()
        b.close()


def test_summary(bridge, uav_only_dir, clock) -> None:
    b = bridge
    b.latency_ms = {"uav": [float(v) for v in range(100, 0, -1)], "ugv": []}
    b.policies["uav"].times_us[:] = [float(v) for v in range(1, 101)]
    b.policies["ugv"].times_us[:] = [7.0]
    b.uav_obs.counts["unknown_range"] = 2
    b.ugv_obs.counts["unknown_range"] = 3
    b.ugv_obs.counts["x"] = 1
    b.tilt_guard.limited = 4
    b.sides["uav"].reader.rejected["bad_crc"] = 2
    s = b.summary()
    assert s == {"episodes": 0, "successes": 0, "success_rate": None, "ci95": list(s["ci95"]),
                 "latency_telemetry_to_setpoint": {"uav": {"p50_ms": pytest.approx(50.5), "p99_ms": pytest.approx(99.01),
                                                           "n": 100},
                                                   "ugv": {"p50_ms": None, "p99_ms": None, "n": 0}},
                 "onnx_inference": {"uav": {"p50_us": pytest.approx(50.5), "p99_us": pytest.approx(99.01), "n": 100},
                                    "ugv": {"p50_us": 7.0, "p99_us": 7.0, "n": 1}},
                 "refused": {"uav": {"bad_crc": 2}, "ugv": {}}, "unknown_ranges": {"unknown_range": 5, "x": 1},
                 "tilt_guard_limited": 4, "autopilot_reboots": {"uav": 0, "ugv": 0},
                 "provenance": {"source": "hand-made graphs"}, "results": []}
    m = json.loads((uav_only_dir / "manifest.json").read_text())
    m.pop("provenance")
    d = uav_only_dir.parent / "no-provenance"
    d.mkdir(exist_ok=True)
    for f in ("uav.onnx",):
        (d / f).write_bytes((uav_only_dir / f).read_bytes())
    (d / "manifest.json").write_text(json.dumps(m))
    b2 = make_bridge(d, ugv=False)
    assert b2.summary()["provenance"] == {}
    b2.close()
