"""Flood a learner service with trajectory payloads under ids that never declared liveliness,
and measure what it costs the learner (issue 18, item 1).

All traffic stays on 127.0.0.1 (scouting off); every Zenoh session is in a spawned process.
Two parts, both optional:

- *memory*: a learner service with no actors; one client puts ``--per-id`` payloads of
  ``--payload-mib`` MiB under each of ``--ids`` unknown ids (``minesar/<run>/traj/uav/x<i>``) as
  fast as Zenoh takes them. Learner RSS is sampled every 0.1 s: baseline (before), peak and
  after the grace (when held segments have expired). Payloads are real trajectory messages of
  the tree under test (``--payload segment``: they pass every cheap check, the worst case for
  the learner) or zeros (``--payload zeros``).
- *throughput* (``--actor-seconds S``): then a real actor (``actors.actor``) trains against the
  learner; after S s of warm-up, ``--windows`` pairs of S-second windows alternate without and
  with the same flood spread over the window (alternating, because the machine's other load
  drifts). Reports env steps the learner accepted per second and updates in each window.

Run against another tree (e.g. the code before a change) with ``PYTHONPATH=TREE``: the learner,
actor and encoder then come from there (this file uses only APIs both sides have).

    .venv/bin/python experiments/flood.py --ids 600 --per-id 4 --label after \\
        --out docs/results/flood/after.json
"""
from __future__ import annotations

import argparse
import json
import logging
import multiprocessing as mp
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RUN = "flood"
MiB = 2**20


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _CountWarnings(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.n = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.n += 1


def _learner(port: int, run_dir: str, seconds: float, out) -> None:
    import torch
    torch.set_num_threads(1)
    counter = _CountWarnings()
    logging.getLogger("minesar").addHandler(counter)
    logging.getLogger("minesar").setLevel(logging.INFO)
    from learner.config import default_config
    from learner.service import LearnerService, ServiceOptions
    svc = LearnerService(default_config(), run_dir, ServiceOptions(
        listen=f"tcp/127.0.0.1:{port}", run_id=RUN, quiet=True, tensorboard=False))
    out.put(("t0", svc.core._t0, os.getpid()))
    svc.run(max_wall_s=seconds)
    snap = svc.drops.snapshot()
    out.put(("done", {"dropped_by_reason": snap["by_reason"], "dropped_total": snap["total"],
                      "senders_tracked": len(snap["by_sender"]), "warning_lines": counter.n,
                      "env_steps": svc.core.env_steps, "updates": svc.core.counters["updates"]}))


def _segment_bytes(actor: str, payload_mib: float, kind: str, run: str = RUN) -> bytes:
    if kind == "zeros":
        return bytes(int(payload_mib * MiB))
    import numpy as np
    from minesar.segment import Segment
    from minesar.sim.spec import ACTION_SPECS, OBS_DIM
    from minesar.wire import encode_segment
    d, a = OBS_DIM["uav"], ACTION_SPECS["uav"].dim
    per_step = 4 * (2 * d + a + 3) + 2     # obs + next_obs + actions + logp, rewards + two flags
    target = int(payload_mib * MiB)
    t = max(1, target // per_step)
    z = np.zeros
    while True:  # the smallest segment of at least the target size
        seg = Segment("uav", z((t, d), np.float32), z((t, a), np.float32), z(t, np.float32), z(t, np.float32),
                      z(t, bool), z(t, bool), z((t, d), np.float32), policy_version=0, stage=1)
        data = encode_segment(run, actor, seg)
        if len(data) >= target:
            return data
        t += (target - len(data)) // per_step + 1


def _flooder(port: int, ids: int, per_id: int, payload_mib: float, kind: str, spread_s: float,
             rounds: int, go, out, run: str = RUN) -> None:
    from minesar.wire.session import ZenohConfig, declare_publisher, open_session, wait_connected
    from minesar.wire.topics import traj_key
    s = open_session(ZenohConfig(connect=[f"tcp/127.0.0.1:{port}"]))
    if not wait_connected(s, 15.0):
        out.put(("flood", {"error": "no session"}))
        return
    names = [f"x{i}" for i in range(ids)]
    payloads = [_segment_bytes(n, payload_mib, kind, run) for n in names]
    pubs = [declare_publisher(s, traj_key(run, "uav", n)) for n in names]  # BLOCK + RELIABLE
    time.sleep(1.0)
    out.put(("ready", len(payloads[0])))
    total = ids * per_id
    for rnd in range(rounds):  # the first at full speed (memory), the others spread over spread_s
        gap = spread_s / total if spread_s > 0 and rnd > 0 else 0.0
        go.get()
        t0 = time.monotonic()
        sent = nbytes = 0
        for r in range(per_id):
            for i in range(ids):
                pubs[i].put(payloads[i])
                sent += 1
                nbytes += len(payloads[i])
                if gap:
                    lag = t0 + sent * gap - time.monotonic()
                    if lag > 0:
                        time.sleep(lag)
        out.put(("flood", {"sent": sent, "bytes": nbytes, "seconds": round(time.monotonic() - t0, 2)}))
    time.sleep(1.0)
    s.close()


def flood_once(port: int, run: str, ids: int = 600, per_id: int = 4, payload_mib: float = 1.0,
               timeout_s: float = 300.0) -> dict:
    """Put ``per_id`` payloads of ``payload_mib`` MiB under each of ``ids`` unknown actor ids at
    the learner listening on ``port`` for run ``run``, from a spawned process; what was sent."""
    ctx = mp.get_context("spawn")
    go, out = ctx.Queue(), ctx.Queue()
    p = ctx.Process(target=_flooder, args=(port, ids, per_id, payload_mib, "segment", 0.0, 1, go, out, run),
                    daemon=True)
    p.start()
    try:
        tag, v = out.get(timeout=timeout_s)
        if tag != "ready":
            return {"error": str(v)}
        go.put(1)
        tag, v = out.get(timeout=timeout_s)
        return v
    finally:
        p.join(10)
        if p.is_alive():
            p.terminate()


def _actor(port: int, envs: int) -> None:
    from actors.actor import ActorOptions, actor_main
    actor_main(ActorOptions(actor_id="a-0", run_id=RUN, connect=[f"tcp/127.0.0.1:{port}"], envs=envs))


def _rss_mb(pid: int) -> float:
    import psutil
    return psutil.Process(pid).memory_info().rss / 1e6


def _wait(q, tag: str, timeout: float):
    end = time.monotonic() + timeout
    while True:
        item = q.get(timeout=max(0.1, end - time.monotonic()))
        if item[0] == tag:
            return item[1:]


def _sample(pid: int, seconds: float, every: float = 0.1) -> list[float]:
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out.append(_rss_mb(pid))
        time.sleep(every)
    return out


def _tree() -> dict:
    import learner
    root = Path(learner.__file__).resolve().parents[1]
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=10).stdout.strip()
        dirty = bool(subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--", "learner", "minesar",
                                     "actors"], capture_output=True, text=True, timeout=10).stdout.strip())
    except OSError:
        rev, dirty = "?", False
    return {"tree": str(root), "commit": rev + ("+dirty" if dirty else "")}


def _metrics(run_dir: Path) -> list[dict]:
    f = run_dir / "metrics.jsonl"
    if not f.exists():
        return []
    return [json.loads(x) for x in f.read_text().splitlines() if x.strip()]


def _window(lines: list[dict], t_from: float, t_to: float) -> dict:
    """Env steps accepted per second and updates between two times (seconds since the learner's t0)."""
    inside = [x for x in lines if t_from <= x["wall_s"] <= t_to]
    before = [x for x in lines if x["wall_s"] < t_from]
    if not inside:
        return {"updates": 0, "env_steps_per_s": 0.0}
    start = before[-1] if before else inside[0]
    steps = inside[-1]["env_steps"] - start["env_steps"]
    span = inside[-1]["wall_s"] - start["wall_s"]
    return {"updates": len(inside), "env_steps_per_s": round(steps / span, 1) if span > 0 else 0.0}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ids", type=int, default=600, help="unknown actor ids (default 600)")
    p.add_argument("--per-id", type=int, default=4, help="payloads per id (default 4)")
    p.add_argument("--payload-mib", type=float, default=1.0, help="MiB per payload (default 1)")
    p.add_argument("--payload", choices=("segment", "zeros"), default="segment",
                   help="valid trajectory messages (default) or zero bytes")
    p.add_argument("--after-s", type=float, default=14.0,
                   help="seconds sampled after the flood (default 14: past the 10 s grace)")
    p.add_argument("--actor-seconds", type=float, default=0.0,
                   help="also measure a real actor's throughput: S s without flood, then S s with it (0: skip)")
    p.add_argument("--actor-envs", type=int, default=4)
    p.add_argument("--windows", type=int, default=2, help="pairs of windows without / with flood (default 2)")
    p.add_argument("--label", default="", help="name of this run in the JSON (e.g. before, after)")
    p.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    p.add_argument("--note", default="", help="what the tree under test is, when it is not a git checkout")
    args = p.parse_args(argv)
    if args.ids < 1 or args.per_id < 1 or args.payload_mib <= 0:
        p.error("--ids, --per-id and --payload-mib must be positive")
    ctx = mp.get_context("spawn")
    result: dict = {"label": args.label, **_tree(), "note": args.note, "ids": args.ids, "per_id": args.per_id,
                    "payload_mib": args.payload_mib, "payload": args.payload}
    with tempfile.TemporaryDirectory(prefix="flood-") as tmp:
        run_dir = Path(tmp) / "run"
        port = _free_port()
        q = ctx.Queue()
        life = 60.0 + args.after_s + ((2 * args.windows + 1) * args.actor_seconds + 30 if args.actor_seconds else 0)
        lrn = ctx.Process(target=_learner, args=(port, str(run_dir), life, q), daemon=True)
        lrn.start()
        t0, pid = _wait(q, "t0", 120)
        time.sleep(2.0)
        procs = [lrn]
        try:
            go = ctx.Queue()
            rounds = 1 + (args.windows if args.actor_seconds else 0)
            fl = ctx.Process(target=_flooder, args=(port, args.ids, args.per_id, args.payload_mib, args.payload,
                                                    args.actor_seconds, rounds, go, q), daemon=True)
            fl.start()
            procs.append(fl)
            (payload_bytes,) = _wait(q, "ready", 300)
            result["payload_bytes"] = payload_bytes
            # memory: one flood at full speed into a learner with no actor
            base = _sample(pid, 2.0)
            offered = args.ids * args.per_id * payload_bytes
            print(f"flooding {offered / 1e9:.2f} GB under {args.ids} unknown ids", flush=True)
            go.put(1)
            during: list[float] = []
            flood = None
            while flood is None:
                during.append(_rss_mb(pid))
                try:
                    item = q.get(timeout=0.1)
                    if item[0] == "flood":
                        flood = item[1]
                except Exception:  # queue.Empty
                    pass
            after = _sample(pid, args.after_s)
            result.update({
                "offered_gb": round(offered / 1e9, 3), "flood": flood,
                "rss_base_mb": round(min(base), 1), "rss_peak_mb": round(max(during + after), 1),
                "rss_end_mb": round(after[-1], 1),
                "growth_peak_mb": round(max(during + after) - min(base), 1),
                "growth_end_mb": round(after[-1] - min(base), 1),
            })
            if args.actor_seconds:
                # throughput: a real actor; windows alternate without / with the flood spread over the window
                act = ctx.Process(target=_actor, args=(port, args.actor_envs), daemon=True)
                act.start()
                procs.append(act)
                print(f"actor started; warm-up {args.actor_seconds:.0f} s", flush=True)
                time.sleep(args.actor_seconds)
                windows = []
                for w in range(2 * args.windows):
                    flooded = w % 2 == 1
                    print(f"window {w + 1}/{2 * args.windows} {'with' if flooded else 'without'} flood", flush=True)
                    if flooded:
                        go.put(1)
                    a = time.monotonic() - t0
                    rss = _sample(pid, args.actor_seconds, 0.5)
                    if flooded:
                        _wait(q, "flood", 120)
                    windows.append({"flood": flooded, "from_s": a, "to_s": time.monotonic() - t0,
                                    "rss_max_mb": round(max(rss), 1)})
                lines = _metrics(run_dir)
                for wd in windows:
                    wd.update(_window(lines, wd["from_s"], wd["to_s"]))
                quiet = [wd["env_steps_per_s"] for wd in windows if not wd["flood"]]
                loud = [wd["env_steps_per_s"] for wd in windows if wd["flood"]]
                result["throughput"] = {
                    "seconds": args.actor_seconds, "envs": args.actor_envs, "windows": windows,
                    "without_flood_env_steps_per_s": round(sum(quiet) / len(quiet), 1),
                    "with_flood_env_steps_per_s": round(sum(loud) / len(loud), 1),
                }
                t = result["throughput"]
                if t["without_flood_env_steps_per_s"]:
                    t["ratio"] = round(t["with_flood_env_steps_per_s"] / t["without_flood_env_steps_per_s"], 3)
            for pr in procs[1:]:
                if pr.is_alive():
                    pr.terminate()
                pr.join(timeout=20)
            lrn.terminate()  # SIGTERM: the learner stops cleanly and reports its counters
            done = _wait(q, "done", 120)[0]
            result.update(done)
        finally:
            for pr in procs:
                if pr.is_alive():
                    pr.kill()
    print(json.dumps(result, indent=1))
    print(f"\n{args.label or 'run'}: {result['offered_gb']:.2f} GB offered under {args.ids} ids: learner RSS "
          f"{result['rss_base_mb']:.0f} -> peak {result['rss_peak_mb']:.0f} MB (+{result['growth_peak_mb']:.0f}), "
          f"{result['rss_end_mb']:.0f} MB {args.after_s:.0f} s after (+{result['growth_end_mb']:.0f}); "
          f"{result['warning_lines']} warning lines; drops {result['dropped_by_reason']}")
    if "throughput" in result:
        t = result["throughput"]
        print(f"actor throughput (env steps accepted by the learner, mean of {args.windows} windows each): "
              f"{t['without_flood_env_steps_per_s']}/s without flood, {t['with_flood_env_steps_per_s']}/s with "
              f"(x{t.get('ratio', float('nan'))}); per window: "
              + ", ".join(f"{'F' if w['flood'] else 'Q'} {w['env_steps_per_s']}" for w in t["windows"]))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
