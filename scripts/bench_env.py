#!/usr/bin/env python
"""Env speed against the raw pymunk work one step needs, measured in one run.

Prints two-agent (stage 2) env steps/s with the MAVLink path on, the rate of the
pymunk floor (the same number of segment queries per step as the env made, plus one
space step), their ratio (goal >= 0.5), the rate with the MAVLink bytes bypassed,
and resident memory per env.

    .venv/bin/python scripts/bench_env.py [--steps 20000] [--layout original]
"""
from __future__ import annotations

import argparse
import gc
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from minesar.sim import make_env  # noqa: E402


def env_rate(layout: str, steps: int, mavlink: bool, seed: int = 0) -> tuple[float, float]:
    env = make_env(layout, stage=2, seed=seed, mavlink=mavlink)
    rng = np.random.default_rng(seed)
    uav_acts = rng.uniform(-0.25, 0.25, (steps, 4))
    uav_acts[:, 3] += 0.05
    ugv_acts = rng.integers(0, 8, steps)
    env.reset(seed=seed)
    q0 = env.world.counters.segment_queries
    t = time.perf_counter()
    for i in range(steps):
        if not env.agents:
            env.reset()
        acts = {}
        if "uav" in env.agents:
            acts["uav"] = uav_acts[i]
        if "ugv" in env.agents:
            acts["ugv"] = int(ugv_acts[i])
        env.step(acts)
    dt = time.perf_counter() - t
    return steps / dt, (env.world.counters.segment_queries - q0) / steps


def floor_rate(layout: str, steps: int, queries_per_step: float, seed: int = 0) -> float:
    """The raw pymunk work: segment_query_first calls of sensor length from the vehicles' region + one step."""
    env = make_env(layout, stage=2, seed=seed)
    env.reset(seed=seed)
    space = env.world.space
    flt = env.world._f_solid
    rng = np.random.default_rng(seed)
    q = int(round(queries_per_step))
    n = steps * q
    xs = rng.uniform(2.0, env.layout.tunnel_length, n)
    ys = rng.uniform(-env.layout.tunnel_width / 3, env.layout.tunnel_width / 3, n)
    th = rng.uniform(-math.pi, math.pi, n)
    ex, ey = xs + 10.0 * np.cos(th), ys + 10.0 * np.sin(th)
    starts = list(zip(xs.tolist(), ys.tolist()))
    ends = list(zip(ex.tolist(), ey.tolist()))
    sq = space.segment_query_first
    dt_step = env.dt
    t = time.perf_counter()
    k = 0
    for _ in range(steps):
        for _ in range(q):
            sq(starts[k], ends[k], 0.0, flt)
            k += 1
        space.step(dt_step)
    return steps / (time.perf_counter() - t)


def rss_per_env(layout: str, n: int = 20) -> float:
    import psutil
    proc = psutil.Process()
    gc.collect()
    before = proc.memory_info().rss
    envs = [make_env(layout, stage=2, seed=i) for i in range(n)]
    for e in envs:
        e.reset()
    gc.collect()
    after = proc.memory_info().rss
    return (after - before) / n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--layout", default="original")
    args = ap.parse_args()
    env_sps, qps = env_rate(args.layout, args.steps, mavlink=True)
    floor_sps = floor_rate(args.layout, args.steps, qps)
    raw_sps, _ = env_rate(args.layout, args.steps, mavlink=False)
    mem = rss_per_env(args.layout)
    print(f"layout={args.layout} steps={args.steps} (stage 2, both agents acting)")
    print(f"env steps/s (MAVLink on)        {env_sps:10.0f}")
    print(f"env steps/s (MAVLink bypassed)  {raw_sps:10.0f}   MAVLink cost {1e6 / env_sps - 1e6 / raw_sps:6.1f} us/step")
    print(f"pymunk floor steps/s            {floor_sps:10.0f}   ({qps:.1f} segment queries + 1 space step per env step)")
    print(f"ratio env/floor                 {env_sps / floor_sps:10.2f}   (goal >= 0.50)")
    print(f"resident memory per env         {mem / 1024:10.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
