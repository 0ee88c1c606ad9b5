"""The real firmware: ArduCopter SITL built by scripts/build_ardupilot.sh (skipped, with the
reason, when it is not built). Run them with scripts/test_ardupilot.sh.

- the bridge's ArduPilot preflight against ArduCopter with its own physics (``--model quad``):
  it finds ArduCopter from the HEARTBEAT, sets GUID_OPTIONS bit 3 and ATC_ANGLE_BOOST = 0 through
  the parameter protocol (the firmware's PARAM_VALUE echoes them), switches to GUIDED_NOGPS and arms;
- an exported policy flies the mine through ArduCopter with the mine as its JSON physics
  (two episodes; the success rate over 50 is measured by experiments.ardupilot_gap, not pinned here).
"""
from __future__ import annotations

import threading
import time

import pytest

pytest.importorskip("onnxruntime")

from deploy import ardupilot  # noqa: E402
from deploy import autopilot as ap  # noqa: E402

pytestmark = pytest.mark.skipif(ardupilot.binary() is None, reason=ardupilot.why_absent())


def test_bridge_configures_guided_nogps_and_arms_real_arducopter(exported_policy, tmp_path) -> None:
    from deploy.bridge import FlightBridge
    from deploy.link import free_udp_ports
    (port,) = free_udp_ports(1)
    logs: list[str] = []
    bridge = FlightBridge(exported_policy, f"udpin:127.0.0.1:{port}", None, connect_timeout_s=60, log=logs.append,
                          stale_s=2.0, lost_s=10.0)
    sitl = ardupilot.ArduCopterSITL(tmp_path, f"udpclient:127.0.0.1:{port}", model="quad", speedup=2,
                                    instance=ardupilot.free_instance())
    side = bridge.sides["uav"]
    done = {}

    def watch() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (side.armed and side.mode == ap.COPTER_GUIDED_NOGPS):
            time.sleep(0.1)
        done["ok"] = side.armed and side.mode == ap.COPTER_GUIDED_NOGPS
        bridge.stop = True
    with sitl:
        threading.Thread(target=watch, daemon=True).start()
        try:
            bridge.run()
        finally:
            bridge.close()
        tail = sitl.log_tail()
    assert done.get("ok"), "not armed in GUIDED_NOGPS within 120 s:\n" + "\n".join(logs[-30:]) + "\n" + tail
    assert side.profile is ap.ARDUCOPTER
    assert int(side.params["GUID_OPTIONS"]) & 8 and side.params["ATC_ANGLE_BOOST"] == 0  # the firmware's own echo
    assert any("ArduCopter" in s for s in logs)


def test_policy_flies_the_mine_through_arducopter(exported_policy, tmp_path) -> None:
    from deploy.fly_ardupilot import fly
    logs: list[str] = []
    out = fly(exported_policy, "original", episodes=2, seed=0, speedup=4, workdir=tmp_path, log=logs.append)
    b, w = out["bridge"], out["world"]
    assert w is not None and w["episodes"] == 2, "\n".join(logs[-40:])
    assert b["episodes"] == 2
    assert [r["success"] for r in b["results"]] == [r["success"] for r in w["results"]]
    # the policy flew the firmware: setpoints answered ArduPilot's telemetry ticks, each episode
    # left the stand (spooled up to lift its weight) and ended by the env's rules
    assert b["latency_telemetry_to_setpoint"]["uav"]["n"] > 20
    assert all(r["time_s"] > 0.2 for r in w["results"]) and w["counts"].get("bad_servo_packet", 0) == 0
    assert any("GUID_OPTIONS=" in s for s in logs) and any("ArduCopter" in s for s in logs)
