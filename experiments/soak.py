"""Soak: launch_local.sh for a long while under faults, then a report (run by scripts/soak.sh).

    python -m experiments.soak [--minutes 30] [--kill-every 3] [--poison-every 5] [--actors 2]
                           [--envs-per-actor 8] [--config FILE] [--single-stage] [--run-id NAME] [--port 7467]

Faults, on a schedule from the start:
- every --kill-every minutes one actor process is SIGKILLed (the supervisor restarts it);
- every --poison-every minutes the learner publishes a weights message whose tensors do not
  fit the network (SIGUSR1 with MINESAR_FAULT_INJECTION=1, as a learner holding such weights
  would; a third party cannot reach the actors: they connect to the learner only, which
  does not forward between peers); the actors must drop it, count it and go on;
- at half time the learner is SIGTERMed (it writes its final checkpoint; launch_local.sh
  then stops its actors) and launch_local.sh --resume continues the run.
- once, at --flood-at minutes (default 5; 0: never), a client floods the learner with
  trajectory payloads under ids that never declared liveliness (`experiments.flood.flood_once`:
  --flood-ids ids x --flood-per-id payloads of 1 MiB), which the learner must drop within its
  bounds while training goes on.
Actors' status (samples published, weights dropped) comes from the learner's metrics lines;
RSS is sampled every --rss-every s (10) with psutil, written to rss.csv and plotted (rss.png).

Report: learner and actor RSS at start and end and the slope (MB/min, least squares, with its
standard error) after --warmup minutes of each learner process; checked: one slope over both
learner processes (an intercept each) against --max-learner-slope, the actors' against
--max-actor-slope (``--judge-rss rss.csv`` judges a finished soak again), samples the actors published vs the learner accounted for (accepted,
dropped as stale or wrong-stage, buffered in the final checkpoint) and the rest, policy
version and stage across the restart, actors rejoining after each kill, poisoned messages
dropped and actor deaths that were not ours. Exit status 1 when a check fails.
"""
from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from minesar.metrics import read_rows


ROOT = Path(__file__).resolve().parents[1]

# ------------------------------------------------------------------ processes


def children(pid: int) -> list[Any]:
    import psutil
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def find(launcher: subprocess.Popen, module: str) -> list[Any]:
    out = []
    for c in children(launcher.pid):
        try:
            cmd = c.cmdline()
        except Exception:  # noqa: BLE001 - gone meanwhile
            continue
        if module == "learner" and "-m" in cmd and "learner" in cmd:
            out.append(c)
        elif module == "actor" and any("multiprocessing.spawn" in x or "spawn_main" in x for x in cmd) \
                and "resource_tracker" not in " ".join(cmd):
            out.append(c)
    return out


def rss_mb(procs: list[Any]) -> list[float]:
    vals = []
    for p in procs:
        try:
            vals.append(p.memory_info().rss / 2**20)
        except Exception:  # noqa: BLE001
            pass
    return vals


def common_slope(segments: list[list[tuple[float, float]]]) -> tuple[float, float]:
    """One least-squares slope (MB/min) for several segments of (seconds, MB), each with its own
    intercept (the learner before and after its restart), and the slope's standard error from
    the residuals (samples taken as independent, so it understates the error of a sawtooth)."""
    import numpy as np
    segs = [(np.array([p[0] for p in s]) / 60.0, np.array([p[1] for p in s])) for s in segments if len(s) >= 3]
    n = sum(len(t) for t, _ in segs)
    if not segs or n - len(segs) - 1 < 1:
        return float("nan"), float("nan")
    sxx = sum(float(((t - t.mean()) ** 2).sum()) for t, _ in segs)
    k = sum(float(((t - t.mean()) * (y - y.mean())).sum()) for t, y in segs) / sxx
    rss = sum(float(((y - y.mean() - k * (t - t.mean())) ** 2).sum()) for t, y in segs)
    return k, (rss / (n - len(segs) - 1) / sxx) ** 0.5


def metrics(run_dir: Path) -> list[dict]:
    return read_rows(run_dir / "metrics.jsonl")


def launch(args: argparse.Namespace, log: Path, resume: bool) -> subprocess.Popen:
    cmd = ["bash", str(ROOT / "scripts" / "launch_local.sh"), "--actors", str(args.actors), "--envs-per-actor",
           str(args.envs_per_actor), "--run-id", args.run_id, "--listen", f"tcp/127.0.0.1:{args.port}"]
    if args.config:
        cmd += ["--config", args.config]
    if args.single_stage:
        cmd.append("--single-stage")
    if resume:
        cmd.append("--resume")
    env = dict(os.environ, MINESAR_FAULT_INJECTION="1")
    return subprocess.Popen(cmd, cwd=ROOT, stdout=open(log, "ab"), stderr=subprocess.STDOUT,
                            start_new_session=True, env=env)


def stop_launcher(p: subprocess.Popen, timeout: float = 60) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGINT)
        try:
            p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


# ------------------------------------------------------------------ main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--kill-every", type=float, default=3.0, help="minutes between actor SIGKILLs")
    ap.add_argument("--poison-every", type=float, default=5.0, help="minutes between poisoned weights")
    ap.add_argument("--actors", type=int, default=2)
    ap.add_argument("--envs-per-actor", type=int, default=8)
    ap.add_argument("--config", default=None, help="trainer config (default: launch_local.sh's)")
    ap.add_argument("--run-id", default=time.strftime("soak-%Y%m%d-%H%M%S"))
    ap.add_argument("--port", type=int, default=None)
    ap.add_argument("--rss-every", type=float, default=10.0, help="seconds between RSS samples (default: %(default)s)")
    ap.add_argument("--warmup", type=float, default=10.0,
                    help="minutes of each learner process left out of the RSS slopes (default: %(default)s)")
    ap.add_argument("--max-learner-slope", type=float, default=0.5,
                    help="MB/min the learner may grow after warm-up (default: %(default)s)")
    ap.add_argument("--max-actor-slope", type=float, default=0.2,
                    help="MB/min an actor may grow after warm-up, mean per process (default: %(default)s)")
    ap.add_argument("--flood-at", type=float, default=5.0, help="minute of the one flood (0: none; default: %(default)s)")
    ap.add_argument("--single-stage", action="store_true",
                    help="train both agents from the start, so that each learner's window after its warm-up is "
                         "stage 2's steady state (the UGV's first update is a one-time allocation step)")
    ap.add_argument("--flood-ids", type=int, default=600, help="unknown actor ids of the flood (default: %(default)s)")
    ap.add_argument("--flood-per-id", type=int, default=4, help="1 MiB payloads per id (default: %(default)s)")
    ap.add_argument("--judge-rss", metavar="RSS_CSV", default=None,
                    help="only judge a finished soak's rss.csv with the RSS checks above, and exit")
    args = ap.parse_args(argv)
    if args.judge_rss:
        return judge_rss(Path(args.judge_rss), args)
    if args.minutes <= 0 or args.kill_every <= 0 or args.poison_every <= 0 or args.rss_every <= 0:
        print("error: --minutes, --kill-every, --poison-every and --rss-every must be > 0", file=sys.stderr)
        return 2
    if args.warmup < 0 or args.flood_at < 0 or args.flood_ids < 1 or args.flood_per_id < 1:
        print("error: --warmup and --flood-at must be >= 0, --flood-ids and --flood-per-id >= 1", file=sys.stderr)
        return 2
    if args.port is None:
        with socket.socket() as sk:
            sk.bind(("127.0.0.1", 0))
            args.port = sk.getsockname()[1]
    run_dir = ROOT / "runs" / args.run_id
    if run_dir.exists():
        print(f"error: {run_dir} exists; pick another --run-id", file=sys.stderr)
        return 2
    soak_dir = ROOT / "runs" / f"{args.run_id}.soak"
    soak_dir.mkdir(parents=True)
    log = soak_dir / "launch.log"
    total = args.minutes * 60
    restart_at = total / 2
    print(f"soak {args.run_id}: {args.minutes:g} min, actor SIGKILL every {args.kill_every:g} min, poison every "
          f"{args.poison_every:g} min, learner restart at {restart_at / 60:.1f} min; logs in {soak_dir}", flush=True)

    t0 = time.monotonic()
    launcher = launch(args, log, resume=False)
    events: list[dict[str, Any]] = []
    rss: dict[str, list[tuple[float, float]]] = {"learner1": [], "learner2": [], "actors": []}
    next_kill, next_poison, next_rss = args.kill_every * 60, args.poison_every * 60, 0.0
    restarted = False
    before_restart: dict | None = None
    kills = 0
    flood_at = args.flood_at * 60 if args.flood_at > 0 else float("inf")
    try:
        while (el := time.monotonic() - t0) < total:
            if launcher.poll() is not None and not (restarted and el < restart_at + 5):
                print(f"launch_local.sh exited early ({launcher.returncode}); see {log}", flush=True)
                break
            if el >= next_rss:
                lp = find(launcher, "learner")
                rss["learner2" if restarted else "learner1"].extend((el, v) for v in rss_mb(lp)[:1])
                av = rss_mb(find(launcher, "actor"))
                if av:
                    rss["actors"].append((el, sum(av) / len(av)))
                next_rss += args.rss_every
            if el >= flood_at:
                flood_at = float("inf")
                from experiments.flood import flood_once
                print(f"[{el / 60:5.1f} min] flood: {args.flood_ids} unknown ids x {args.flood_per_id} x 1 MiB",
                      flush=True)
                sent = flood_once(args.port, args.run_id, args.flood_ids, args.flood_per_id)
                events.append({"kind": "flood", "t": el, "sent": sent, "t_end": time.monotonic() - t0})
                print(f"[{(time.monotonic() - t0) / 60:5.1f} min] flood sent: {sent}", flush=True)
            if el >= next_kill:
                actors = find(launcher, "actor")
                if actors:
                    victim = actors[kills % len(actors)]
                    os.kill(victim.pid, signal.SIGKILL)
                    kills += 1
                    v = (metrics(run_dir) or [{}])[-1].get("version", 0)
                    events.append({"kind": "kill", "t": el, "pid": victim.pid, "version": v})
                    print(f"[{el / 60:5.1f} min] SIGKILL actor pid {victim.pid}", flush=True)
                next_kill += args.kill_every * 60
            if el >= next_poison and restart_at - 30 <= el < restart_at + 60:
                # a learner being stopped or resuming may never publish it: poison after it is back
                next_poison = restart_at + 60
            if el >= next_poison:
                lp = find(launcher, "learner")
                if lp:
                    os.kill(lp[0].pid, signal.SIGUSR1)
                    events.append({"kind": "poison", "t": el})
                    print(f"[{el / 60:5.1f} min] learner publishes a poisoned weights message", flush=True)
                next_poison += args.poison_every * 60
            if not restarted and el >= restart_at:
                lp = find(launcher, "learner")
                if lp:
                    print(f"[{el / 60:5.1f} min] SIGTERM learner pid {lp[0].pid}; then launch_local.sh --resume",
                          flush=True)
                    os.kill(lp[0].pid, signal.SIGTERM)
                    launcher.wait(timeout=120)
                    before_restart = (metrics(run_dir) or [{}])[-1]
                    events.append({"kind": "restart", "t": el})
                    launcher = launch(args, log, resume=True)
                restarted = True
            time.sleep(1.0)
    finally:
        stop_launcher(launcher)
    return report(args, run_dir, soak_dir, log, events, rss, before_restart)


def write_rss(soak_dir: Path, rss: dict[str, list[tuple[float, float]]], events: list[dict]) -> None:
    """rss.csv (every sample) and rss.png (learner and actor RSS over the soak, faults marked)."""
    with (soak_dir / "rss.csv").open("w") as fh:
        fh.write("process,t_s,rss_mb\n")
        for name, pts in rss.items():
            fh.writelines(f"{name},{t:.1f},{v:.2f}\n" for t, v in pts)
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - matplotlib is in the dev extra
        return
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for name, ax in (("learner1", a1), ("learner2", a1), ("actors", a2)):
        pts = rss[name]
        if pts:
            ax.plot([t / 60 for t, _ in pts], [v for _, v in pts], lw=1,
                    label={"learner1": "learner", "learner2": "learner (resumed)", "actors": "actor (mean)"}[name])
    for e in events:
        for ax in (a1, a2):
            ax.axvline(e["t"] / 60, lw=0.6, alpha=0.5,
                       color={"kill": "grey", "poison": "purple", "restart": "red", "flood": "orange"}[e["kind"]])
    a1.set_ylabel("learner RSS (MB)")
    a2.set_ylabel("actor RSS (MB)")
    a2.set_xlabel("minutes (grey: actor SIGKILL, purple: poisoned weights, red: learner restart, orange: flood)")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(soak_dir / "rss.png", dpi=100)


def rss_checks(rss: dict[str, list[tuple[float, float]]], warmup_min: float, learner_limit: float,
               actor_limit: float) -> list[tuple[bool | None, str]]:
    """The RSS lines of the report as (passed, text); passed is None for a line that only informs.

    The learner's check is one slope over both of its processes after each one's warm-up (an
    intercept each): its RSS is a sawtooth (working sets taken and given back), and one
    process's window alone resolves a slope too coarsely for the limit (docs/distributed.md,
    "Soak"). Each process's own slope is printed beside it."""
    info: list[tuple[bool | None, str]] = []
    warm: dict[str, list[tuple[float, float]]] = {}
    for name, key in (("learner (before restart)", "learner1"), ("learner (after restart)", "learner2"),
                      ("actor (mean per process)", "actors")):
        pts = rss.get(key) or []
        warm[key] = [p for p in pts if p[0] >= pts[0][0] + warmup_min * 60] if pts else []
        w = warm[key]
        if len(w) < 3:
            info.append((None, f"RSS {name}: {len(pts)} samples, too few after the {warmup_min:g} min warm-up"))
            continue
        k, se = common_slope([w])
        info.append((None, f"RSS {name}: {w[0][1]:.0f} MB after warm-up, end {w[-1][1]:.0f} MB, peak "
                           f"{max(v for _, v in pts):.0f} MB, slope {k:+.2f} +- {se:.2f} MB/min over "
                           f"{(w[-1][0] - w[0][0]) / 60:.1f} min"))
    lw = [warm[k] for k in ("learner1", "learner2") if len(warm[k]) >= 3]
    if lw:
        k, se = common_slope(lw)
        minutes = sum((w[-1][0] - w[0][0]) / 60 for w in lw)
        info.append((k <= learner_limit, f"RSS learner: one slope over its {len(lw)} process(es) after warm-up, "
                                         f"{k:+.2f} +- {se:.2f} MB/min over {minutes:.1f} min (limit {learner_limit:g})"))
    if len(warm["actors"]) >= 3:
        k, se = common_slope([warm["actors"]])
        info.append((k <= actor_limit, f"RSS actors: slope of the mean per process {k:+.2f} +- {se:.2f} MB/min "
                                       f"(limit {actor_limit:g})"))
    return info


def judge_rss(csv_path: Path, args: argparse.Namespace) -> int:
    """The RSS checks of a finished soak, from its rss.csv (exit 1 when one fails)."""
    import csv
    rss: dict[str, list[tuple[float, float]]] = {"learner1": [], "learner2": [], "actors": []}
    with open(csv_path) as fh:
        for row in csv.DictReader(fh):
            if row["process"] in rss:
                rss[row["process"]].append((float(row["t_s"]), float(row["rss_mb"])))
    ok = True
    for passed, text in rss_checks(rss, args.warmup, args.max_learner_slope, args.max_actor_slope):
        ok &= passed is not False
        print(("     " if passed is None else "ok   " if passed else "FAIL ") + text)
    return 0 if ok else 1


def report(args, run_dir: Path, soak_dir: Path, log: Path, events: list[dict],
           rss: dict[str, list[tuple[float, float]]], before: dict | None) -> int:
    lines = metrics(run_dir)
    ok = True
    out: list[str] = []

    def check(cond: bool, text: str) -> None:
        nonlocal ok
        ok &= bool(cond)
        out.append(("ok   " if cond else "FAIL ") + text)

    for passed, text in rss_checks(rss, args.warmup, args.max_learner_slope, args.max_actor_slope):
        if passed is None:
            out.append("     " + text)
        else:
            check(passed, text)
    for e in (e for e in events if e["kind"] == "flood"):
        before_f = [v for t, v in rss["learner1"] + rss["learner2"] if t < e["t"]][-1:]
        peak = max((v for t, v in rss["learner1"] + rss["learner2"] if e["t"] <= t <= e["t_end"] + 60), default=None)
        if before_f and peak is not None:
            check(peak - before_f[0] <= 300, f"flood at {e['t'] / 60:.1f} min ({e['sent']}): learner "
                                             f"{before_f[0]:.0f} -> peak {peak:.0f} MB (limit +300 MB)")
    write_rss(soak_dir, rss, events)

    # samples: published by each actor incarnation (its last status seen in the metrics) vs
    # accounted for by the learner
    published = 0
    last_by_actor: dict[str, float] = {}
    for line in lines:
        for actor, st in (line.get("actor_status") or {}).items():
            n = float(st.get("samples_published", 0))
            prev = last_by_actor.get(actor)
            if prev is not None and n < prev:      # a new incarnation of this actor id
                published += prev
            last_by_actor[actor] = n
        if line.get("resumed_from"):               # the learner restarted: its status table is new
            published += sum(last_by_actor.values())
            last_by_actor = {}
    published += sum(last_by_actor.values())
    accepted = sum(sum(x.get("per_actor_samples", {}).values()) for x in lines)
    stale = sum(x.get("samples_dropped_stale", 0) for x in lines)
    wrong_stage = sum(x.get("samples_dropped_stage", 0) for x in lines)
    dropped = stale + wrong_stage
    buffered = 0
    try:
        import torch  # noqa: F401 - the checkpoint loader needs it
        from learner.checkpoint import load_checkpoint
        ck = load_checkpoint(run_dir / "checkpoints" / "latest.pt")
        segs = (ck.get("buffers") or {}).get("segments", {})
        buffered = sum(len(s["obs"]) for a in segs.values() for s in a)
    except Exception as e:  # noqa: BLE001
        out.append(f"     (final checkpoint unreadable: {e})")
    accounted = accepted + dropped + buffered
    restarts = sum(e["kind"] == "restart" for e in events)
    kills = [e for e in events if e["kind"] == "kill"]
    # in flight, a heuristic bound: a SIGKILLed actor may have counted (in its last status) up to one
    # collect (envs x horizon 64 x 2 agents) that never left its process; at the learner's restart
    # each actor may have two collects in transit
    per_collect = args.envs_per_actor * 64 * 2
    horizon_bound = len(kills) * per_collect + restarts * args.actors * 2 * per_collect
    out.append(f"     samples: actors reported {published:.0f} published (last status of each incarnation); "
               f"learner accounted {accounted} (accepted {accepted}, dropped as stale {stale}, "
               f"as another stage's {wrong_stage}, "
               f"buffered at the end {buffered})")
    lost = published - accounted
    out.append(f"     samples lost: {lost:.0f} (negative: published after an actor's last status); "
               f"in-flight bound for {len(kills)} kills + {restarts} restart: {horizon_bound}")
    check(lost <= horizon_bound, "no samples lost beyond those in flight")
    total = accounted or 1
    last_status = (lines[-1].get("actor_status") or {}) if lines else {}
    out.append(f"     stale: {stale / total:.1%} of the samples accounted; actors' pacing in their last status: "
               f"{sum(int(st.get('pace_waits', 0)) for st in last_status.values())} waits, "
               f"{sum(float(st.get('pace_waited_s', 0.0)) for st in last_status.values()):.0f} s waited")
    # trajectory messages of our own actors the learner refused (each learner incarnation counts
    # from zero: sum the last line before each restart and the final one)
    invalid: dict[str, int] = {}
    glued = 0
    for i, x in enumerate(lines):
        if i + 1 == len(lines) or lines[i + 1].get("resumed_from"):
            # our actors are launch_local.sh's "local-<i>"; the flood's ids and any other sender are not ours
            for sender, reasons in (x.get("dropped") or {}).get("by_sender", {}).items():
                if not sender.startswith("local-"):
                    continue
                for reason, n in reasons.items():
                    invalid[reason] = invalid.get(reason, 0) + int(n)
            glued += int(x.get("glued_payloads_recovered", 0))
    check(not invalid, f"no trajectory message of our own actors refused (by reason: {invalid or 'none'}); "
                       f"glued payloads split and kept: {glued}")

    if before is not None:
        after = [x for x in lines if x.get("version", 0) > before.get("version", 0)]
        if after:
            check(after[0]["version"] == before["version"] + 1 and after[0]["stage"] == before["stage"]
                  and after[0]["env_steps"] >= before["env_steps"],
                  f"restart: version {before['version']} -> {after[0]['version']}, stage {before['stage']} -> "
                  f"{after[0]['stage']}, env steps {before['env_steps']} -> {after[0]['env_steps']}")
        else:
            check(False, "restart: no update after the learner came back")
    text = log.read_text(errors="replace") if log.is_file() else ""
    for e in kills:
        back = [x for x in lines if x.get("version", 0) > e["version"] + 1 and x.get("actors_alive") == args.actors]
        check(bool(back), f"kill at {e['t'] / 60:.1f} min: actors back to {args.actors} alive"
                          + (f" by version {back[0]['version']}" if back else ""))
    died = text.count(" died (exit")
    check(died == len(kills), f"actor deaths {died}, SIGKILLs sent {len(kills)} (no other death)")
    poisons = sum(e["kind"] == "poison" for e in events)
    sent = text.count("fault injection: published")
    dropped_w = text.count("dropped a weights message")
    counted = max((x.get("actor_bad_weights_total", 0) for x in lines), default=0)
    check(sent == poisons and dropped_w >= poisons and (poisons == 0 or counted > 0),
          f"poisoned messages {poisons} (learner published {sent}); actor drops logged {dropped_w}, "
          f"largest actor_bad_weights_total in the metrics {counted}")
    if lines:
        last = lines[-1]
        out.append(f"     end: update {last['update']}, version {last['version']}, env steps {last['env_steps']}, "
                   f"stage {last['stage']}, actors alive {last.get('actors_alive')}")
    print("\n".join(["", f"soak report ({args.minutes:g} min, run {args.run_id})", *out]), flush=True)
    (soak_dir / "report.txt").write_text("\n".join(out) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
