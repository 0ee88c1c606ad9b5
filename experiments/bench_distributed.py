"""Distributed samples/s against the in-process driver, and the wire's cost, in one run.

1. Samples per second reaching the learner (the real training loop, updates included):
   the in-process driver (`python -m learner --local`, E envs in W worker processes)
   against the Zenoh service with 1 actor x E envs and 2 actors x E/2 envs.
2. One trajectory batch of the default size (time_horizon steps): msgpack round trip of
   its raw arrays, against encode_segment + decode_segment (validation), against the full
   path through Zenoh on loopback (publish, deliver, decode).

    .venv/bin/python -m experiments.bench_distributed [--envs 8] [--seconds 40] [--config configs/paper.yaml]
"""
from __future__ import annotations

import argparse
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from minesar.metrics import read_rows


ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rate_from_metrics(path: Path, skip_s: float) -> tuple[float, int]:
    """Samples ingested per second after the first ``skip_s`` seconds (start-up excluded)."""
    rows = read_rows(path, missing_ok=False)
    rows = [r for r in rows if r["wall_s"] >= skip_s]
    if len(rows) < 2:
        return float("nan"), 0
    samples = sum(r["samples_ingested"] for r in rows[1:])
    return samples / (rows[-1]["wall_s"] - rows[0]["wall_s"]), len(rows)


def run_local(tmp: Path, cfg: str, envs: int, workers: int, seconds: float) -> float:
    runs = tmp / "local"
    p = subprocess.Popen([PY, "-m", "learner", "--local", "--envs", str(envs), "--workers", str(workers),
                          "--config", cfg, "--run-id", "b", "--runs-dir", str(runs), "--quiet",
                          "--max-minutes", str(seconds / 60)], cwd=ROOT, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    p.wait(timeout=seconds + 120)
    r, _ = rate_from_metrics(runs / "b" / "metrics.jsonl", skip_s=seconds * 0.2)
    shutil.rmtree(runs, ignore_errors=True)
    return r


def run_distributed(tmp: Path, cfg: str, actors: int, envs_per_actor: int, seconds: float) -> float:
    runs = tmp / f"dist{actors}"
    ep = f"tcp/127.0.0.1:{free_port()}"
    lp = subprocess.Popen([PY, "-m", "learner", "--config", cfg, "--run-id", "b", "--runs-dir", str(runs),
                           "--listen", ep, "--quiet", "--max-minutes", str(seconds / 60)], cwd=ROOT,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ap = subprocess.Popen([PY, "-m", "actors", "--connect", ep, "--run-id", "b", "--num-actors", str(actors),
                           "--envs-per-actor", str(envs_per_actor), "--actor-prefix", "bench"], cwd=ROOT,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    lp.wait(timeout=seconds + 120)
    ap.send_signal(signal.SIGTERM)
    ap.wait(timeout=30)
    r, _ = rate_from_metrics(runs / "b" / "metrics.jsonl", skip_s=seconds * 0.2)
    shutil.rmtree(runs, ignore_errors=True)
    return r


def wire_costs(horizon: int, n: int = 400) -> dict[str, float]:
    import msgpack
    from minesar.segment import Segment
    from minesar.wire import decode_segment, encode_segment
    from minesar.wire.session import ZenohConfig, declare_publisher, open_session, wait_matching
    rng = np.random.default_rng(0)
    T = horizon
    seg = Segment("uav", rng.standard_normal((T, 34)).astype(np.float32), rng.uniform(-1, 1, (T, 4)).astype(np.float32),
                  rng.standard_normal(T).astype(np.float32), rng.standard_normal(T).astype(np.float32),
                  np.zeros(T, bool), np.zeros(T, bool), rng.standard_normal((T, 34)).astype(np.float32), 3, 1)
    raw = {k: getattr(seg, k).tobytes() for k in ("obs", "actions", "logp", "rewards", "terminated", "truncated", "next_obs")}
    t = time.perf_counter()
    for _ in range(n):
        msgpack.unpackb(msgpack.packb(raw, use_bin_type=True), raw=False)
    plain = (time.perf_counter() - t) / n
    t = time.perf_counter()
    for _ in range(n):
        decode_segment(encode_segment("b", "a", seg), "b")
    ours = (time.perf_counter() - t) / n
    data = encode_segment("b", "a", seg)
    port = free_port()
    s1 = open_session(ZenohConfig(listen=[f"tcp/127.0.0.1:{port}"]))
    s2 = open_session(ZenohConfig(connect=[f"tcp/127.0.0.1:{port}"]))
    got = []
    done = threading.Event()

    def cb(sample):
        decode_segment(sample.payload.to_bytes(), "b")
        got.append(1)
        if len(got) >= n:
            done.set()
    sub = s1.declare_subscriber("bench/traj", cb)
    pub = declare_publisher(s2, "bench/traj")
    wait_matching(pub, 10)
    time.sleep(0.3)
    t = time.perf_counter()
    for _ in range(n):
        pub.put(encode_segment("b", "a", seg))
    done.wait(60)
    zen = (time.perf_counter() - t) / max(1, len(got))
    sub.undeclare()
    s2.close()
    s1.close()
    return {"bytes": len(data), "plain_msgpack_s": plain, "encode_decode_s": ours, "zenoh_path_s": zen,
            "received": len(got), "sent": n}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--envs", type=int, default=8, help="total envs in every configuration")
    ap.add_argument("--seconds", type=float, default=40.0, help="wall time of each training measurement")
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper.yaml"))
    ap.add_argument("--skip-training", action="store_true", help="only the wire costs")
    args = ap.parse_args()
    from learner.config import load_config
    horizon = load_config(args.config).agents["uav"].time_horizon
    w = wire_costs(horizon)
    print(f"one trajectory batch: {horizon} steps, {w['bytes'] / 1024:.1f} KiB on the wire")
    print(f"  plain msgpack round trip of the raw arrays   {w['plain_msgpack_s'] * 1e6:8.1f} us")
    print(f"  encode_segment + decode_segment (validated)  {w['encode_decode_s'] * 1e6:8.1f} us   "
          f"x{w['encode_decode_s'] / w['plain_msgpack_s']:.1f} of plain msgpack")
    print(f"  encode + Zenoh loopback + decode (per batch) {w['zenoh_path_s'] * 1e6:8.1f} us   "
          f"x{w['zenoh_path_s'] / w['plain_msgpack_s']:.1f} of plain msgpack ({w['received']}/{w['sent']} delivered)")
    if args.skip_training:
        return 0
    e = args.envs
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        local = run_local(tmp, args.config, e, min(2, e), args.seconds)
        d1 = run_distributed(tmp, args.config, 1, e, args.seconds)
        d2 = run_distributed(tmp, args.config, 2, e // 2, args.seconds)
    print(f"samples/s reaching the learner ({e} envs in all, {args.seconds:.0f} s each, updates included):")
    print(f"  in-process driver, 2 workers   {local:8.0f}")
    print(f"  Zenoh, 1 actor x {e} envs       {d1:8.0f}   ratio {d1 / local:.2f} of in-process")
    print(f"  Zenoh, 2 actors x {e // 2} envs      {d2:8.0f}   ratio {d2 / local:.2f} of in-process (goal >= 0.9)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
