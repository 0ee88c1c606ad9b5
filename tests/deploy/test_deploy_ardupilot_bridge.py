"""The bridge flies ArduPilot as well as PX4: detection, parameters, modes, arming.

Against an ArduPilot-like peer written here (it speaks as ArduCopter does on these points:
HEARTBEAT autopilot 3 / type 2, starts in STABILIZE, C-cast PARAM_VALUEs, ArduCopter mode numbers,
telemetry only once asked by SET_MESSAGE_INTERVAL), and against the real ArduCopter SITL binary
when scripts/build_ardupilot.sh has built it.
"""
from __future__ import annotations

import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as M

pytest.importorskip("onnxruntime")

from deploy import autopilot as ap  # noqa: E402
from deploy import px4  # noqa: E402
from deploy.bridge import FlightBridge, VehicleRefused  # noqa: E402
from deploy.link import free_udp_ports  # noqa: E402
from minesar.mavlink import FrameReader, FrameWriter  # noqa: E402
from minesar.mavlink.ids import AUTOPILOT_COMPONENT, UAV_SYSTEM_ID  # noqa: E402


class FakeArduCopter:
    """The autopilot side the bridge's preflight talks to, ArduCopter's way."""

    def __init__(self, port: int, read_only: tuple[str, ...] = (), autopilot: int = M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                 error_on_read_only: bool = False) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.peer = ("127.0.0.1", port)
        self.w, self.r = FrameWriter(UAV_SYSTEM_ID, AUTOPILOT_COMPONENT), FrameReader()
        self.params = {"GUID_OPTIONS": 1.0, "ATC_ANGLE_BOOST": 1.0, "GUID_TIMEOUT": 3.0, "MOT_THST_HOVER": 0.3}
        self.read_only, self.error_on_read_only, self.autopilot = read_only, error_on_read_only, autopilot
        self.mode, self.armed, self.streams = 0, False, set()
        self.log: list[str] = []
        self.stop = False
        self.t = threading.Thread(target=self.run, daemon=True)
        self.t.start()

    def send(self, msg) -> None:
        self.sock.sendto(self.w.pack(msg), self.peer)

    def run(self) -> None:
        t0, next_hb = time.monotonic(), 0.0
        while not self.stop:
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.1
                base = px4.BASE_CUSTOM | (px4.BASE_ARMED if self.armed else 0)
                self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, self.autopilot, base, self.mode,
                                                      M.MAV_STATE_STANDBY, 3))
                if M.MAVLINK_MSG_ID_ATTITUDE in self.streams:
                    self.send(M.MAVLink_attitude_message(int((now - t0) * 1000), 0, 0, 0, 0, 0, 0))
            try:
                data, _ = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            for m in self.r.read(data):
                self.handle(m)

    def handle(self, m) -> None:
        t = m.get_type()
        self.log.append(f"{t}:{m.command}" if t == "COMMAND_LONG" else t)
        if t == "PARAM_REQUEST_READ":
            self.value(m.param_id)
        elif t == "PARAM_SET":
            name = m.param_id
            if name in self.read_only:
                if self.error_on_read_only:
                    self.send(M.MAVLink_param_error_message(255, 0, name.encode(), -1, M.MAV_PARAM_ERROR_READ_ONLY))
            else:
                self.params[name] = m.param_value
            self.value(name)
        elif t == "COMMAND_LONG":
            result = px4.ACCEPTED
            if m.command == px4.CMD_DO_SET_MODE:
                self.mode = int(m.param2)
            elif m.command == px4.CMD_ARM_DISARM:
                result = px4.ACCEPTED if self.mode == ap.COPTER_GUIDED_NOGPS else px4.FAILED
                self.armed = self.armed or result == px4.ACCEPTED
            elif m.command == px4.CMD_SET_MESSAGE_INTERVAL:
                self.streams.add(int(m.param1))
            self.send(M.MAVLink_command_ack_message(m.command, result, 0, 0, 255, 0))

    def value(self, name: str) -> None:
        if name in self.params:
            self.send(M.MAVLink_param_value_message(name.encode(), self.params[name], M.MAV_PARAM_TYPE_INT8,
                                                    len(self.params), list(self.params).index(name)))

    def close(self) -> None:
        self.stop = True
        self.t.join(2)
        self.sock.close()


def preflight(policy, timeout_s: float = 10.0, **kw):
    (port,) = free_udp_ports(1)
    logs: list[str] = []
    bridge = FlightBridge(policy, f"udpin:127.0.0.1:{port}", None, connect_timeout_s=5, log=logs.append)
    peer = FakeArduCopter(port, **kw)
    done = threading.Event()

    def watch() -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not (peer.armed and peer.mode == ap.COPTER_GUIDED_NOGPS):
            time.sleep(0.05)
        time.sleep(0.3)
        bridge.stop = True
        done.set()
    threading.Thread(target=watch, daemon=True).start()
    err = None
    try:
        bridge.run()
    except VehicleRefused as e:
        err = e
    finally:
        bridge.stop = True
        bridge.close()
        peer.close()
    return peer, bridge, logs, err


def test_profiles_from_heartbeat() -> None:
    hb = lambda t, a: M.MAVLink_heartbeat_message(t, a, 0, 0, 0, 3)  # noqa: E731
    assert ap.profile_for(hb(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)) is ap.PX4
    assert ap.profile_for(hb(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA)) is ap.ARDUCOPTER
    assert ap.profile_for(hb(M.MAV_TYPE_GROUND_ROVER, M.MAV_AUTOPILOT_ARDUPILOTMEGA)) is ap.ARDUROVER
    assert ap.profile_for(hb(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_GENERIC)) is None
    # ArduCopter mode numbers, not PX4's: (1, 6) would be RTL there; GUIDED_NOGPS is (1, 20)
    assert ap.ARDUCOPTER.mode_params(ap.ARDUCOPTER.fly_mode) == (1.0, 20.0, 0.0)
    assert ap.COPTER_MODES[6] == "RTL" and ap.ARDUCOPTER.mode_names(17) == "BRAKE"
    assert ap.PX4.mode_params(px4.MODE_OFFBOARD) == (1.0, 6.0, 0.0)
    assert ap.PX4.mode_params(px4.MODE_HOLD) == (1.0, 4.0, 3.0)
    g = next(r for r in ap.ARDUCOPTER.required if r.name == "GUID_OPTIONS")
    assert not g.ok(1) and g.fix(1) == 9 and g.ok(9)  # bit 3 added, bit 0 kept


def test_bridge_sets_parameters_then_guided_nogps_then_arms(exported_policy) -> None:
    peer, bridge, logs, err = preflight(exported_policy)
    assert err is None
    assert peer.params["GUID_OPTIONS"] == 9.0 and peer.params["ATC_ANGLE_BOOST"] == 0.0
    assert peer.mode == ap.COPTER_GUIDED_NOGPS and peer.armed
    assert {M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION} <= peer.streams
    # order: the parameters set before any mode command, the mode before arming
    log = peer.log
    mode, arm = log.index(f"COMMAND_LONG:{px4.CMD_DO_SET_MODE}"), log.index(f"COMMAND_LONG:{px4.CMD_ARM_DISARM}")
    assert max(i for i, t in enumerate(log) if t == "PARAM_SET") < mode < arm
    side = bridge.sides["uav"]
    assert side.profile is ap.ARDUCOPTER and side.params_ok
    assert bridge.thrust_scale == pytest.approx(0.3 / 0.5)  # its hover throttle over the policy's
    assert any("ArduCopter" in s and "GUIDED_NOGPS" in s for s in logs)


@pytest.mark.parametrize("error", [False, True])
def test_bridge_refuses_when_guid_options_cannot_be_set(exported_policy, error) -> None:
    peer, bridge, logs, err = preflight(exported_policy, read_only=("GUID_OPTIONS",), error_on_read_only=error)
    assert isinstance(err, VehicleRefused)
    msg = str(err)
    assert "GUID_OPTIONS" in msg and "Refusing to fly" in msg and "climb rate" in msg and "param set GUID_OPTIONS 9" in msg
    assert not peer.armed and peer.mode == 0  # nothing flown: no mode change, no arming


def test_bridge_refuses_an_unknown_autopilot(exported_policy) -> None:
    peer, bridge, logs, err = preflight(exported_policy, autopilot=M.MAV_AUTOPILOT_GENERIC)
    assert isinstance(err, VehicleRefused) and "neither PX4" in str(err)
    assert not peer.armed
