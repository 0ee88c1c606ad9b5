"""The classical baseline on many seeded episodes: success rate of the scripted UAV pilot
and UGV follower (UGV within theta_1 of the victim, no collision), per layout.

    .venv/bin/python -m experiments.eval_scripted [--episodes 200] [--layouts original complex] [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from minesar.eval import wilson_interval as wilson
from minesar.sim import make_env
from minesar.sim.pilots import run_scripted_episode


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--layouts", nargs="+", default=["original", "complex"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    out = {}
    for name in args.layouts:
        env = make_env(name, stage=2)
        t = time.perf_counter()
        ok = coll = timeout = 0
        times = []
        for i in range(args.episodes):
            res = run_scripted_episode(env, seed=args.seed + i)
            ok += res["success"] and not res["collided"]
            coll += res["collided"]
            timeout += env.outcome["ugv"]["timeout"]
            times.append(res["steps"] * env.dt)
        lo, hi = wilson(ok, args.episodes)
        out[name] = {"success_rate": ok / args.episodes, "ci95": [lo, hi], "collision_rate": coll / args.episodes,
                     "timeout_rate": timeout / args.episodes, "mean_episode_s": sum(times) / len(times),
                     "episodes": args.episodes}
        print(f"{name:10s} success {ok}/{args.episodes} = {ok / args.episodes:.1%} (95% CI {lo:.1%}..{hi:.1%}) "
              f"collisions {coll} timeouts {timeout} mean episode {sum(times) / len(times):.1f}s "
              f"[{time.perf_counter() - t:.0f}s wall]")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
