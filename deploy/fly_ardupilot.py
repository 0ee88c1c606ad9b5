"""Fly an exported policy through ArduCopter SITL (the real firmware) in the mine.

    python -m deploy.fly_ardupilot --policy DIR --layout original --episodes 50 [--seed 0] \
        [--speedup 5] [--json OUT] [--workdir DIR] [--restart-per-episode]

Three processes, all on 127.0.0.1: ``deploy.mine_json`` (the mine as ArduPilot's JSON physics
backend, mine sensors and episode announcements on a MAVLink link of their own), ArduCopter SITL
(``--model JSON``; MAVLink to the bridge on serial0, to the world on serial1) and the flight
bridge (``deploy.bridge.FlightBridge`` with ``uav_sensors``), which finds ArduCopter from its
HEARTBEAT, sets GUID_OPTIONS / ATC_ANGLE_BOOST itself and flies GUIDED_NOGPS. Stage 1 (the UAV):
the UGV would stay deploy.sitl's rover (docs/deploy.md, "ArduPilot").
Needs scripts/build_ardupilot.sh to have run (exit 2 with the reason otherwise).

``--restart-per-episode`` flies every episode as a flight of its own: the three processes start
fresh for episode k (mine seed SEED+k, the world at the start pose, the firmware booted, armed
and flown once), as a real vehicle flies one search per takeoff. Nothing of an earlier episode
(firmware state, the stand, the EKF) reaches a later one; it costs a boot per episode.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from deploy import ardupilot
from deploy.link import free_udp_ports
from deploy.quad import QuadParams
from minesar.stats import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
# ArduCopter settings for the mine (besides the motor conventions of deploy.quad): no fence, no
# RC or battery failsafe (SITL has no radio or battery here), telemetry on serial1 for the world.
FIRMWARE_PARAMS = {"FENCE_ENABLE": 0, "FS_THR_ENABLE": 0, "BATT_MONITOR": 0, "SERIAL1_PROTOCOL": 2,
                   "SR1_EXTRA1": 0, "SR1_POSITION": 0}


# The airframe's yaw tune. With ArduCopter's default yaw gains this body does not reach a 1 rad/s
# yaw step within 0.3 s (fit: 148 ms dead time + 382 ms lag; roll and pitch answer in 64 + 18 ms):
# the defaults ramp the yaw target (ATC_ACCEL_Y_MAX), filter the yaw error at 2.5 Hz
# (ATC_RAT_YAW_FLTE) and run a soft yaw P. Tuned as a real airframe is (deploy.rate_step --axis yaw
# --thrust-to-weight 4): 84 + 46 ms, 29 % overshoot. docs/deploy.md, "ArduPilot", has the steps and
# the flights with and without it; --yaw-defaults flies ArduCopter's own gains.
YAW_TUNE = {"ATC_ACCEL_Y_MAX": 0, "ATC_RAT_YAW_P": 0.6, "ATC_RAT_YAW_FLTE": 0}


# The airframe flown: deploy.quad's body with twice the training vehicle's thrust to weight. The
# training vehicle (2: hover at 0.5) turns with no torque limit; on a motor-level body with 2 the
# policy's full-rate demands pin a motor at MOT_SPIN_MIN, ArduCopter trades collective for
# attitude and the UAV sinks to the floor (docs/deploy.md, "ArduPilot": the gap at 2 and at 4).
# The bridge scales the policy's thrust by MOT_THST_HOVER / 0.5, so forces are the training ones.
DEFAULT_THRUST_TO_WEIGHT = 4.0


def airframe(thrust_to_weight: float) -> QuadParams:
    """deploy.quad's body with this maximum thrust over weight (its hover throttle is the inverse)."""
    return QuadParams(hover_thrust=1.0 / thrust_to_weight)


def firmware_params(quad: QuadParams, yaw_tune: bool = True, extra: dict[str, float] | None = None) -> dict[str, float]:
    """What ArduCopter is given for a mine flight: the body's motor conventions, the mine's settings,
    the airframe's yaw tune (unless ``yaw_tune`` is false), then ``extra`` over all of them."""
    return {**quad.firmware_params(), **FIRMWARE_PARAMS, **(YAW_TUNE if yaw_tune else {}), **(extra or {})}


def fly(policy: str | Path, layout: str, episodes: int, seed: int = 0, speedup: float = 5.0,
        workdir: str | Path | None = None, instance: int | None = None, log=print, quad: QuadParams | None = None,
        extra_params: dict[str, float] | None = None, connect_timeout_s: float = 120.0,
        tilt_guard: bool = True, stand_target: str = "attitude", disarm_on_crash: bool = False,
        yaw_tune: bool = True) -> dict[str, Any]:
    quad = quad or airframe(DEFAULT_THRUST_TO_WEIGHT)
    from deploy.bridge import FlightBridge
    work = Path(workdir or tempfile.mkdtemp(prefix="minesar-ardupilot-"))
    work.mkdir(parents=True, exist_ok=True)
    bridge_log = open(work / "bridge.log", "w")
    user_log = log

    def log(text: str) -> None:  # noqa: F811 - every bridge line is kept beside the world's and SITL's logs
        bridge_log.write(text + "\n")
        bridge_log.flush()
        user_log(text)
    p_fc, p_world, p_sensors = free_udp_ports(3)
    instance = ardupilot.free_instance() if instance is None else instance
    json_port = 9002 + 10 * instance
    world_json = work / "world.json"
    world = subprocess.Popen([sys.executable, "-m", "deploy.mine_json", "--layout", layout, "--seed", str(seed),
                              "--episodes", str(episodes), "--port", str(json_port),
                              "--autopilot", f"udpin:127.0.0.1:{p_world}", "--sensors", f"udpout:127.0.0.1:{p_sensors}",
                              "--json", str(world_json), "--trace", str(work / "trace.jsonl"),
                              "--hover-thrust", str(quad.hover_thrust)] + (["--disarm-on-crash"] if disarm_on_crash else []),
                             cwd=ROOT, stdout=open(work / "world.log", "w"),
                             stderr=subprocess.STDOUT, preexec_fn=ardupilot._die_with_parent)
    params = firmware_params(quad, yaw_tune, extra_params)
    sitl = ardupilot.ArduCopterSITL(work / "sitl", f"udpclient:127.0.0.1:{p_fc}", model="JSON:127.0.0.1",
                                    params=params, speedup=speedup, serials={1: f"udpclient:127.0.0.1:{p_world}"},
                                    instance=instance)
    t0 = time.monotonic()
    time.sleep(0.5)
    sitl.start()
    bridge = FlightBridge(policy, f"udpin:127.0.0.1:{p_fc}", None, episodes=episodes, log=log,
                          uav_sensors=f"udpin:127.0.0.1:{p_sensors}", connect_timeout_s=connect_timeout_s,
                          stale_s=2.0, lost_s=30.0, tilt_guard=tilt_guard, reboot_stuck_s=20.0,
                          stand_target=stand_target)
    try:
        summary = bridge.run()
    finally:
        bridge.close()
        try:
            world.wait(30)
        except subprocess.TimeoutExpired:
            world.terminate()
            world.wait(10)
        sitl.stop()
        bridge_log.close()
    out: dict[str, Any] = {"layout": layout, "seed": seed, "episodes": episodes, "speedup": speedup,
                           "restart_per_episode": False, "yaw_tune": yaw_tune,
                           "tilt_guard": tilt_guard, "disarm_on_crash": disarm_on_crash,
                           "thrust_to_weight": 1.0 / quad.hover_thrust, "stand_target": stand_target,
                           "wall_s": time.monotonic() - t0, "bridge": summary, "workdir": str(work)}
    try:
        out["world"] = json.loads(world_json.read_text())
    except (OSError, ValueError):
        out["world"] = None
    return out


def fly_fresh(policy: str | Path, layout: str, episodes: int, seed: int = 0, workdir: str | Path | None = None,
              log=print, **kw: Any) -> dict[str, Any]:
    """``fly`` once per episode: episode k is a one-episode flight on mine seed ``seed + k`` with
    its own SITL, world and bridge (logs in WORKDIR/epKKK). Returns ``fly``'s shape, the
    episodes numbered 0..episodes-1 as one flight of them would be."""
    work = Path(workdir or tempfile.mkdtemp(prefix="minesar-ardupilot-fresh-"))
    t0 = time.monotonic()
    flights = []
    wins = 0
    for k in range(episodes):
        try:
            o = fly(policy, layout, 1, seed + k, workdir=work / f"ep{k:03d}", log=lambda s: None, **kw)
        except Exception as e:  # a boot that failed (ports, connect timeout) is the harness's: once more
            log(f"[fresh] episode {k}: the flight failed to run ({e}); once more")
            o = fly(policy, layout, 1, seed + k, workdir=work / f"ep{k:03d}-retry", log=lambda s: None, **kw)
        flights.append(o)
        won = bool(((o["world"] or {}).get("results") or [{}])[0].get("success"))
        wins += won
        log(f"[fresh] episode {k} (seed {seed + k}): {'success' if won else 'failure'} | "
            f"{wins}/{len(flights)} in {time.monotonic() - t0:.0f} s")
    return merge_flights(flights, work, time.monotonic() - t0)


def merge_flights(flights: list[dict[str, Any]], workdir: Path, wall_s: float) -> dict[str, Any]:
    """One-episode flights (``fly_fresh``) as one flight's result: episode k is flight k's only
    episode; a flight whose world wrote no result (it never started) counts as a failed episode."""
    results: list[dict[str, Any]] = []
    bridge_results: list[dict[str, Any]] = []
    for k, f in enumerate(flights):
        w = (f["world"] or {}).get("results") or [{"episode": 0, "seed": f["seed"], "success": False,
                                                   "uav_arrived": False, "collided": False, "timeout": False,
                                                   "not_flown": True}]
        results.append({**w[0], "episode": k})
        bridge_results += [{**r, "episode": k} for r in f["bridge"].get("results", [])[:1]]
    n, wins = len(results), sum(bool(r["success"]) for r in results)
    bridge_wins = sum(bool(r.get("success")) for r in bridge_results)
    lo, hi = wilson_interval(wins, n)
    first = flights[0] if flights else {}
    w0 = first.get("world") or {}
    counts: dict[str, int] = {}
    for f in flights:
        for c, v in ((f["world"] or {}).get("counts") or {}).items():
            counts[c] = counts.get(c, 0) + v
    world = {"layout": w0.get("layout"), "env": w0.get("env"), "stage": w0.get("stage"), "seed": first.get("seed"),
             "episodes": n, "success_rate": wins / n if n else None, "ci95": [lo, hi],
             "uav_arrival_rate": sum(bool(r.get("uav_arrived")) for r in results) / n if n else None,
             "counts": counts, "physics_time_s": sum((f["world"] or {}).get("physics_time_s", 0.0) for f in flights),
             "results": results}
    bl, bh = wilson_interval(bridge_wins, len(bridge_results))
    bridge = {"episodes": len(bridge_results), "successes": bridge_wins,
              "success_rate": bridge_wins / len(bridge_results) if bridge_results else None, "ci95": [bl, bh],
              "results": bridge_results,
              "autopilot_reboots": {"uav": sum(f["bridge"].get("autopilot_reboots", {}).get("uav", 0) for f in flights)}}
    keep = ("layout", "speedup", "tilt_guard", "disarm_on_crash", "thrust_to_weight", "stand_target", "yaw_tune")
    return {**{k: first.get(k) for k in keep}, "seed": first.get("seed"), "episodes": n, "restart_per_episode": True,
            "wall_s": wall_s, "bridge": bridge, "world": world, "workdir": str(workdir)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m deploy.fly_ardupilot", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", required=True, help="exported folder (python -m deploy.export)")
    ap.add_argument("--layout", default="original")
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--speedup", type=float, default=5.0, help="SITL speed-up over real time (default 5)")
    ap.add_argument("--instance", type=int, default=None, help="SITL instance (ports + 10 x N; default: a free one)")
    ap.add_argument("--workdir", default=None, help="keep logs here (default: a temporary folder)")
    ap.add_argument("--json", default=None, help="write the result here")
    ap.add_argument("--no-tilt-guard", action="store_true",
                    help="do not keep the training vehicle's tilt limit in the bridge (deploy/envelope.py)")
    ap.add_argument("--disarm-on-crash", action="store_true",
                    help="force-disarm ArduCopter at a collision (deploy.mine_json --disarm-on-crash; default: the "
                         "stand catches it armed, so every episode starts from the same firmware state)")
    ap.add_argument("--thrust-to-weight", type=float, default=DEFAULT_THRUST_TO_WEIGHT,
                    help="the airframe's maximum thrust over its weight (default: %(default)s; the training vehicle "
                         "has 2, with no limit on its attitude authority); MOT_THST_HOVER is set to match")
    ap.add_argument("--yaw-defaults", action="store_true",
                    help="fly ArduCopter's default yaw gains instead of the airframe's yaw tune (YAW_TUNE)")
    ap.add_argument("--restart-per-episode", action="store_true",
                    help="fly each episode as a flight of its own: SITL, world and bridge start fresh for every "
                         "episode (a boot per episode); nothing carries over from one episode to the next")
    args = ap.parse_args(argv)
    if ardupilot.binary() is None:
        print(f"error: {ardupilot.why_absent()}", file=sys.stderr)
        return 2
    if args.episodes < 1:
        print("error: --episodes must be >= 1", file=sys.stderr)
        return 2
    if not 1.2 <= args.thrust_to_weight <= 10:
        print(f"error: --thrust-to-weight must be in 1.2..10, got {args.thrust_to_weight}", file=sys.stderr)
        return 2
    kw = dict(speedup=args.speedup, instance=args.instance, tilt_guard=not args.no_tilt_guard,
              quad=airframe(args.thrust_to_weight), disarm_on_crash=args.disarm_on_crash, yaw_tune=not args.yaw_defaults)
    if args.restart_per_episode:
        out = fly_fresh(args.policy, args.layout, args.episodes, args.seed, args.workdir, **kw)
    else:
        out = fly(args.policy, args.layout, args.episodes, args.seed, workdir=args.workdir, **kw)
    if args.json:
        out["command"] = "python -m deploy.fly_ardupilot " + " ".join(sys.argv[1:] if argv is None else argv)
        Path(args.json).write_text(json.dumps(out, indent=2))
    b, w = out["bridge"], out["world"] or {}
    print(f"fly_ardupilot: {args.layout}: {b['episodes']} episodes, success {b['success_rate']:.1%} "
          f"(95% CI {b['ci95'][0]:.1%} .. {b['ci95'][1]:.1%}), world {w.get('success_rate')}, "
          f"{out['wall_s']:.0f} s wall", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
