"""How far ArduCopter's EKF was from the truth in each episode of a deploy.fly_ardupilot flight.

    python -m experiments.ekf_error WORKDIR [--json OUT]

WORKDIR is a flight's folder (``deploy.fly_ardupilot --workdir``): its ``sitl/logs/*.BIN``
DataFlash log holds the EKF's estimate (XKF1, core 0: PN, PE, Yaw) beside the physics state SITL
was given (SIM2: PN, PE; SIM: Yaw), both in the firmware's frame; ``trace.jsonl`` says when each
episode ran and ``world.json`` how it ended. Per episode: the largest horizontal position error
and heading error while it ran, and the rate controllers' integrators (PIDR, PIDP, PIDY: I) just
before it started, which the firmware carries over from the episode before. The policy reads its position from that estimate, so an error of
a metre in an 8 m tunnel decides episodes (docs/deploy.md, "The reset glitch").
"""
from __future__ import annotations

import argparse
import bisect
import json
import math
import sys
from pathlib import Path
from typing import Any


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


PID_AXES = ("PIDR", "PIDP", "PIDY")


def read_log(path: Path) -> tuple[list[tuple[float, float, float, float]], list[tuple[float, float, float, float]],
                                  dict[str, list[tuple[float, float]]]]:
    """(truth, estimate, integrators) from a DataFlash log: (time s, north m, east m, yaw deg) for
    the first two, (time s, I) per rate-controller axis for the last."""
    from pymavlink import DFReader
    log = DFReader.DFReader_binary(str(path), zero_time_base=True)
    truth_pos: list[tuple[float, float, float]] = []
    truth_yaw: list[tuple[float, float]] = []
    est: list[tuple[float, float, float, float]] = []
    integrators: dict[str, list[tuple[float, float]]] = {}
    while True:
        m = log.recv_match(type=["XKF1", "SIM2", "SIM", *PID_AXES])
        if m is None:
            break
        t, kind = m.TimeUS / 1e6, m.get_type()
        if kind in PID_AXES:
            integrators.setdefault(kind, []).append((t, m.I))
        elif kind == "SIM2":
            truth_pos.append((t, m.PN, m.PE))
        elif kind == "SIM":
            truth_yaw.append((t, m.Yaw))
        elif m.C == 0:
            est.append((t, m.PN, m.PE, m.Yaw))
    if not truth_pos or not truth_yaw or not est:
        raise ValueError(f"{path}: no SIM2, SIM or XKF1 messages (a SITL log of ArduCopter with the JSON backend?)")
    yt = [y[0] for y in truth_yaw]
    truth = []
    for t, n, e in truth_pos:
        i = min(bisect.bisect_left(yt, t), len(yt) - 1)
        truth.append((t, n, e, truth_yaw[i][1]))
    return truth, est, integrators


def _before(series: list[tuple[float, float]], t: float) -> float | None:
    ts = [s[0] for s in series]
    i = bisect.bisect_left(ts, t) - 1
    return series[i][1] if i >= 0 else None


def episode_errors(workdir: str | Path) -> list[dict[str, Any]]:
    work = Path(workdir)
    logs = sorted((work / "sitl" / "logs").glob("*.BIN"))
    if not logs:
        raise FileNotFoundError(f"{work}: no sitl/logs/*.BIN (a deploy.fly_ardupilot --workdir?)")
    if len(logs) > 1:  # SITL rebooted (deploy.fly_ardupilot reboots a stuck one): its clock restarted
        print(f"note: {len(logs)} logs in {work / 'sitl' / 'logs'} (SITL rebooted); only the episodes of the last "
              f"one, {logs[-1].name}, are read", file=sys.stderr)
    truth, est, integrators = read_log(logs[-1])
    tt = [s[0] for s in truth]
    spans: dict[int, list[float]] = {}
    with open(work / "trace.jsonl") as f:
        for line in f:
            r = json.loads(line)
            if r["state"] == "running":
                spans.setdefault(r["ep"], [r["t"], r["t"]])[1] = r["t"]
    results = {r["episode"]: r for r in json.loads((work / "world.json").read_text())["results"]}
    out = []
    for ep, (t0, t1) in sorted(spans.items()):
        pos, yaw = [], []
        for t, n, e, y in est:
            if t0 <= t <= t1:
                i = min(bisect.bisect_left(tt, t), len(tt) - 1)
                pos.append(math.hypot(n - truth[i][1], e - truth[i][2]))
                yaw.append(abs(_wrap_deg(y - truth[i][3])))
        if pos:
            out.append({"episode": ep, "success": results.get(ep, {}).get("success"),
                        "max_position_error_m": max(pos), "max_yaw_error_deg": max(yaw), "samples": len(pos),
                        "rate_i_at_start": {a: _before(s, t0) for a, s in integrators.items()}})
    return out


def carry_over(successes: list[bool]) -> dict[str, float | None]:
    """Failure rate after a failed and after a successful episode. Episodes of a fixed layout are
    independent draws in the simulator; a large difference here is state the harness or the
    firmware carries from one episode into the next."""
    after = {True: [], False: []}
    for prev, cur in zip(successes, successes[1:]):
        after[prev].append(not cur)
    rate = lambda xs: sum(xs) / len(xs) if xs else None  # noqa: E731
    return {"fail_after_fail": rate(after[False]), "fail_after_success": rate(after[True])}


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    errs = sorted(r["max_position_error_m"] for r in rows)
    after: dict[str, dict[bool, list[float]]] = {}
    for prev, cur in zip(rows, rows[1:]):
        for axis, v in cur.get("rate_i_at_start", {}).items():
            if v is not None:
                after.setdefault(axis, {True: [], False: []})[bool(prev["success"])].append(v)

    def median(xs: list[float]) -> float | None:
        return sorted(xs)[len(xs) // 2] if xs else None
    integrators = {axis: {"after_success_median": median(d[True]), "after_failure_median": median(d[False])}
                   for axis, d in after.items()}
    return {**carry_over([bool(r["success"]) for r in rows]), "rate_i_at_start": integrators,"episodes": len(rows), "median_max_position_error_m": errs[len(errs) // 2] if errs else None,
            "worst_position_error_m": errs[-1] if errs else None,
            "episodes_over_0_5_m": sum(e > 0.5 for e in errs), "episodes_over_1_m": sum(e > 1.0 for e in errs),
            "worst_yaw_error_deg": max((r["max_yaw_error_deg"] for r in rows), default=None)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.ekf_error", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("workdir", help="a deploy.fly_ardupilot --workdir")
    ap.add_argument("--json", default=None, help="write the per-episode rows and the summary here")
    args = ap.parse_args(argv)
    try:
        rows = episode_errors(args.workdir)
    except (OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for r in rows:
        ok = {True: "ok", False: "FAIL", None: "?"}[r["success"]]
        i_start = " ".join(f"{a[-1]} {v:+.3f}" for a, v in r["rate_i_at_start"].items() if v is not None)
        print(f"episode {r['episode']:3d} {ok:4s} EKF position error up to {r['max_position_error_m']:6.2f} m, "
              f"heading {r['max_yaw_error_deg']:5.1f} deg; rate integrators at the start: {i_start}")
    s = summary(rows)
    print(f"{s['episodes']} episodes: median of the per-episode worst {s['median_max_position_error_m']:.2f} m, "
          f"worst {s['worst_position_error_m']:.2f} m, {s['episodes_over_1_m']} over 1 m, "
          f"heading within {s['worst_yaw_error_deg']:.1f} deg")
    if s["fail_after_fail"] is not None and s["fail_after_success"] is not None:
        print(f"failure rate after a failed episode {s['fail_after_fail']:.2f}, after a success {s['fail_after_success']:.2f}")
    for axis, d in s["rate_i_at_start"].items():
        fmt = lambda v: "-" if v is None else f"{v:+.3f}"  # noqa: E731
        print(f"{axis}.I at the start, median: after a success {fmt(d['after_success_median'])}, "
              f"after a failure {fmt(d['after_failure_median'])}")
    if args.json:
        Path(args.json).write_text(json.dumps({"workdir": str(args.workdir), "summary": s, "episodes": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
