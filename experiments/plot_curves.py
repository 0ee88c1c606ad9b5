"""Reward curves from metrics.jsonl files (the paper's Fig. 4: with vs without ICM).

    .venv/bin/python -m experiments.plot_curves --run runs/icm:"PPO2-ICM" --run runs/noicm:"PPO2" \
        --out docs/results/stage1/stage1_curves.png [--agent uav] [--smooth 10]

Each --run is RUN_DIR[:LABEL]; the x axis is env steps, the y axis the mean return of the
episodes finished since the previous update (smoothed over --smooth updates), with the
arrival rate in a second panel.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from minesar.metrics import read_rows


def load(run: Path, agent: str) -> dict[str, np.ndarray]:
    rows = read_rows(run, missing_ok=False)
    keep = [r for r in rows if r.get(f"{agent}/episodes")]
    return {
        "steps": np.array([r["env_steps"] for r in keep], float),
        "wall": np.array([r["wall_s"] for r in keep], float),
        "ret": np.array([r[f"{agent}/mean_return"] for r in keep], float),
        "arr": np.array([r[f"{agent}/arrival_rate"] for r in keep], float),
        "stage2": next(((r["env_steps"], r["wall_s"]) for r in rows if r.get("stage") == 2), None),
    }


def smooth(y: np.ndarray, k: int) -> np.ndarray:
    if k <= 1 or len(y) < 2:
        return y
    out = np.empty_like(y)
    for i in range(len(y)):
        out[i] = np.nanmean(y[max(0, i - k + 1): i + 1])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", action="append", required=True, help="RUN_DIR[:LABEL] (repeatable)")
    ap.add_argument("--out", required=True)
    ap.add_argument("--agent", default="uav", choices=("uav", "ugv"))
    ap.add_argument("--smooth", type=int, default=10)
    ap.add_argument("--x", default="steps", choices=("steps", "wall"), help="x axis: env steps or wall seconds")
    args = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    colors = ["#e377c2", "black", "tab:blue", "tab:green"]  # the paper: pink with ICM, black without
    marked = False
    for i, spec in enumerate(args.run):
        path, _, label = spec.partition(":")
        d = load(Path(path), args.agent)
        x = d["steps"] if args.x == "steps" else d["wall"] / 60.0
        a1.plot(x, smooth(d["ret"], args.smooth), color=colors[i % len(colors)], label=label or path)
        a2.plot(x, smooth(d["arr"], args.smooth), color=colors[i % len(colors)], label=label or path)
        if d["stage2"] is not None:  # Algorithm 1 promoted the run: mark where stage 2 began
            sx = d["stage2"][0] if args.x == "steps" else d["stage2"][1] / 60.0
            for ax in (a1, a2):
                ax.axvline(sx, color=colors[i % len(colors)], linestyle=":", linewidth=1.0)
            marked = True
    if marked:
        a1.set_title("dotted: stage 2 begins (Algorithm 1)", fontsize=9)
    a1.set_ylabel(f"{args.agent.upper()} mean episode return")
    a1.legend()
    a1.grid(alpha=0.3)
    a2.set_ylabel("arrival rate (training episodes)")
    a2.set_xlabel("env steps" if args.x == "steps" else "wall clock (min)")
    a2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
