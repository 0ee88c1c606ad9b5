"""How task success falls as the vehicle, or the mine, departs from what a policy trained on.

``--mode vehicle`` (default): for each vehicle range of `minesar.sim.vehicle_noise.VehicleRandomization` (lidar noise,
lidar dropouts, mass, rate-loop lag, control latency) alone, and for all of them together,
evaluates the policy with that range widened k times around the nominal vehicle (k = 0: the
nominal vehicle; k = 1: the ranges ``--randomize-vehicle`` trains on; k > 1: beyond them), on
the same seeded episodes. Writes a JSON of every point and a plot (success against k, one line
per range, Wilson 95 % band).

``--mode geometry``: every episode a new mine (`random_mine`, the ranges ``--randomize-mine``
trains on) with one geometric range moved beyond its training range: level k draws that field
from [hi + (k - 1) d, hi + k d], d = a quarter of the range's width (level 0: the training
ranges themselves, held-out seeds). Fields: tunnel length, width, height, fork angle, branch
width.

    .venv/bin/python -m experiments.dr_falloff --checkpoint models/NAME --layout complex \\
        [--scales 0,1,2,3,4] [--episodes 200] [--out docs/results/dr/dr_falloff_NAME]
    .venv/bin/python -m experiments.dr_falloff --mode geometry --checkpoint models/NAME --scales 0,1,2,3
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


ROOT = Path(__file__).resolve().parent.parent

FACTORS = ("lidar_noise_m", "lidar_dropout", "mass_jitter", "rate_tau_s", "latency_steps")
GEOMETRY = ("length", "width", "height", "fork_angle", "branch_width")


def mine_ranges_for(field: str, k: float) -> dict:
    """random_mine's range of ``field`` moved k quarter-widths beyond its upper end (k = 0: as trained)."""
    from minesar.sim.layout import MINE_RANGES
    if field == "all" or k == 0:
        return {}
    lo, hi = MINE_RANGES[field]
    d = 0.25 * (hi - lo)
    return {field: (hi + (k - 1) * d, hi + k * d)}


def vehicle_for(factor: str, k: float) -> dict:
    """The training range of ``factor`` widened k times, every other range at the nominal vehicle
    (``factor == "all"``: every range widened)."""
    from minesar.sim.vehicle_noise import VehicleRandomization
    full = VehicleRandomization().scaled(k)
    if factor == "all":
        return full.to_dict()
    d = VehicleRandomization.none().to_dict()
    d[factor] = full.to_dict()[factor]
    return d


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--layout", default="complex")
    ap.add_argument("--stage", type=int, choices=(1, 2), default=None)
    ap.add_argument("--scales", default="0,1,2,3,4", help="comma list of k (default: %(default)s)")
    ap.add_argument("--mode", choices=("vehicle", "geometry"), default="vehicle")
    ap.add_argument("--factors", default=None,
                    help=f"comma list (vehicle: all,{','.join(FACTORS)}; geometry: {','.join(GEOMETRY)}; default: all of them)")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="path stem for .json and .png (default: docs/results/dr/dr_falloff_<model>)")
    args = ap.parse_args(argv)
    try:
        scales = [float(x) for x in args.scales.split(",") if x.strip()]
        known = ("all", *FACTORS) if args.mode == "vehicle" else GEOMETRY
        factors = [f.strip() for f in (args.factors or ",".join(known)).split(",") if f.strip()]
        bad = [f for f in factors if f not in known]
        if bad or not scales or any(k < 0 for k in scales) or args.episodes < 1:
            raise ValueError(f"factors from {known}, scales >= 0, episodes >= 1 (bad: {bad})")
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from minesar.eval import evaluate
    name = Path(args.checkpoint).name
    stem = Path(args.out) if args.out else ROOT / "docs" / "results" / "dr" / (
        f"dr_falloff_{name}" if args.mode == "vehicle" else f"dr_falloff_geometry_{name}")
    points = []
    for factor in factors:
        for k in scales:
            if args.mode == "vehicle":
                r = evaluate(args.checkpoint, args.layout, args.episodes, args.workers, args.seed, args.stage,
                             vehicle=vehicle_for(factor, k))
            else:
                r = evaluate(args.checkpoint, args.layout, args.episodes, args.workers, args.seed, args.stage,
                             randomize_mine=mine_ranges_for(factor, k) or True)
            points.append({"factor": factor, "scale": k, "success_rate": r["success_rate"], "ci95": r["ci95"],
                           "collision_rate": r["collision_rate"], "episodes": r["episodes"],
                           "vehicle_randomization": r["vehicle_randomization"], "mine_ranges": r.get("mine_ranges")})
            print(f"{factor:14s} x{k:<4g} success {r['success_rate']:6.1%} "
                  f"({r['ci95'][0]:.1%}-{r['ci95'][1]:.1%}), collisions {r['collision_rate']:.1%}", flush=True)
    result = {"mode": args.mode, "checkpoint": args.checkpoint, "layout": args.layout, "stage": args.stage, "episodes": args.episodes,
              "seed": args.seed, "points": points}
    stem.parent.mkdir(parents=True, exist_ok=True)
    stem.with_suffix(".json").write_text(json.dumps(result, indent=2))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for factor in factors:
        pts = [p for p in points if p["factor"] == factor]
        ks = [p["scale"] for p in pts]
        ax.plot(ks, [p["success_rate"] for p in pts], marker="o", lw=2.2 if factor == "all" else 1.2, label=factor)
        ax.fill_between(ks, [p["ci95"][0] for p in pts], [p["ci95"][1] for p in pts], alpha=0.12)
    if args.mode == "vehicle":
        ax.axvline(1.0, color="grey", ls="--", lw=0.8)
        ax.text(1.02, 0.02, "training ranges", color="grey", fontsize=8, transform=ax.get_xaxis_transform())
        ax.set_xlabel("range width, x the --randomize-vehicle training ranges (0 = nominal vehicle)")
    else:
        ax.set_xlabel("quarter-range widths beyond the --randomize-mine training range (0 = inside it)")
    ax.set_ylabel("task success")
    ax.set_ylim(0, 1.02)
    what = "the vehicle" if args.mode == "vehicle" else "the mine's geometry"
    where = args.layout if args.mode == "vehicle" else "random mines"
    ax.set_title(f"{name} on {where}: success as {what} departs ({args.episodes} episodes/point)", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(stem.with_suffix(".png"), dpi=110)
    print(f"wrote {stem.with_suffix('.json')} and {stem.with_suffix('.png')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
