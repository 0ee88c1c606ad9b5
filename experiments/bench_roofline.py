"""What one core can do for the PPO2-ICM update: its FLOPs against this core's matmul peak.

Issue 8 asks for >= 25,000 samples/s through the update on one core and >= 10,000 env
steps/s end to end on two. This measures, in one run, whether the arithmetic allows it:

1. the floating-point operations of one whole update per agent (``AgentTrainer.update`` on
   one buffer of real stage-2 segments), counted by ``torch.utils.flop_counter.FlopCounterMode``
   (matmuls and their backward: the work that cannot be skipped without changing the
   algorithm), per sample;
2. this core's single-thread float32 matmul rate on the update's own shapes (minibatch 512
   x hidden 256), its practical peak;
3. the update's measured time on one thread, as samples/s and as a share of that peak;
4. the bound these give: samples/s at 100 % of the peak, and, with the collector's CPU
   per env step (``Collector.collect`` with inference, stage 1, one thread), the most env
   steps/s two cores can reach when one does nothing but updates and the other nothing but
   collection, perfectly overlapped, and when the same work is spread evenly over both.

    .venv/bin/python -m experiments.bench_roofline [--config configs/paper.yaml] [--repeats 3]
        [--out docs/results/bench/bench_roofline.txt]

All figures are ratios of work measured here; load from other processes scales the times
alike (CPU time of this process is the clock).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

from experiments.bench_learner import collect_batches
from experiments.report_out import emit_report
from learner.config import load_config
from learner.ppo import AgentTrainer
from minesar.collector import Collector
from minesar.sim.spec import AGENTS


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CLOCK = time.process_time


def matmul_peak(m: int, k: int, n: int, seconds: float = 1.0) -> float:
    """FLOP/s of ``[m,k] @ [k,n]`` in float32 on this thread, best of three windows."""
    a, b = torch.randn(m, k), torch.randn(k, n)
    for _ in range(5):
        a @ b
    best = 0.0
    for _ in range(3):
        t, r = CLOCK(), 0
        while CLOCK() - t < seconds / 3:
            a @ b
            r += 1
        best = max(best, 2.0 * m * k * n * r / (CLOCK() - t))
    return best


def update_flops(trainer: AgentTrainer, segs) -> float:
    with FlopCounterMode(display=False) as fc:
        trainer.update(segs, 0)
    return float(fc.get_total_flops())


def collector_us_per_step(layout: str, envs: int, steps: int, cfg) -> float:
    trainers = {a: AgentTrainer(a, cfg.agents[a], cfg) for a in AGENTS}
    col = Collector(layout, num_envs=envs, stage=1, seed=7)
    col.set_weights({a: t.policy_state(stage=1) for a, t in trainers.items()}, version=0, stage=1)
    col.collect(64)
    t0, s0 = CLOCK(), col.env_steps
    while col.env_steps - s0 < steps:
        col.collect(64)
    return (CLOCK() - t0) / (col.env_steps - s0) * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(Path(ROOT) / "configs" / "paper.yaml"))
    ap.add_argument("--layout", default="original")
    ap.add_argument("--repeats", type=int, default=3, help="timed updates per agent (after one warm-up)")
    ap.add_argument("--collector-steps", type=int, default=8192, help="env steps timed in the collector")
    ap.add_argument("--out", default=None, help="also write the report here")
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.collector_steps < 64:
        ap.error("--repeats must be >= 1 and --collector-steps >= 64")
    torch.set_num_threads(1)
    cfg = load_config(args.config)
    t_all = time.perf_counter()
    lines = [f"bench_roofline: config {Path(args.config).name}, one torch thread, clock = CPU time of this process"]
    batch = cfg.agents["uav"].batch_size
    hidden = cfg.agents["uav"].hidden_units
    peak = matmul_peak(batch, hidden, hidden)
    lines.append(f"matmul peak, float32 [{batch}x{hidden}] @ [{hidden}x{hidden}]: {peak / 1e9:.1f} GFLOP/s on one core")
    batches = collect_batches(cfg, args.layout, 16, 0)
    rates = {}
    for a in AGENTS:
        segs = batches[a]
        n = sum(len(s) for s in segs)
        ac = cfg.agents[a]
        icm = AgentTrainer(a, dataclasses.replace(ac, curiosity_enabled=True), cfg)
        plain = AgentTrainer(a, dataclasses.replace(ac, curiosity_enabled=False), cfg)
        f_icm, f_plain = update_flops(icm, segs), update_flops(plain, segs)
        icm.update(segs, 0)  # warm-up
        times = []
        for _ in range(args.repeats):
            t = CLOCK()
            icm.update(segs, 0)
            times.append(CLOCK() - t)
        dt = sorted(times)[len(times) // 2]
        sps = n / dt
        rates[a] = (sps, f_icm / n)
        lines.append(
            f"update {a}: {f_icm / n / 1e6:.2f} MFLOP per sample with the ICM ({f_plain / n / 1e6:.2f} without: the ICM is "
            f"{1 - f_plain / f_icm:.0%} of the work); measured {sps:,.0f} samples/s = {f_icm / dt / 1e9:.1f} GFLOP/s = "
            f"{f_icm / dt / peak:.0%} of the matmul peak; at 100 % of it: {peak / (f_icm / n):,.0f} samples/s "
            f"(goal 25,000: x{25_000 / (peak / (f_icm / n)):.2f} of what the peak allows)")
    us = collector_us_per_step(args.layout, 16, args.collector_steps, cfg)
    sps_uav, flop_uav = rates["uav"]
    learner_us = 1e6 / sps_uav
    bound = 1e6 / max(us, learner_us)
    bound_peak = 1e6 / max(us, flop_uav / peak * 1e6)
    lines.append(f"collector, stage 1, 16 envs: {us:.0f} us of CPU per env step (env + inference + bookkeeping)")
    lines.append(f"stage 1 on two cores, one updating, one collecting, perfectly overlapped: at most {bound:,.0f} env steps/s "
                 f"with the update as measured, {bound_peak:,.0f} with the update at 100 % of the matmul peak "
                 f"(goal 10,000: x{10_000 / bound_peak:.2f} of that)")
    lines.append(f"the same work spread evenly over both cores (each collecting and updating in turn, no overhead): "
                 f"at most {2e6 / (us + learner_us):,.0f} env steps/s as measured, "
                 f"{2e6 / (us + flop_uav / peak * 1e6):,.0f} at 100 % of the matmul peak")
    lines.append(f"total {time.perf_counter() - t_all:.0f} s; load avg {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    return emit_report(lines, args.out)


if __name__ == "__main__":
    sys.exit(main())
