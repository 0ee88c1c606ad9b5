"""The simulated autopilot's MAVLink rules: offboard needs a stream, failsafe, arming, signing."""
from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as M

from deploy import px4
from deploy.link import UdpLink
from minesar.mavlink.ids import AUTOPILOT_COMPONENT, UAV_SYSTEM_ID, UGV_SYSTEM_ID
from minesar.mavlink.ugv_setpoint import UGV_FRAME, UGV_TYPE_MASK, UGVSetpoint, encode_ugv_setpoint
from deploy.vehicle import MOTORS_OFF, Vehicle
from minesar.mavlink import FrameReader, FrameWriter
from minesar.mavlink.commands import CommandEncoder, RateThrustCommand
from minesar.sim.ugv import UGVVelocity

KEY = bytes(range(32))


class Client:
    """A ground station on udpin, talking to one vehicle."""

    def __init__(self, key: bytes | None = None) -> None:
        self.link = UdpLink("udpin:127.0.0.1:0")
        self.port = self.link.sock.getsockname()[1]
        self.writer = FrameWriter(245, 190, key)
        self.reader = FrameReader(key)
        self.key = key

    def send(self, msg) -> None:
        self.link.send(self.writer.pack(msg))

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(M.MAVLink_command_long_message(UAV_SYSTEM_ID if self.sysid is None else self.sysid, AUTOPILOT_COMPONENT,
                                                 cmd, 0, *p))

    sysid: int | None = None

    def recv(self) -> list:
        return [m for d in self.link.recv_all() for m in self.reader.read(d)]


def pair(name: str = "uav", key: bytes | None = None, client_key: bytes | None = None) -> tuple[Vehicle, Client, list]:
    c = Client(client_key)
    sysid = UAV_SYSTEM_ID if name == "uav" else UGV_SYSTEM_ID
    c.sysid = sysid
    v = Vehicle(name, UdpLink(f"udpout:127.0.0.1:{c.port}"), sysid,
                M.MAV_TYPE_QUADROTOR if name == "uav" else M.MAV_TYPE_GROUND_ROVER, key)
    texts: list[str] = []
    v.statustext = lambda text, sev: texts.append(text)
    v.heartbeat()  # lets the udpin client learn the vehicle's address
    deadline = time.monotonic() + 2
    while c.link.peer is None and time.monotonic() < deadline:
        c.recv()
        time.sleep(0.001)
    return v, c, texts


def pump(v: Vehicle, c: Client, now_ms: float) -> list:
    time.sleep(0.02)
    v.receive(now_ms)
    time.sleep(0.02)
    return c.recv()


def acks(msgs: list, cmd: int) -> list[int]:
    return [m.result for m in msgs if m.get_type() == "COMMAND_ACK" and m.command == cmd]


def setpoint(c: Client, t_ms: int = 0, thrust: float = 0.5) -> None:
    enc = CommandEncoder(245, 190, UAV_SYSTEM_ID, AUTOPILOT_COMPONENT, c.key)
    c.link.send(enc.encode(RateThrustCommand(0.1, 0.0, 0.0, thrust), t_ms))


def test_offboard_needs_a_live_setpoint_stream() -> None:
    v, c, texts = pair()
    c.command(px4.CMD_DO_SET_MODE, px4.BASE_CUSTOM, px4.MAIN_OFFBOARD)
    assert acks(pump(v, c, 1000), px4.CMD_DO_SET_MODE) == [px4.TEMPORARILY_REJECTED]
    assert v.mode == px4.MODE_HOLD and any("no setpoint stream" in t for t in texts)
    setpoint(c)
    pump(v, c, 1100)
    c.command(px4.CMD_DO_SET_MODE, px4.BASE_CUSTOM, px4.MAIN_OFFBOARD)
    assert acks(pump(v, c, 1200), px4.CMD_DO_SET_MODE) == [px4.ACCEPTED]
    assert v.offboard
    # a stream older than the loss timeout no longer counts
    c.command(px4.CMD_DO_SET_MODE, px4.BASE_CUSTOM, px4.MAIN_AUTO, px4.AUTO_LOITER)
    pump(v, c, 1300)
    c.command(px4.CMD_DO_SET_MODE, px4.BASE_CUSTOM, px4.MAIN_OFFBOARD)
    assert acks(pump(v, c, 1100 + 501), px4.CMD_DO_SET_MODE) == [px4.TEMPORARILY_REJECTED]


def test_setpoint_loss_fails_safe_to_hold() -> None:
    v, c, texts = pair()
    v.armed = True
    setpoint(c)
    pump(v, c, 0)
    c.command(px4.CMD_DO_SET_MODE, px4.BASE_CUSTOM, px4.MAIN_OFFBOARD)
    pump(v, c, 50)
    assert v.offboard and isinstance(v.command(), RateThrustCommand)
    v.check_failsafe(500)  # 0.5 s after the last setpoint: still fine
    assert v.offboard
    v.check_failsafe(501)
    assert v.mode == px4.MODE_HOLD and v.failsafe and v.command() is None  # None = the world holds
    assert any(t.startswith("Failsafe uav") for t in texts)
    v.heartbeat()
    hb = [m for m in pump(v, c, 600) if m.get_type() == "HEARTBEAT"][-1]
    assert hb.custom_mode == px4.MODE_HOLD and hb.system_status == M.MAV_STATE_CRITICAL


def test_arming_rules() -> None:
    v, c, texts = pair()
    c.command(px4.CMD_ARM_DISARM, 1.0)
    assert acks(pump(v, c, 0), px4.CMD_ARM_DISARM) == [px4.ACCEPTED] and v.armed
    v.in_flight = True
    c.command(px4.CMD_ARM_DISARM, 0.0)
    assert acks(pump(v, c, 10), px4.CMD_ARM_DISARM) == [px4.DENIED] and v.armed
    c.command(px4.CMD_ARM_DISARM, 0.0, float(px4.FORCE_DISARM_MAGIC))
    assert acks(pump(v, c, 20), px4.CMD_ARM_DISARM) == [px4.ACCEPTED] and not v.armed
    assert v.command() == MOTORS_OFF  # a forced disarm in the air cuts the motors
    v.crashed = True
    c.command(px4.CMD_ARM_DISARM, 1.0)
    assert acks(pump(v, c, 30), px4.CMD_ARM_DISARM) == [px4.DENIED] and not v.armed
    c.command(12345)
    assert acks(pump(v, c, 40), 12345) == [px4.UNSUPPORTED]


def test_nan_params_from_mavsdk_are_zero() -> None:
    v, c, _ = pair()
    c.send(M.MAVLink_command_long_message(UAV_SYSTEM_ID, AUTOPILOT_COMPONENT, px4.CMD_ARM_DISARM, 0, 1.0, *([float("nan")] * 6)))
    assert acks(pump(v, c, 0), px4.CMD_ARM_DISARM) == [px4.ACCEPTED]


def test_ugv_velocity_setpoints() -> None:
    v, c, _ = pair("ugv")
    def sp(frame: int, mask: int, vx: float = 1.5, rate: float = -1.0, target: int = UGV_SYSTEM_ID) -> None:
        c.send(M.MAVLink_set_position_target_local_ned_message(0, target, 1, frame, mask, 0, 0, 0, vx, 0, 0, 0, 0, 0,
                                                               0, rate))
    sp(M.MAV_FRAME_LOCAL_NED, UGV_TYPE_MASK)
    sp(UGV_FRAME, 0)  # position not ignored: a position setpoint
    sp(UGV_FRAME, UGV_TYPE_MASK, target=3)
    sp(UGV_FRAME, UGV_TYPE_MASK, vx=float("nan"))
    pump(v, c, 0)
    assert v.setpoint is None
    assert v.refused["wrong_frame"] == 1 and v.refused["wrong_type_mask"] == 1
    assert v.refused["wrong_target"] == 1 and v.refused["nonfinite"] == 1
    sp(UGV_FRAME, UGV_TYPE_MASK, vx=9.0, rate=-5.0)
    pump(v, c, 10)
    assert v.setpoint == UGVVelocity(3.0, -1.0)  # clamped to what the rover can do
    c.send(encode_ugv_setpoint(UGVSetpoint(1.5, -0.5), 15, UGV_SYSTEM_ID))  # the bridge's encoder, as it sends
    pump(v, c, 15)
    assert v.setpoint == UGVVelocity(1.5, -0.5) and v.setpoint_tag_ms == 15
    setpoint(c)  # an attitude setpoint is not for a rover
    pump(v, c, 20)
    assert v.refused["setpoint_for_other_vehicle"] == 1


@pytest.mark.parametrize("client_key, reason", [(None, "unsigned"), (bytes(32), "bad_signature")])
def test_signing_refuses_and_counts(client_key, reason) -> None:
    v, c, _ = pair(key=KEY, client_key=client_key)
    setpoint(c)
    c.command(px4.CMD_ARM_DISARM, 1.0)
    msgs = pump(v, c, 0)
    assert v.setpoint is None and not v.armed
    assert v.refused[reason] == 2
    assert acks(msgs, px4.CMD_ARM_DISARM) == []  # never acted on, not even answered
    good = Client(KEY)
    good.link = c.link
    setpoint(good)
    good.command(px4.CMD_ARM_DISARM, 1.0)
    good.sysid = 1
    pump(v, c, 10)
    assert v.setpoint is not None


def test_bridge_and_sitl_import_no_torch() -> None:
    """deploy.fly runs on a companion computer: onnxruntime + pymavlink, no torch (and no pymunk)."""
    import subprocess
    import sys
    code = ("import sys, deploy.fly, deploy.bridge, deploy.runtime, deploy.manifest; "
            "print(sorted(m for m in ('torch', 'pymunk', 'zenoh', 'pettingzoo') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", r.stdout
