"""Env speed against the raw pymunk work one step needs, measured in one run.

Prints two-agent (stage 2) env steps/s with the MAVLink path on, with the world's fast
queries (the default) and with its reference path (``MineWorld(fast=False)``: pymunk's
public API, separate wall and rock queries), interleaved in one run; the pymunk floor
with only the queries the paper's sensors and contact checks need (one per beam: 9
forward + 7 down + 19 UGV, plus one swept body query per vehicle = 37, plus one space
step) and with as many queries as the env made; the ratios (goal >= 0.8 of the
needed-queries floor); the rate with the MAVLink bytes bypassed; memory per env.

    .venv/bin/python -m experiments.bench_env [--steps 20000] [--layout original]
"""
from __future__ import annotations

import argparse
import gc
import math
import os
import sys
import time

import numpy as np

from minesar.sim import make_env


# The clock of every timed loop: this process's CPU time by default (single-threaded work:
# time spent waiting for a core on a shared, loaded machine is not counted), or wall time.
CLOCK = time.process_time


def env_rate(layout: str, steps: int, mavlink: bool, seed: int = 0, fast: bool = True) -> tuple[float, float]:
    from minesar.sim.world import MineWorld
    env = make_env(layout, stage=2, seed=seed, mavlink=mavlink)
    if not fast:
        env.world = MineWorld(env.layout, fast=False)
    rng = np.random.default_rng(seed)
    uav_acts = rng.uniform(-0.25, 0.25, (steps, 4))
    uav_acts[:, 3] += 0.05
    ugv_acts = rng.integers(0, 8, steps)
    env.reset(seed=seed)
    q0 = env.world.counters.segment_queries
    t = CLOCK()
    for i in range(steps):
        if not env.agents:
            env.reset()
        acts = {}
        if "uav" in env.agents:
            acts["uav"] = uav_acts[i]
        if "ugv" in env.agents:
            acts["ugv"] = int(ugv_acts[i])
        env.step(acts)
    dt = CLOCK() - t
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
    t = CLOCK()
    k = 0
    for _ in range(steps):
        for _ in range(q):
            sq(starts[k], ends[k], 0.0, flt)
            k += 1
        space.step(dt_step)
    return steps / (CLOCK() - t)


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


def needed_queries() -> int:
    """Segment queries the paper's sensors and contact checks need per two-agent step."""
    from minesar.sim.spec import UAV_DOWN_BEAM_ANGLES_DEG, UAV_FORWARD_BEAM_ANGLES_DEG, UGV_BEAM_ANGLES_DEG
    return len(UAV_FORWARD_BEAM_ANGLES_DEG) + len(UAV_DOWN_BEAM_ANGLES_DEG) + len(UGV_BEAM_ANGLES_DEG) + 2


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--layout", default="original")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of each measurement (default: %(default)s)")
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                    help="time loops by this process's CPU time (default; robust to other load) or wall time")
    args = ap.parse_args()
    global CLOCK
    CLOCK = time.process_time if args.clock == "cpu" else time.perf_counter
    n = max(1, args.steps // args.rounds)
    rates: dict[str, list[float]] = {k: [] for k in ("fast", "ref", "raw", "floor_need", "floor_env")}
    qps = {"fast": 0.0, "ref": 0.0}
    need = needed_queries()
    for r in range(args.rounds):  # interleaved: load from other processes hits every variant alike
        sps, qps["fast"] = env_rate(args.layout, n, mavlink=True, seed=r)
        rates["fast"].append(sps)
        sps, qps["ref"] = env_rate(args.layout, n, mavlink=True, seed=r, fast=False)
        rates["ref"].append(sps)
        rates["raw"].append(env_rate(args.layout, n, mavlink=False, seed=r)[0])
        rates["floor_need"].append(floor_rate(args.layout, n, need, seed=r))
        rates["floor_env"].append(floor_rate(args.layout, n, qps["ref"], seed=r))
    m = {k: float(np.median(v)) for k, v in rates.items()}
    mem = rss_per_env(args.layout)
    print(f"layout={args.layout} steps={n} x {args.rounds} rounds (stage 2, both agents acting), "
          f"{args.clock} clock, {os.cpu_count()} cpus, load avg {', '.join(f'{x:.1f}' for x in os.getloadavg())}; medians")
    print(f"env steps/s (MAVLink on, fast world)       {m['fast']:10.0f}   ({qps['fast']:.1f} segment queries/step)")
    print(f"env steps/s (MAVLink on, reference world)  {m['ref']:10.0f}   ({qps['ref']:.1f} segment queries/step)   "
          f"fast/reference x{m['fast'] / m['ref']:.2f}")
    print(f"env steps/s (MAVLink bypassed, fast)       {m['raw']:10.0f}   MAVLink cost {1e6 / m['fast'] - 1e6 / m['raw']:6.1f} us/step")
    print(f"pymunk floor, needed queries               {m['floor_need']:10.0f}   ({need} segment queries + 1 space step)")
    print(f"pymunk floor, the reference env's queries  {m['floor_env']:10.0f}   ({qps['ref']:.1f} segment queries + 1 space step)")
    print(f"ratio env/floor (needed queries)           {m['fast'] / m['floor_need']:10.2f}   (goal >= 0.80); "
          f"reference world {m['ref'] / m['floor_need']:.2f}")
    print(f"ratio env/floor (env's own query count)    {m['fast'] / m['floor_env']:10.2f}   (the old measure; "
          f"reference world {m['ref'] / m['floor_env']:.2f})")
    print(f"resident memory per env                    {mem / 1024:10.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
