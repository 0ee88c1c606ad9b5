"""The companion-computer flight bridge: fly exported policies over MAVLink.

    python -m deploy.fly --policy DIR --uav udpin:0.0.0.0:14540 --ugv udpin:0.0.0.0:14541 \
        [--signing-key FILE] [--episodes N] [--json OUT] [--tlog FILE]

DIR is what ``python -m deploy.export`` wrote (manifest.json, uav.onnx, ugv.onnx). The bridge
builds each observation from received telemetry only, runs the models in onnxruntime (no
torch), streams setpoints at the telemetry tick rate (the manifest's control rate), arms,
enters OFFBOARD, holds the UAV when it arrives, and stops sending when telemetry is older
than --stale-s so the vehicle's failsafe takes over. Without --ugv only the UAV is flown.
Exit codes: 0 done, 2 bad input, 3 a vehicle was lost (or never heard), 4 the bridge refuses to
fly a vehicle (an autopilot it does not know; ArduCopter's GUID_OPTIONS / ATC_ANGLE_BOOST that
cannot be set).
"""
from __future__ import annotations

import argparse
import json
import sys


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.fly", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", required=True, help="exported folder (manifest.json + ONNX models)")
    ap.add_argument("--uav", default="udpin:0.0.0.0:14540", help="UAV link (default: %(default)s)")
    ap.add_argument("--ugv", default=None, help="UGV link, e.g. udpin:0.0.0.0:14541 (default: fly the UAV only)")
    ap.add_argument("--uav-sensors", default=None,
                    help="second UAV link for the mine sensors and announcements (deploy.mine_json), e.g. "
                         "udpin:127.0.0.1:14570; position and attitude then come from the autopilot")
    ap.add_argument("--signing-key", default=None, help="MAVLink 2 signing key file (hex, raw 32 bytes or passphrase)")
    ap.add_argument("--episodes", type=int, default=None, help="stop after N episodes the vehicle announces")
    ap.add_argument("--json", default=None, help="write the summary (success rate, CI, latency) here")
    ap.add_argument("--tlog", default=None, help="log every frame in and out as a .tlog")
    ap.add_argument("--stale-s", type=float, default=0.5, help="telemetry older than this stops setpoints (s)")
    ap.add_argument("--lost-s", type=float, default=3.0, help="silence after which a vehicle counts as lost (s)")
    ap.add_argument("--connect-timeout", type=float, default=30.0, help="wait this long for the vehicles (s)")
    ap.add_argument("--tilt-guard", choices=("auto", "on", "off"), default="auto",
                    help="keep the training vehicle's tilt limit in the bridge; auto: for ArduPilot, not PX4")
    args = ap.parse_args(argv)
    from deploy.bridge import FlightBridge, VehicleLost, VehicleRefused
    from deploy.cli import stop_on_signals
    from deploy.link import read_signing_key
    if args.episodes is not None and args.episodes < 1:
        print("error: --episodes must be >= 1", file=sys.stderr)
        return 2
    try:
        key = read_signing_key(args.signing_key) if args.signing_key else None
        bridge = FlightBridge(args.policy, args.uav, args.ugv, key, args.episodes, args.tlog, args.stale_s,
                              args.lost_s, args.connect_timeout, uav_sensors=args.uav_sensors,
                              tilt_guard={"auto": None, "on": True, "off": False}[args.tilt_guard])
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    stop_on_signals(bridge)
    print(f"fly: {args.policy} -> UAV {args.uav}" + (f", UGV {args.ugv}" if args.ugv else ""), flush=True)
    code = 0
    try:
        summary = bridge.run()
    except VehicleLost as e:
        print(f"error: {e}", file=sys.stderr)
        summary, code = bridge.summary(), 3
    except VehicleRefused as e:
        print(f"error: {e}", file=sys.stderr)
        summary, code = bridge.summary(), 4
    finally:
        bridge.close()
    if args.json:
        with open(args.json, "w") as f:
            json.dump(summary, f, indent=2)
    lat = summary["latency_telemetry_to_setpoint"]["uav"]
    if summary["episodes"]:
        lo, hi = summary["ci95"]
        print(f"fly: {summary['episodes']} episodes, success {summary['success_rate']:.1%} "
              f"(95% CI {lo:.1%} .. {hi:.1%})", flush=True)
    if lat["n"]:
        print(f"fly: telemetry -> setpoint latency p50 {lat['p50_ms']:.3f} ms, p99 {lat['p99_ms']:.3f} ms "
              f"({lat['n']} setpoints)", flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
