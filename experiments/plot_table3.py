"""The paper's Figs. 4 and 5, drawn from committed metrics files (docs/results/table3/*.metrics.jsonl).

    .venv/bin/python -m experiments.plot_table3                              # both figures into docs/results/table3/
    .venv/bin/python -m experiments.plot_table3 --results DIR --out-dir DIR --smooth 10

Fig. 4 (``fig4_uav_reward.png``): the UAV's cumulative (episode) reward for PPO2-ICM, PPO2 and
SAC; one column per world trained on; top row against env steps (the paper's axis), bottom row
against wall clock (the budget every method had alike: SAC's env steps per second are a small
fraction of PPO's, so on the steps axis it is a short line at the left). Line = mean over seeds,
band = min-max over seeds, each seed's curve smoothed over ``--smooth`` rows and interpolated
onto a common grid that ends where the shortest seed ends. Dotted verticals: where Algorithm 1
promoted each seed to stage 2 (after it the UAV keeps training alongside the UGV).

Fig. 5 (``fig5_two_stage_vs_simultaneous.png``): both agents' reward, two-stage (PPO2-ICM,
Algorithm 1) against simultaneous training (``--single-stage``); rows UAV and UGV, columns
the worlds. In two-stage runs the UGV's curve starts at promotion (it stands still before).

Metrics rows need ``env_steps``, ``wall_s``, ``AGENT/episodes`` and ``AGENT/mean_return``
(the learner's metrics.jsonl; experiments.train_sac writes the same keys).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from experiments.table3_protocol import METHODS, WORLDS, parse_run_name
from minesar.metrics import read_rows


COLORS = {"icm": "#e377c2", "noicm": "black", "sac": "tab:orange", "single": "tab:blue"}  # paper: pink ICM, black PPO2


def load_curve(path: Path, agent: str, smooth: int) -> dict[str, Any] | None:
    """Smoothed episode-return curve of ``agent`` from a metrics.jsonl; None if it has no episodes."""
    rows = read_rows(path, missing_ok=False)
    keep = [r for r in rows if r.get(f"{agent}/episodes") and r.get(f"{agent}/mean_return") is not None]
    if not keep:
        return None
    y = np.array([r[f"{agent}/mean_return"] for r in keep], float)
    ys = np.array([np.mean(y[max(0, i - smooth + 1): i + 1]) for i in range(len(y))]) if smooth > 1 else y
    s2 = next((r for r in rows if r.get("stage") == 2), None)
    promoted = None if s2 is None or rows[0].get("stage") == 2 else (float(s2["env_steps"]), float(s2["wall_s"]))
    return {"steps": np.array([r["env_steps"] for r in keep], float),
            "wall": np.array([r["wall_s"] for r in keep], float) / 60.0, "ret": ys, "promoted": promoted}


def collect(folder: Path, agent: str, smooth: int) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """(method, world) -> the seeds' curves, from every METHOD-WORLD-sSEED.metrics.jsonl in ``folder``."""
    out: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for f in sorted(folder.glob("*.metrics.jsonl")):
        try:
            method, world, _ = parse_run_name(f.name[:-len(".metrics.jsonl")])
        except ValueError:
            continue
        c = load_curve(f, agent, smooth)
        if c is not None:
            out.setdefault((method, world), []).append(c)
    return out


def band(curves: list[dict[str, Any]], x: str, points: int = 200) -> tuple[np.ndarray, ...]:
    """Common grid (to the shortest seed's end), mean, min and max over seeds."""
    start = max(c[x][0] for c in curves)
    end = min(c[x][-1] for c in curves)
    if end <= start:
        c = curves[0]
        return c[x], c["ret"], c["ret"], c["ret"]
    grid = np.linspace(start, end, points)
    ys = np.stack([np.interp(grid, c[x], c["ret"]) for c in curves])
    return grid, ys.mean(0), ys.min(0), ys.max(0)


def _draw(ax, curves: list[dict[str, Any]], x: str, color: str, label: str) -> None:
    grid, mean, lo, hi = band(curves, x)
    ax.plot(grid, mean, color=color, label=f"{label} (n={len(curves)})", linewidth=1.6)
    if len(curves) > 1:
        ax.fill_between(grid, lo, hi, color=color, alpha=0.2, linewidth=0)
    for c in curves:
        if c["promoted"] is not None:
            ax.axvline(c["promoted"][0 if x == "steps" else 1] / (1 if x == "steps" else 60.0),
                       color=color, linestyle=":", linewidth=0.8)


def _legend(ax) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="lower right")
    else:
        ax.text(0.5, 0.5, "no episodes in these runs", transform=ax.transAxes, ha="center", color="grey")


def _worlds_present(*data: dict) -> list[str]:
    seen = {w for d in data for (_, w) in d}
    return [w for w in WORLDS if w in seen]


def fig4(folder: Path, out: Path, smooth: int) -> bool:
    import matplotlib.pyplot as plt
    uav = collect(folder, "uav", smooth)
    worlds = _worlds_present(uav)
    if not worlds:
        print(f"fig4: no metrics files of icm/noicm/sac runs in {folder}", file=sys.stderr)
        return False
    fig, axes = plt.subplots(2, len(worlds), figsize=(6.5 * len(worlds), 7.5), squeeze=False)
    for j, w in enumerate(worlds):
        for i, x in enumerate(("steps", "wall")):
            ax = axes[i][j]
            for m in ("icm", "noicm", "sac"):
                if (m, w) in uav:
                    _draw(ax, uav[(m, w)], x, COLORS[m], METHODS[m].label)
            ax.set_xlabel("env steps" if x == "steps" else "wall clock (min)")
            ax.set_ylabel("UAV episode reward")
            ax.set_title(f"trained on {w}" + ("" if i == 0 else " (same budget per method)"), fontsize=10)
            ax.grid(alpha=0.3)
            _legend(ax)
    fig.suptitle("Fig. 4: UAV cumulative reward, mean and min-max over seeds (dotted: stage 2 begins)", fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")
    return True


def fig5(folder: Path, out: Path, smooth: int) -> bool:
    import matplotlib.pyplot as plt
    data = {a: collect(folder, a, smooth) for a in ("uav", "ugv")}
    worlds = [w for w in _worlds_present(data["uav"], data["ugv"])
              if any((m, w) in data["uav"] for m in ("icm", "single"))]
    if not worlds:
        print(f"fig5: no metrics files of icm/single runs in {folder}", file=sys.stderr)
        return False
    fig, axes = plt.subplots(2, len(worlds), figsize=(6.5 * len(worlds), 7.5), squeeze=False)
    for j, w in enumerate(worlds):
        for i, agent in enumerate(("uav", "ugv")):
            ax = axes[i][j]
            for m in ("icm", "single"):
                if (m, w) in data[agent]:
                    _draw(ax, data[agent][(m, w)], "steps", COLORS[m], METHODS[m].label)
            ax.set_xlabel("env steps")
            ax.set_ylabel(f"{agent.upper()} episode reward")
            ax.set_title(f"{agent.upper()}, trained on {w}", fontsize=10)
            ax.grid(alpha=0.3)
            _legend(ax)
    fig.suptitle("Fig. 5: two-stage (Algorithm 1) vs simultaneous training, mean and min-max over seeds", fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")
    return True


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--results", default="docs/results/table3", help="folder of NAME.metrics.jsonl (default: %(default)s)")
    ap.add_argument("--out-dir", default="docs/results/table3", help="where the PNGs go (default: %(default)s)")
    ap.add_argument("--smooth", type=int, default=10, help="moving mean over this many rows (default: %(default)s)")
    ap.add_argument("--figs", default="4,5", help="which figures (default: %(default)s)")
    args = ap.parse_args(argv)
    folder, out = Path(args.results), Path(args.out_dir)
    if not folder.is_dir():
        print(f"error: {folder}: no such folder", file=sys.stderr)
        return 2
    if args.smooth < 1:
        print("error: --smooth must be >= 1", file=sys.stderr)
        return 2
    import matplotlib
    matplotlib.use("Agg")
    out.mkdir(parents=True, exist_ok=True)
    figs = {f.strip() for f in args.figs.split(",")}
    ok = True
    if "4" in figs:
        ok &= fig4(folder, out / "fig4_uav_reward.png", args.smooth)
    if "5" in figs:
        ok &= fig5(folder, out / "fig5_two_stage_vs_simultaneous.png", args.smooth)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
