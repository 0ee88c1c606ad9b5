"""Interoperability: MAVSDK (the native C++ library, `mavsdk` 4.x binding) flies deploy.sitl.

Nothing here is ours on the client side: MAVSDK discovers the autopilot from its HEARTBEAT,
decodes PX4's custom modes, arms, streams SET_ATTITUDE_TARGET at 20 Hz and starts offboard
with its own DO_SET_MODE, exactly as it does against PX4 SITL.
"""
from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

mavsdk_mod = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action, ActionError  # noqa: E402
from mavsdk.plugins.offboard import AttitudeRate, Offboard  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402

from deploy.link import free_udp_ports  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def wait_for(pred, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    pytest.fail(f"timed out after {timeout_s} s waiting for {what}")


@pytest.fixture
def system():
    port, ugv_port = free_udp_ports(2)
    sitl = subprocess.Popen([sys.executable, "-m", "deploy.sitl", "--stage", "1", "--speed", "1",
                             "--uav", f"udpout:127.0.0.1:{port}", "--ugv", f"udpout:127.0.0.1:{ugv_port}"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        mavsdk.add_any_connection_with_handle(f"udpin://127.0.0.1:{port}")
        s = mavsdk.first_autopilot(15.0)
        assert s is not None, "MAVSDK discovered no autopilot"
        yield s, sitl
    finally:
        mavsdk.destroy()
        sitl.terminate()
        try:
            sitl.wait(10)
        except subprocess.TimeoutExpired:
            sitl.kill()


def test_mavsdk_discovers_reads_arms_flies_offboard_and_sees_failsafe(system) -> None:
    s, sitl = system
    tel, action, offboard = Telemetry(s), Action(s), Offboard(s)
    # telemetry: position and attitude of the UAV at its start pose (x 3 m, altitude 2 m)
    pv = wait_for(lambda: (p := tel.position_velocity_ned()) and not math.isnan(p.position.north_m) and p, 5,
                  "LOCAL_POSITION_NED")
    assert abs(pv.position.north_m - 3.0) < 0.5 and abs(pv.position.down_m + 2.0) < 0.05
    q = wait_for(lambda: (a := tel.attitude_quaternion()) and not math.isnan(a.w) and a, 5, "ATTITUDE_QUATERNION")
    assert abs(q.w ** 2 + q.x ** 2 + q.y ** 2 + q.z ** 2 - 1) < 1e-4
    wait_for(lambda: tel.flight_mode() == FlightMode.HOLD, 5, "HOLD before offboard")
    assert not tel.armed()
    # offboard refused without a setpoint stream is MAVSDK's own check; arming is ours
    action.arm()
    wait_for(tel.armed, 5, "armed")
    yaw0 = wait_for(lambda: (e := tel.attitude_euler()) and not math.isnan(e.yaw_deg) and e.yaw_deg + 1000, 5,
                    "ATTITUDE") - 1000
    offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 40.0, 0.5))  # yaw right at 40 deg/s, hover thrust
    offboard.start()
    wait_for(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 5, "OFFBOARD")
    ya, ta = tel.attitude_euler().yaw_deg, time.monotonic()
    time.sleep(1.5)
    yb, tb = tel.attitude_euler().yaw_deg, time.monotonic()
    rate = ((yb - ya + 180) % 360 - 180) / (tb - ta)
    assert 30.0 < rate < 50.0, (ya, yb, rate)  # the vehicle turns at the commanded 40 deg/s
    assert ((ya - yaw0 + 180) % 360 - 180) > 0
    assert abs(tel.position_velocity_ned().position.down_m + 2.0) < 0.3  # hover thrust holds altitude
    # a flying UAV refuses a plain disarm
    with pytest.raises(ActionError):
        action.disarm()
    # setpoints stop without any mode command: the vehicle's failsafe holds
    offboard.destroy()
    wait_for(lambda: tel.flight_mode() == FlightMode.HOLD, 5, "HOLD after setpoint loss")
    yaw2 = tel.attitude_euler().yaw_deg
    time.sleep(1.0)
    assert abs(((tel.attitude_euler().yaw_deg - yaw2) + 180) % 360 - 180) < 1.0  # holding: no more turning
    assert tel.armed()
    sitl.terminate()
    out, _ = sitl.communicate(timeout=10)
    assert "Failsafe uav: offboard lost" in out and "ep 0 start" in out
