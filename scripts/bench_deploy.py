#!/usr/bin/env python3
"""The shipped policy flown end to end over UDP, next to the simulator on the same seeds.

    python scripts/bench_deploy.py --model models/mine-v1 --episodes 100 [--layouts original complex]
        [--speed 0 --lockstep | --speed 5] [--out docs/results/deploy.json]

For each layout: export the model (deploy.export), start ``python -m deploy.sitl`` and
``python -m deploy.fly`` as two processes talking MAVLink 2 over UDP on loopback, fly N seeded
episodes, and evaluate the same policy on the same seeds in-process (``minesar.eval``). Prints
both success rates with their Wilson 95 % CIs and the difference, the bridge's telemetry ->
setpoint latency (p50, p99) and ONNX inference time per call against the torch policy's.
"""
from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def free_ports(n: int) -> list[int]:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def fly(policy: Path, layout: str, episodes: int, seed: int, speed: float, lockstep: bool, tmp: Path) -> tuple[dict, dict, float]:
    pu, pg = free_ports(2)
    sitl_json, fly_json = tmp / f"sitl-{layout}.json", tmp / f"fly-{layout}.json"
    sitl_cmd = [sys.executable, "-m", "deploy.sitl", "--layout", layout, "--seed", str(seed), "--episodes", str(episodes),
                "--uav", f"udpout:127.0.0.1:{pu}", "--ugv", f"udpout:127.0.0.1:{pg}", "--speed", str(speed),
                "--json", str(sitl_json), "--quiet"] + (["--lockstep"] if lockstep else [])
    fly_cmd = [sys.executable, "-m", "deploy.fly", "--policy", str(policy), "--uav", f"udpin:127.0.0.1:{pu}",
               "--ugv", f"udpin:127.0.0.1:{pg}", "--episodes", str(episodes), "--json", str(fly_json)]
    t = time.perf_counter()
    sitl = subprocess.Popen(sitl_cmd, cwd=ROOT, stdout=subprocess.DEVNULL)
    try:
        f = subprocess.run(fly_cmd, cwd=ROOT, capture_output=True, text=True, timeout=3600)
        if f.returncode != 0:
            raise SystemExit(f"deploy.fly failed ({f.returncode}): {f.stderr[-2000:]}")
        sitl.wait(60)
    finally:
        if sitl.poll() is None:
            sitl.kill()
    return json.loads(sitl_json.read_text()), json.loads(fly_json.read_text()), time.perf_counter() - t


def inference_times(model: Path, policy_dir: Path, n: int = 2000) -> dict:
    """Per-call time of one observation: onnxruntime (as the bridge runs it) against torch."""
    import torch
    torch.set_num_threads(1)
    from deploy.runtime import OnnxPolicy
    from minesar.eval import load_agents
    from minesar.sim.spec import OBS_DIM
    pols, _ = load_agents(model)
    out = {}
    for agent, pol in pols.items():
        onnx = OnnxPolicy(policy_dir / f"{agent}.onnx", agent)
        x = np.random.default_rng(0).normal(size=(n, OBS_DIM[agent])).astype(np.float32)
        ts_torch, ts_onnx = [], []
        for i in range(n):  # interleaved, so load changes hit both alike
            t = time.perf_counter()
            pol.act(x[i], deterministic=True)
            ts_torch.append(time.perf_counter() - t)
            t = time.perf_counter()
            onnx.act(x[i])
            ts_onnx.append(time.perf_counter() - t)
        out[agent] = {"torch_us_p50": float(np.percentile(ts_torch, 50) * 1e6),
                      "onnx_us_p50": float(np.percentile(ts_onnx, 50) * 1e6),
                      "torch_us_p99": float(np.percentile(ts_torch, 99) * 1e6),
                      "onnx_us_p99": float(np.percentile(ts_onnx, 99) * 1e6)}
        out[agent]["speedup_p50"] = out[agent]["torch_us_p50"] / out[agent]["onnx_us_p50"]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="models/mine-v1")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--layouts", nargs="+", default=["original", "complex"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--speed", type=float, default=0.0, help="SITL speed (0 = unlimited, needs --lockstep)")
    ap.add_argument("--no-lockstep", action="store_true", help="free-running SITL (needs --speed > 0)")
    ap.add_argument("--out", default=None, help="write all figures as JSON")
    args = ap.parse_args()
    from deploy.export import export
    from minesar.eval import evaluate
    model = (ROOT / args.model).resolve()
    lockstep = not args.no_lockstep
    report: dict = {"model": args.model, "episodes": args.episodes, "seed": args.seed, "speed": args.speed,
                    "lockstep": lockstep, "layouts": {}}
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        policy = tmp / "policy"
        export(model, policy, parity_observations=2000)
        report["inference"] = inference_times(model, policy)
        for layout in args.layouts:
            sitl, flown, wall = fly(policy, layout, args.episodes, args.seed, args.speed, lockstep, tmp)
            sim = evaluate(model, layout, episodes=args.episodes, workers=1, seed=args.seed)
            lat = flown["latency_telemetry_to_setpoint"]
            report["layouts"][layout] = {
                "fly": {"success_rate": flown["success_rate"], "ci95": flown["ci95"], "episodes": flown["episodes"],
                        "wall_s": wall, "latency": lat, "refused": sitl["refused"],
                        "lockstep_timeouts": sitl["lockstep_timeouts"]},
                "eval": {"success_rate": sim["success_rate"], "ci95": sim["ci95"], "episodes": sim["episodes"]},
                "difference_points": 100 * (flown["success_rate"] - sim["success_rate"]),
            }
    print(f"model {args.model}, {args.episodes} episodes per layout from seed {args.seed}, "
          f"SITL {'lockstep ' if lockstep else ''}speed {args.speed:g}")
    print(f"{'layout':10s} {'deploy.fly over UDP':>26s} {'minesar.eval':>26s} {'diff':>7s}  latency p50/p99 (ms)")
    for layout, r in report["layouts"].items():
        f, e = r["fly"], r["eval"]
        lat = f["latency"]["uav"]
        print(f"{layout:10s} {f['success_rate']:7.1%} ({f['ci95'][0]:.1%}-{f['ci95'][1]:.1%}) "
              f"{e['success_rate']:9.1%} ({e['ci95'][0]:.1%}-{e['ci95'][1]:.1%}) {r['difference_points']:+6.1f}  "
              f"{lat['p50_ms']:.3f} / {lat['p99_ms']:.3f}")
    for agent, t in report["inference"].items():
        print(f"inference {agent}: onnxruntime {t['onnx_us_p50']:.0f} us p50 ({t['onnx_us_p99']:.0f} p99) vs torch "
              f"{t['torch_us_p50']:.0f} us p50 ({t['torch_us_p99']:.0f} p99): x{t['speedup_p50']:.2f}")
    if args.out:
        Path(args.out).write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
