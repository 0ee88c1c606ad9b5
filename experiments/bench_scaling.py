"""How far one learner scales, and which process layout is fastest on this machine, in one run.

1. Learner ingest capacity over Zenoh: F flooder processes replay one pre-encoded 64-step
   UAV segment as fast as Zenoh lets them (BLOCK congestion: they wait when the learner is
   behind), each with its liveliness token like an actor. The learner service runs in its
   own process and counts validated samples it accepts per second: first with updates off
   (decode + validate + ingest only: the wire's ceiling), then with updates on (the real
   service, PPO2-ICM update every buffer_size samples; ``max_policy_lag`` lifted so replayed
   segments are not dropped as stale). No env runs here: this is the learner alone.
2. Scaling table: samples/s reaching the learner for the real loop (learner service + actors
   over Zenoh, updates included) with 1, 2, 4 actor processes sharing the same total envs,
   plus the in-process driver with 1 and 2 workers; the overhead per added process is the
   loss against the 1-process rate. From these the defaults of launch_local.sh / python -m
   actors / python -m learner --local are chosen.

Numbers depend on load from other processes (the load average is printed with them);
ratios within this run are the comparable figures.

    .venv/bin/python -m experiments.bench_scaling [--seconds 40] [--envs 16] [--flooders 2]
        [--ingest-seconds 15] [--skip-ingest] [--skip-table] [--out docs/results/bench/bench_scaling.txt]
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from experiments.report_out import emit_report
from minesar.metrics import read_rows


ROOT = Path(__file__).resolve().parents[1]

PY = sys.executable
RUN = "scale"


def _load() -> str:
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def _free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


# ------------------------------------------------------------------------------------------ 1. ingest
def _flooder(endpoint: str, actor_id: str, payload: bytes, stop_at: float) -> None:
    """A spawn-context process: an actor's liveliness token and trajectory publisher, no env."""
    from minesar.wire.session import ZenohConfig, declare_publisher, open_session, wait_matching
    from minesar.wire.topics import alive_key, traj_key
    s = open_session(ZenohConfig(connect=[endpoint]))
    try:
        token = s.liveliness().declare_token(alive_key(RUN, actor_id))
        pub = declare_publisher(s, traj_key(RUN, "uav", actor_id))
        wait_matching(pub, 20)
        time.sleep(0.5)  # the learner sees the token before the first segment
        while time.time() < stop_at:
            pub.put(payload)
        token.undeclare()
    finally:
        s.close()


def _learner(endpoint: str, run_dir: str, updates: bool, seconds: float, warmup: float, result_q) -> None:
    """A spawn-context process: the learner service, counting accepted samples after ``warmup``."""
    import torch
    torch.set_num_threads(1)
    from learner.config import load_config
    from learner.service import LearnerService, ServiceOptions
    cfg = load_config(str(ROOT / "configs" / "paper.yaml"))
    cfg = dataclasses.replace(cfg, max_policy_lag=10**9, stage=dataclasses.replace(cfg.stage, promote=False))
    svc = LearnerService(cfg, run_dir, ServiceOptions(listen=endpoint, run_id=RUN, quiet=True, tensorboard=False))
    core = svc.core
    add = core.add_segment
    marks: dict[str, float] = {}

    def counted(seg, actor_id="local", nbytes=0):
        ok = add(seg, actor_id=actor_id, nbytes=nbytes)
        now = time.monotonic()
        if "t0" not in marks and now - marks.setdefault("start", now) >= warmup:
            marks["t0"], marks["s0"] = now, core.counters["uav_steps"]
        if not updates:  # ingest only: nothing kept, nothing trained
            core.buffers["uav"].clear()
            core.buffered["uav"] = 0
        marks["t1"], marks["s1"] = now, core.counters["uav_steps"]
        return ok
    core.add_segment = counted
    svc.run(max_wall_s=seconds)
    rate = (marks["s1"] - marks["s0"]) / (marks["t1"] - marks["t0"]) if "t0" in marks and marks["t1"] > marks["t0"] else 0.0
    result_q.put({"rate": rate, "updates": core.counters["updates"], "dropped": svc.drops.total})


def ingest_capacity(flooders: int, seconds: float, updates: bool) -> dict[str, float]:
    import numpy as np
    from minesar.segment import Segment
    from minesar.sim.spec import OBS_DIM
    from minesar.wire import encode_segment
    from minesar.wire.session import spawn_context
    rng = np.random.default_rng(0)
    t, d = 64, OBS_DIM["uav"]
    obs = rng.normal(size=(t, d)).astype(np.float32)
    seg = Segment("uav", obs, rng.uniform(-1, 1, (t, 4)).astype(np.float32), np.zeros(t, np.float32),
                  rng.normal(size=t).astype(np.float32), np.zeros(t, bool), np.zeros(t, bool),
                  np.roll(obs, -1, 0), policy_version=0, stage=1)
    ctx = spawn_context()
    ep = _free_endpoint()
    q = ctx.Queue()
    with tempfile.TemporaryDirectory(prefix="bench_ingest_") as tmp:
        warmup = 3.0
        lp = ctx.Process(target=_learner, args=(ep, os.path.join(tmp, "run"), updates, seconds + warmup + 4, warmup + 4, q))
        lp.start()
        time.sleep(4.0)  # the learner listens before the flooders connect
        stop_at = time.time() + seconds + warmup + 2
        fl = [ctx.Process(target=_flooder, args=(ep, f"flood-{i}", encode_segment(RUN, f"flood-{i}", seg), stop_at))
              for i in range(flooders)]
        for p in fl:
            p.start()
        res = q.get(timeout=seconds + 120)
        lp.join(timeout=30)
        for p in fl:
            p.join(timeout=30)
            if p.is_alive():
                p.terminate()
    return res


# ------------------------------------------------------------------------------------------ 2. table
def _rate(metrics: Path, skip_s: float) -> float:
    rows = read_rows(metrics, missing_ok=False)
    rows = [r for r in rows if r["wall_s"] >= skip_s]
    if len(rows) < 2:
        return float("nan")
    return sum(r["samples_ingested"] for r in rows[1:]) / (rows[-1]["wall_s"] - rows[0]["wall_s"])


def run_zenoh(tmp: Path, actors: int, envs: int, seconds: float) -> float:
    runs = tmp / f"z{actors}"
    ep = _free_endpoint()
    lp = subprocess.Popen([PY, "-m", "learner", "--run-id", "b", "--runs-dir", str(runs), "--listen", ep,
                           "--stage1-only", "--quiet", "--no-tensorboard", "--max-minutes", str(seconds / 60)],
                          cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ap = subprocess.Popen([PY, "-m", "actors", "--connect", ep, "--run-id", "b", "--num-actors", str(actors),
                           "--envs-per-actor", str(max(1, envs // actors)), "--actor-prefix", "bench"], cwd=ROOT,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        lp.wait(timeout=seconds + 120)
    finally:
        ap.send_signal(signal.SIGTERM)
        ap.wait(timeout=30)
    r = _rate(runs / "b" / "metrics.jsonl", skip_s=seconds * 0.2)
    shutil.rmtree(runs, ignore_errors=True)
    return r


def run_local(tmp: Path, workers: int, envs: int, seconds: float) -> float:
    runs = tmp / f"l{workers}"
    subprocess.run([PY, "-m", "learner", "--local", "--envs", str(envs), "--workers", str(workers), "--stage1-only",
                    "--run-id", "b", "--runs-dir", str(runs), "--quiet", "--no-tensorboard",
                    "--max-minutes", str(seconds / 60)], cwd=ROOT, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, timeout=seconds + 120, check=True)
    r = _rate(runs / "b" / "metrics.jsonl", skip_s=seconds * 0.2)
    shutil.rmtree(runs, ignore_errors=True)
    return r


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=40.0, help="wall time of each training run (default: %(default)s)")
    ap.add_argument("--envs", type=int, default=16, help="total envs in every layout (default: %(default)s)")
    ap.add_argument("--flooders", type=int, default=2, help="publisher processes for the ingest test (default: %(default)s)")
    ap.add_argument("--ingest-seconds", type=float, default=15.0, help="measured window of each ingest test")
    ap.add_argument("--actors", default="1,2,4", help="actor-process counts of the table (default: %(default)s)")
    ap.add_argument("--skip-ingest", action="store_true")
    ap.add_argument("--skip-table", action="store_true")
    ap.add_argument("--out", default=None, help="also write the report to this file")
    args = ap.parse_args(argv)
    lines = [f"bench_scaling: {os.cpu_count()} cpus, load avg at start {_load()}"]
    print(lines[0], flush=True)
    if not args.skip_ingest:
        off = ingest_capacity(args.flooders, args.ingest_seconds, updates=False)
        print(f"  ingest, updates off: {off} (load {_load()})", flush=True)
        on = ingest_capacity(args.flooders, args.ingest_seconds, updates=True)
        print(f"  ingest, updates on: {on} (load {_load()})", flush=True)
        lines += [f"1. learner ingest over Zenoh ({args.flooders} flooder processes replaying 64-step UAV segments, "
                  f"{args.ingest_seconds:.0f} s window):",
                  f"   updates off (decode + validate + ingest)   {off['rate']:9.0f} samples/s   "
                  f"(dropped {off['dropped']})",
                  f"   updates on  (PPO2-ICM every 4096 samples)  {on['rate']:9.0f} samples/s   "
                  f"({on['updates']} updates; x{on['rate'] / off['rate']:.2f} of updates off)"]
    if not args.skip_table:
        counts = [int(x) for x in args.actors.split(",") if x.strip()]
        with tempfile.TemporaryDirectory(prefix="bench_scaling_") as d:
            tmp = Path(d)
            z = {}
            for n in counts:
                z[n] = run_zenoh(tmp, n, args.envs, args.seconds)
                print(f"  zenoh {n} actors: {z[n]:.0f} (load {_load()})", flush=True)
            loc = {}
            for w in (1, 2):
                loc[w] = run_local(tmp, w, args.envs, args.seconds)
                print(f"  local {w} workers: {loc[w]:.0f} (load {_load()})", flush=True)
        base = z[counts[0]]
        lines.append(f"2. samples/s reaching the learner, stage 1, {args.envs} envs in all, {args.seconds:.0f} s each, "
                     f"updates included (first 20 % skipped):")
        for n in counts:
            per = (base - z[n]) / (n - counts[0]) if n != counts[0] else 0.0
            lines.append(f"   Zenoh, {n} actor(s) x {max(1, args.envs // n)} envs   {z[n]:9.0f}   x{z[n] / base:.2f}"
                         + (f"   ({per:.0f} samples/s lost per added actor)" if n != counts[0] else ""))
        for w in (1, 2):
            lines.append(f"   in-process, {w} worker(s)          {loc[w]:9.0f}   x{loc[w] / base:.2f} of Zenoh {counts[0]}")
    lines.append(f"load avg at end {_load()}")
    return emit_report(lines, args.out)


if __name__ == "__main__":
    sys.exit(main())
