"""Ground stations on deploy.sitl: the parameter and mission protocols, SYS_STATUS, and MAVProxy.

The unit part talks to one ``Vehicle`` over loopback UDP with pymavlink frames; the MAVProxy
part runs the real ground station (MAVProxy from PyPI, nothing of ours on its side) against
``python -m deploy.sitl``: connect, parameter download, a refused and an accepted PARAM_SET,
``wp list``, arm, and mode changes (OFFBOARD with a companion's setpoint stream, then HOLD).
"""
from __future__ import annotations

import math
import os
import queue
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from deploy import px4
from deploy.link import UdpLink, free_udp_ports
from deploy.params import encode_int32
from deploy.vehicle import Vehicle
from minesar.mavlink import CommandEncoder, FrameReader, FrameWriter, RateThrustCommand

ROOT = Path(__file__).resolve().parents[2]


class Client:
    """A ground station's socket: sends frames to the vehicle, collects what it answers."""

    def __init__(self, vehicle_name: str = "uav", system_id: int = 1) -> None:
        (port,) = free_udp_ports(1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.01)
        kw = {} if vehicle_name == "uav" else {"max_speed": 3.0, "max_yaw_rate": 1.0}
        self.v = Vehicle(vehicle_name, UdpLink(f"udpout:127.0.0.1:{port}"), system_id,
                         M.MAV_TYPE_QUADROTOR if vehicle_name == "uav" else M.MAV_TYPE_GROUND_ROVER, **kw)
        self.v.heartbeat()  # the vehicle speaks first (its link learns nothing from us)
        self.writer, self.reader = FrameWriter(255, 190), FrameReader()
        self.addr = self.v.link.sock.getsockname()

    def send(self, msg: M.MAVLink_message, now_ms: float = 0.0) -> list[M.MAVLink_message]:
        self.sock.sendto(self.writer.pack(msg), self.addr)
        time.sleep(0.005)
        self.v.receive(now_ms)
        return self.drain()

    def drain(self) -> list[M.MAVLink_message]:
        out = []
        while True:
            try:
                data = self.sock.recv(65535)
            except (socket.timeout, BlockingIOError):
                return [m for m in out if m.get_type() != "HEARTBEAT"]
            out += self.reader.read(data)

    def close(self) -> None:
        self.sock.close()
        self.v.link.close()


@pytest.fixture
def uav():
    c = Client("uav")
    c.drain()
    yield c
    c.close()


@pytest.fixture
def ugv():
    c = Client("ugv", 2)
    c.drain()
    yield c
    c.close()


def values(msgs):
    return {m.param_id: m for m in msgs if m.get_type() == "PARAM_VALUE"}


def test_param_list_read_by_name_and_index(uav) -> None:
    got = uav.send(M.MAVLink_param_request_list_message(1, 1))
    pv = [m for m in got if m.get_type() == "PARAM_VALUE"]
    n = len(uav.v.params.params)
    assert len(pv) == n and {m.param_count for m in pv} == {n} and sorted(m.param_index for m in pv) == list(range(n))
    by = values(pv)
    assert {"COM_OF_LOSS_T", "MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX", "MAV_SYS_ID"} <= set(by)
    assert by["COM_OF_LOSS_T"].param_value == pytest.approx(0.5)
    # integers travel bytewise, as PX4 sends them
    assert by["MAV_SYS_ID"].param_type == M.MAV_PARAM_TYPE_INT32 and by["MAV_SYS_ID"].param_value == encode_int32(1)
    i = by["COM_OF_LOSS_T"].param_index
    (r,) = uav.send(M.MAVLink_param_request_read_message(1, 1, b"", i))
    assert r.param_id == "COM_OF_LOSS_T" and r.param_index == i
    (r,) = uav.send(M.MAVLink_param_request_read_message(1, 1, b"MC_YAWRATE_MAX", -1))
    assert r.param_value == pytest.approx(200.0)
    (e,) = uav.send(M.MAVLink_param_request_read_message(1, 1, b"NO_SUCH_PARAM", -1))
    assert e.get_type() == "PARAM_ERROR" and e.error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST
    (e,) = uav.send(M.MAVLink_param_request_read_message(1, 1, b"", 999))
    assert e.get_type() == "PARAM_ERROR" and e.error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST
    assert uav.send(M.MAVLink_param_request_list_message(7, 1)) == []  # another system's request: not ours


def test_param_set_echoes_and_refuses(uav) -> None:
    (r,) = uav.send(M.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 2.0, M.MAV_PARAM_TYPE_REAL32))
    assert r.get_type() == "PARAM_VALUE" and r.param_value == pytest.approx(2.0)
    for name, value, kind, why in [
            (b"MAV_SYS_ID", encode_int32(7), M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_ERROR_READ_ONLY),
            (b"COM_OF_LOSS_T", 0.0, M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
            (b"COM_OF_LOSS_T", math.nan, M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
            (b"MC_ROLLRATE_MAX", 5000.0, M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)]:
        err, echo = uav.send(M.MAVLink_param_set_message(1, 1, name, value, kind))
        assert err.get_type() == "PARAM_ERROR" and err.error == why and err.param_id == name.decode()
        assert echo.get_type() == "PARAM_VALUE" and echo.param_id == name.decode()  # the unchanged value
    assert uav.v.system_id == 1 and uav.v.params.value("MAV_SYS_ID") == 1
    assert uav.v.params.value("COM_OF_LOSS_T") == pytest.approx(2.0)
    (e,) = uav.send(M.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32))
    assert e.get_type() == "PARAM_ERROR" and e.error == M.MAV_PARAM_ERROR_DOES_NOT_EXIST


def test_setting_the_loss_timeout_changes_the_failsafe(uav) -> None:
    v = uav.v
    enc = CommandEncoder(255, 190, 1, 1)

    def offboard_then_silence(now_ms: float) -> None:
        uav.sock.sendto(enc.encode(RateThrustCommand(0, 0, 0, 0.5), 0), uav.addr)
        time.sleep(0.005)
        v.receive(now_ms)
        uav.send(M.MAVLink_command_long_message(1, 1, px4.CMD_DO_SET_MODE, 0, px4.BASE_CUSTOM, px4.MAIN_OFFBOARD,
                                                0, 0, 0, 0, 0), now_ms)
        assert v.offboard

    offboard_then_silence(0)
    v.check_failsafe(600)
    assert not v.offboard  # default 0.5 s
    uav.send(M.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 2.0, M.MAV_PARAM_TYPE_REAL32))
    offboard_then_silence(1000)
    v.check_failsafe(2600)
    assert v.offboard      # 1.6 s without setpoints: still within the new 2 s
    v.check_failsafe(3100)
    assert not v.offboard


def test_setting_rate_and_speed_limits_changes_what_is_flown(uav, ugv) -> None:
    v = uav.v
    v.armed, v.mode, v.setpoint = True, px4.MODE_OFFBOARD, RateThrustCommand(2.0, -2.0, 1.5, 0.6)
    assert v.command() == RateThrustCommand(2.0, -2.0, 1.5, 0.6)  # PX4's defaults are above the policy's scales
    uav.send(M.MAVLink_param_set_message(1, 1, b"MC_ROLLRATE_MAX", 57.29577951308232, M.MAV_PARAM_TYPE_REAL32))
    uav.send(M.MAVLink_param_set_message(1, 1, b"MC_YAWRATE_MAX", 28.64788975654116, M.MAV_PARAM_TYPE_REAL32))
    c = v.command()
    assert c.roll_rate == pytest.approx(1.0) and c.pitch_rate == -2.0 and c.yaw_rate == pytest.approx(0.5)
    from minesar.sim.ugv import UGVVelocity
    g = ugv.v
    g.armed, g.mode, g.setpoint = True, px4.MODE_OFFBOARD, UGVVelocity(3.0, -1.0)
    assert g.command() == UGVVelocity(3.0, -1.0)
    (r,) = ugv.send(M.MAVLink_param_set_message(2, 1, b"RO_SPEED_LIM", 1.0, M.MAV_PARAM_TYPE_REAL32))
    assert r.param_value == 1.0
    ugv.send(M.MAVLink_param_set_message(2, 1, b"RO_YAW_RATE_LIM", 28.64788975654116, M.MAV_PARAM_TYPE_REAL32))
    c = g.command()
    assert c.speed == 1.0 and c.yaw_rate == pytest.approx(-0.5)
    err, _ = ugv.send(M.MAVLink_param_set_message(2, 1, b"RO_SPEED_LIM", 3.5, M.MAV_PARAM_TYPE_REAL32))
    assert err.error == M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE  # above what the vehicle can do


def test_missions_ftp_and_sys_status(uav) -> None:
    for kind in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        (c,) = uav.send(M.MAVLink_mission_request_list_message(1, 1, kind))
        assert c.get_type() == "MISSION_COUNT" and c.count == 0 and c.mission_type == kind and c.target_system == 255
    (a,) = uav.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
    assert a.get_type() == "MISSION_ACK" and a.type == M.MAV_MISSION_UNSUPPORTED
    req = bytearray(251)
    req[0:2], req[2], req[3] = (41).to_bytes(2, "little"), 3, 4  # OpenFileRO
    (f,) = uav.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, list(req)))
    assert f.payload[3] == 129 and f.payload[5] == 4 and f.payload[12] == 10 and f.payload[0] == 42
    uav.v.sys_status()
    (s,) = uav.drain()
    for absent in (M.MAV_SYS_STATUS_SENSOR_3D_MAG, M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
                   M.MAV_SYS_STATUS_SENSOR_GPS, M.MAV_SYS_STATUS_GEOFENCE):
        assert not s.onboard_control_sensors_present & absent and not s.onboard_control_sensors_enabled & absent
    assert s.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_PROXIMITY
    assert s.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE  # no fence: no breach


# ---------------------------------------------------------------------------------- MAVProxy
MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent)) or shutil.which("mavproxy.py")


class Console:
    """MAVProxy's stdin/stdout: send a command, wait (bounded) for a line."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc, self.lines, self.seen = proc, queue.Queue(), []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def cmd(self, text: str) -> None:
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    def expect(self, needle: str, timeout_s: float = 15.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                continue
            self.seen.append(line)
            if needle in line:
                return line
        pytest.fail(f"MAVProxy did not print {needle!r} within {timeout_s} s; it printed:\n" + "\n".join(self.seen[-40:]))


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy is not installed (pip install -e '.[gcs]')")
def test_mavproxy_connects_fetches_params_lists_missions_arms_and_changes_mode(tmp_path) -> None:
    port, ugv_port, out_port = free_udp_ports(3)
    sitl = subprocess.Popen([sys.executable, "-m", "deploy.sitl", "--stage", "1", "--uav", f"udpout:127.0.0.1:{port}",
                             "--ugv", f"udpout:127.0.0.1:{ugv_port}"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    companion = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a companion computer behind MAVProxy's --out
    companion.bind(("127.0.0.1", out_port))
    companion.settimeout(0.05)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    mp = subprocess.Popen([MAVPROXY, "--master", f"udpin:127.0.0.1:{port}", "--out", f"udpout:127.0.0.1:{out_port}",
                           "--nowait", "--aircraft", "mine"], cwd=tmp_path, stdin=subprocess.PIPE,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    stop = threading.Event()
    try:
        con = Console(mp)
        con.expect("Detected vehicle 1:1")
        con.cmd("param fetch")
        line = con.expect("Received ", 20)
        from deploy.vehicle import Vehicle as _V  # the count the vehicle serves
        n = len(_V("uav", UdpLink("udpout:127.0.0.1:9"), 1, M.MAV_TYPE_QUADROTOR).params.params)
        assert line.strip().startswith(f"Received {n} parameters"), line
        con.cmd("param set COM_OF_LOSS_T 1.5")
        con.cmd("param set MAV_SYS_ID 7")
        con.expect("Failed to set MAV_SYS_ID to 7")    # read-only: refused, the old value echoed
        con.cmd("param show COM_OF_LOSS_T")
        assert con.expect("COM_OF_LOSS_T").split()[-1] == "1.5"
        con.cmd("wp list")
        con.expect("Requesting 0 waypoints")
        con.cmd("arm throttle")
        con.expect("ARMED")
        con.cmd("long DO_SET_MODE 1 6")                 # OFFBOARD without setpoints: PX4's refusal
        con.expect("offboard denied, no setpoint stream")

        def stream() -> None:                            # setpoints through MAVProxy, as a companion sends them
            enc, peer = CommandEncoder(1, 191, 1, 1), None
            while not stop.is_set():
                try:
                    _, peer = companion.recvfrom(65535)
                except (socket.timeout, BlockingIOError):
                    pass
                if peer:
                    companion.sendto(enc.encode(RateThrustCommand(0.0, 0.0, 0.0, 0.5), 0), peer)
                time.sleep(0.05)
        threading.Thread(target=stream, daemon=True).start()
        time.sleep(0.5)
        con.cmd("long DO_SET_MODE 1 6")
        con.expect("Mode OFFBOARD")
        con.cmd("long DO_SET_MODE 1 4 3")               # HOLD (AUTO.LOITER)
        con.expect("Mode LOITER")
        assert not any("fence breach" in s for s in con.seen), "MAVProxy reported a fence breach"
    finally:
        stop.set()
        for p in (mp, sitl):
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        companion.close()
    out = sitl.stdout.read()
    assert "uav: armed" in out and "ep 0 start" in out
