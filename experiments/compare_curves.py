"""Old against new learning curves (several seeds each) on one plot, with the figures that say
whether they differ beyond seed noise.

    .venv/bin/python -m experiments.compare_curves \
        --old docs/results/stage1/paper-icm.metrics.jsonl --old runs/old-s1 \
        --new runs/new-s0 --new runs/new-s1 --out docs/results/speed/speed_curves.png [--agent uav] [--smooth 10]

Each --old / --new is a run folder or a metrics.jsonl (repeatable: one per seed). The plot
has the mean episode return and the training arrival rate against env steps (the x axis
on which an unchanged algorithm must give the same curve however fast it runs), a thin
line per seed and a thick line for the group mean. Printed per run and per group: env
steps until the smoothed arrival rate first reaches 80 %, and the mean return and arrival
rate over the last 25 % of the env steps every run covers; the verdict compares the new
group's mean with the spread of the old seeds.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from experiments.plot_curves import load, smooth


def steps_to(d: dict[str, np.ndarray], k: int, level: float = 0.8) -> float:
    arr = smooth(d["arr"], k)
    hit = np.nonzero(arr >= level)[0]
    return float(d["steps"][hit[0]]) if len(hit) else float("nan")


def tail(d: dict[str, np.ndarray], lo: float, hi: float) -> tuple[float, float]:
    m = (d["steps"] >= lo) & (d["steps"] <= hi)
    return float(np.nanmean(d["ret"][m])), float(np.nanmean(d["arr"][m]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--old", action="append", required=True, help="run folder or metrics.jsonl (repeatable)")
    ap.add_argument("--new", action="append", required=True, help="run folder or metrics.jsonl (repeatable)")
    ap.add_argument("--out", required=True, help="PNG to write")
    ap.add_argument("--agent", default="uav", choices=("uav", "ugv"))
    ap.add_argument("--smooth", type=int, default=10)
    ap.add_argument("--old-label", default="before")
    ap.add_argument("--new-label", default="after")
    args = ap.parse_args(argv)
    groups = {args.old_label: [Path(p) for p in args.old], args.new_label: [Path(p) for p in args.new]}
    data = {g: [load(p, args.agent) for p in ps] for g, ps in groups.items()}
    common = min(float(d["steps"][-1]) for ds in data.values() for d in ds if len(d["steps"]))
    lo = 0.75 * common
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    colors = {args.old_label: "black", args.new_label: "#e377c2"}
    summary: dict[str, list[tuple[float, float, float]]] = {}
    print(f"{'run':<52}{'steps to 80% arrival':>22}{'return, last 25%':>18}{'arrival, last 25%':>19}")
    for g, ds in data.items():
        grid = np.linspace(0, common, 200)
        rets, arrs = [], []
        summary[g] = []
        for p, d in zip(groups[g], ds):
            r, a = smooth(d["ret"], args.smooth), smooth(d["arr"], args.smooth)
            a1.plot(d["steps"], r, color=colors[g], linewidth=0.7, alpha=0.5)
            a2.plot(d["steps"], a, color=colors[g], linewidth=0.7, alpha=0.5)
            rets.append(np.interp(grid, d["steps"], r))
            arrs.append(np.interp(grid, d["steps"], a))
            s80, (tr, ta) = steps_to(d, args.smooth), tail(d, lo, common)
            summary[g].append((s80, tr, ta))
            print(f"{g + ': ' + str(p):<52}{s80:>22.0f}{tr:>18.0f}{ta:>19.1%}")
        a1.plot(grid, np.mean(rets, 0), color=colors[g], linewidth=2.0, label=f"{g} ({len(ds)} seeds)")
        a2.plot(grid, np.mean(arrs, 0), color=colors[g], linewidth=2.0, label=f"{g} ({len(ds)} seeds)")
    old, new = summary[args.old_label], summary[args.new_label]
    for i, name in enumerate(("steps to 80% arrival", "return, last 25%", "arrival, last 25%")):
        o = np.array([x[i] for x in old])
        n = np.array([x[i] for x in new])
        spread = (np.nanmin(o), np.nanmax(o))
        width = spread[1] - spread[0]
        inside = spread[0] - 0.5 * width <= np.nanmean(n) <= spread[1] + 0.5 * width
        print(f"{name}: {args.old_label} mean {np.nanmean(o):.4g} (seeds {spread[0]:.4g}..{spread[1]:.4g}), "
              f"{args.new_label} mean {np.nanmean(n):.4g} -> "
              f"{'within' if inside else 'OUTSIDE'} the old seeds' range widened by half its width")
    a1.set_ylabel(f"{args.agent.upper()} mean episode return")
    a1.legend()
    a1.grid(alpha=0.3)
    a2.set_ylabel("arrival rate (training episodes)")
    a2.set_xlabel("env steps")
    a2.grid(alpha=0.3)
    a2.set_xlim(0, common)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
