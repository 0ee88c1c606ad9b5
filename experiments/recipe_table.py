"""The recipe's per-seed table and ablation table, generated from docs/results/recipe/*.json.

    .venv/bin/python -m experiments.recipe_table                 # writes docs/results/recipe/README.md
    .venv/bin/python -m experiments.recipe_table --print         # to stdout only

The JSONs are `experiments.recipe_seeds`' (one per variant and seed). A run whose median
1-minute load average while it trained was above the machine's cores shared its CPU with
other work, as did one marked ``machine.shared`` (with ``machine.shared_why``): its wall-clock
figures are marked "(loaded)" and left out of the time medians.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path
from typing import Any

from experiments.recipe_plan import GOAL, VARIANTS, by_name, meets_goal

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results" / "recipe"


def load(folder: Path = RESULTS) -> list[dict[str, Any]]:
    return [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))]


def loaded(r: dict[str, Any]) -> bool:
    """Shared its CPU while it trained: by the load it sampled, or marked so by hand (``machine.shared``:
    other work ran beside it, at a priority the load average does not show as contention)."""
    m = r.get("machine") or {}
    return bool(m.get("shared")) or float(m.get("load_median", 0.0)) > float(m.get("cores", 2) or 2) + 0.5


def _steps(x: Any) -> str:
    return "never" if x is None else f"{x / 1e6:.2f} M"


def _min(x: Any, r: dict[str, Any]) -> str:
    if x is None:
        return "—"
    return f"{x / 60:.1f} min" + (" (loaded)" if loaded(r) else "")


def per_seed_table(rows: list[dict[str, Any]], variant: str = "recipe") -> str:
    rs = sorted((r for r in rows if r["variant"] == variant), key=lambda r: r["seed"])
    out = ["| seed | first eval >= 95 % on original: env steps | wall clock | stage 2 from | env steps run "
           "| original (1000 ep.) | complex (1000 ep.) | goal met |",
           "|---|---|---|---|---|---|---|---|"]
    for r in rs:
        g = r.get("first_good_eval") or {}
        f = r["final"]
        out.append(f"| {r['seed']} | {_steps(g.get('env_steps'))} | {_min(g.get('wall_s'), r)} | "
                   f"{_steps(r.get('stage2_at_env_steps'))} | {_steps(r.get('env_steps'))} | "
                   f"{f['original']['success_rate']:.1%} | {f['complex']['success_rate']:.1%} | "
                   f"{'yes' if meets_goal(r) else 'no'} |")
    return "\n".join(out)


def variant_summary(rows: list[dict[str, Any]], variant: str) -> dict[str, Any]:
    rs = [r for r in rows if r["variant"] == variant]
    good = [r["first_good_eval"] for r in rs if r.get("first_good_eval")]
    times = [g["wall_s"] for r, g in ((r, r.get("first_good_eval")) for r in rs) if g and not loaded(r)]
    return {"n": len(rs), "solved": sum(meets_goal(r) for r in rs),
            "median_steps_to_95": statistics.median([g["env_steps"] for g in good]) if good else None,
            "reached_95": len(good),
            "median_min_to_95": statistics.median(times) / 60 if times else None,
            "worst_min_to_95": max(times) / 60 if times else None,
            "original_mean": statistics.fmean(r["final"]["original"]["success_rate"] for r in rs) if rs else None,
            "complex_mean": statistics.fmean(r["final"]["complex"]["success_rate"] for r in rs) if rs else None}


def baseline_on_same_seeds(rows: list[dict[str, Any]], variant: str) -> str:
    """How many of the variant's seeds its baseline (the recipe it changed, ``Variant.baseline``)
    met the goal on, and its complex mean there ("k of n (baseline; complex mean m)"), over the
    seeds the baseline has too: variants run different seed sets, and seeds differ more than most
    changes do."""
    base_name = by_name(variant).baseline
    seeds = {r["seed"] for r in rows if r["variant"] == variant}
    s = variant_summary([r for r in rows if r["seed"] in seeds], base_name)
    return f"{s['solved']} of {s['n']} ({base_name}; complex mean {s['complex_mean']:.1%})" if s["n"] else "—"


def ablation_table(rows: list[dict[str, Any]]) -> str:
    out = ["| variant | seeds | goal met (>= 95 % original and >= 85 % complex) | its baseline on those seeds: goal met (complex mean) "
           "| reached 95 % in a periodic eval | median env steps to it | median wall clock to it (unloaded runs) "
           "| original mean | complex mean |",
           "|---|---|---|---|---|---|---|---|---|"]
    for v in VARIANTS:
        s = variant_summary(rows, v.name)
        if not s["n"]:
            continue
        med = "—" if s["median_min_to_95"] is None else f"{s['median_min_to_95']:.1f} min"
        same = "—" if v.name == "recipe" else baseline_on_same_seeds(rows, v.name)
        out.append(f"| {v.label} | {s['n']} | {s['solved']} of {s['n']} | {same} | {s['reached_95']} of {s['n']} | "
                   f"{_steps(s['median_steps_to_95'])} | {med} | {s['original_mean']:.1%} | {s['complex_mean']:.1%} |")
    return "\n".join(out)


MISS_KINDS: tuple[str, ...] = ("goal met", "never promoted", "original below goal",
                                "complex: the UAV short", "complex: the UGV short")


def miss_kind(r: dict[str, Any]) -> str:
    """Where a run stops short, first cause first: a run never promoted to stage 2 never trained its
    UGV (a stage-1 failure: hover or one branch); a promoted one can still miss on original; a run
    that passes original can miss on complex (generalisation), either because the UAV does not reach
    the victim (its complex arrival rate is below the goal too) or because the UGV does not follow it
    there. Each needs its own lever, so the table counts them apart."""
    if meets_goal(r):
        return "goal met"
    if r.get("stage2_at_env_steps") is None:
        return "never promoted"
    if r["final"]["original"]["success_rate"] < GOAL["original"]:
        return "original below goal"
    arrival = r["final"]["complex"].get("uav_arrival_rate")
    if arrival is None:
        raise ValueError(f"{r.get('run_id', r['variant'])}: the complex figures have no uav_arrival_rate")
    return "complex: the UAV short" if arrival < GOAL["complex"] else "complex: the UGV short"


def miss_table(rows: list[dict[str, Any]]) -> str:
    """Each variant's runs by ``miss_kind``, and the total over every run of the sweep."""
    head = ["| variant | seeds | " + " | ".join(MISS_KINDS) + " |", "|---|---|" + "---|" * len(MISS_KINDS)]

    def line(label: str, rs: list[dict[str, Any]]) -> str:
        kinds = [miss_kind(r) for r in rs]
        return f"| {label} | {len(rs)} | " + " | ".join(str(kinds.count(k)) for k in MISS_KINDS) + " |"

    body = [line(v.label, rs) for v in VARIANTS if (rs := [r for r in rows if r["variant"] == v.name])]
    return "\n".join(head + body + [line("**every run**", rows)])


def render(rows: list[dict[str, Any]]) -> str:
    done = {r["variant"] for r in rows}
    unknown = sorted(done - {v.name for v in VARIANTS})
    if unknown:   # a run of a variant the plan no longer has would drop out of every table unseen
        raise ValueError(f"results of variants that experiments/recipe_plan.py does not define: {unknown}")
    parts = ["# The MineSAR recipe: every seed", "",
             "<!-- generated by python -m experiments.recipe_table from docs/results/recipe/*.json; do not edit -->", "",
             "Each run: `scripts/launch_local.sh` (the learner service and its actor over Zenoh) on "
             "`learner/configs/recipe.yaml` with the variant's overrides, 3 M env steps; then 1000 deterministic "
             "episodes each on original and complex (`python -m minesar.eval --seed 0`). Commands: "
             "`python -m experiments.recipe_seeds` (resumable), then `python -m experiments.recipe_table`. "
             "Each JSON holds its exact commands. \"First eval >= 95 %\" is the first periodic evaluation "
             "(100 deterministic episodes on the fixed original layout, from stage 2) at or above 95 %; its "
             "wall clock is the training time of the weights it measured.", ""]
    if "recipe" in done:
        parts += ["## Per seed (PPO2-ICM, MineSAR recipe)", "", per_seed_table(rows), ""]
    for v in VARIANTS[1:]:
        if v.name in done:
            parts += [f"## Per seed ({v.label})", "", per_seed_table(rows, v.name), ""]
    if rows:
        parts += ["## Variants", "", ablation_table(rows), "",
                  "## How the runs miss", "",
                  "Each run counted once, by its first shortfall: never promoted to stage 2 (the UGV never "
                  "trained), then original below 95 %, then complex below 85 %: the UAV short when its own "
                  "complex arrival rate is below 85 % too, else the UGV short.", "", miss_table(rows), ""]
    else:
        parts += ["No run has finished yet.", ""]
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.recipe_table", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--results", default=str(RESULTS), help="folder of the sweep's JSONs")
    ap.add_argument("--print", action="store_true", help="print instead of writing README.md there")
    args = ap.parse_args(argv)
    text = render(load(Path(args.results)))
    if args.print:
        print(text)
    else:
        Path(args.results).mkdir(parents=True, exist_ok=True)
        (Path(args.results) / "README.md").write_text(text)
        print(f"wrote {Path(args.results) / 'README.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
