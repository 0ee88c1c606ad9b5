"""Build Table III from the committed result files, never from typing: docs/results/table3/table3.md,
and (with --readme) the README's results block between its marker comments.

    .venv/bin/python -m experiments.table3                         # writes docs/results/table3/table3.md
    .venv/bin/python -m experiments.table3 --readme README.md      # ... and rewrites README.md's block
    .venv/bin/python -m experiments.table3 --results DIR --out FILE --print

Reads only ``RESULTS/*.run.json`` and ``RESULTS/*.LAYOUT.stageK.json`` (written by
experiments.run_table3; names in experiments.table3_protocol). Rows: the methods; columns: each
world trained on and its complex counterpart (never trained on). A cell is the mean over
seeds of the 1000-episode deterministic success rate with its spread (min-max over seeds, and
the sample standard deviation in the detail); with one seed, the Wilson 95 % interval of that
evaluation instead. Two tables: the task (stage-2 evaluation: the UGV reaches the victim,
Table III's measure; SAC has no UGV policy, as in the paper) and UAV arrival alone (stage-1
evaluation, the task Fig. 4 compares). Then a detail table: every run with its env steps, wall
clock and the stage it reached, and every evaluation with its interval.

The README block sits between ``<!-- table3:begin -->`` and ``<!-- table3:end -->``; the
rest of the README is left as it is. Exit 2 if the markers are missing.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.report_out import replace_marked
from experiments.table3_protocol import COUNTERPART, METHODS, WORLDS, parse_run_name
from minesar.stats import wilson_interval


BEGIN, END = "<!-- table3:begin -->", "<!-- table3:end -->"
PAPER = {  # the paper's Table III (task success, 1000 episodes), for reference; only original/complex exist
    "icm": {"original": 0.891, "complex": 0.676}, "noicm": {"original": 0.0, "complex": 0.0},
    "sac": {"original": 0.0, "complex": 0.0},
}


@dataclass
class Results:
    runs: dict[str, dict[str, Any]]                       # run name -> run.json
    evals: dict[tuple[str, str, int], dict[str, Any]]     # (run, layout, stage) -> eval JSON


def load_results(folder: Path) -> Results:
    """Every run summary and eval JSON in ``folder``; files with other names are ignored,
    a malformed JSON is an error naming the file."""
    runs: dict[str, dict[str, Any]] = {}
    evals: dict[tuple[str, str, int], dict[str, Any]] = {}
    for f in sorted(folder.glob("*.json")):
        try:
            data = json.loads(f.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"{f}: not valid JSON ({e})") from None
        parts = f.name[:-len(".json")].split(".")
        if len(parts) == 2 and parts[1] == "run":
            parse_run_name(parts[0])
            runs[parts[0]] = data
        elif len(parts) == 3 and parts[2] in ("stage1", "stage2"):
            try:
                parse_run_name(parts[0])
            except ValueError:
                continue
            for key in ("success_rate", "ci95", "episodes"):
                if key not in data:
                    raise ValueError(f"{f}: no {key!r} (not a minesar.eval --json result)")
            evals[(parts[0], parts[1], int(parts[2][-1]))] = data
    return Results(runs, evals)


@dataclass
class Cell:
    values: list[tuple[int, float, tuple[float, float]]]   # (seed, success, ci95)

    @property
    def n(self) -> int:
        return len(self.values)

    @property
    def mean(self) -> float:
        return statistics.fmean(v for _, v, _ in self.values)

    @property
    def lo(self) -> float:
        return min(v for _, v, _ in self.values)

    @property
    def hi(self) -> float:
        return max(v for _, v, _ in self.values)

    @property
    def std(self) -> float | None:
        return statistics.stdev(v for _, v, _ in self.values) if self.n >= 2 else None


def cell(res: Results, method: str, world: str, layout: str, stage: int) -> Cell:
    vals = []
    for (run, lay, st), d in res.evals.items():
        m, w, seed = parse_run_name(run)
        if (m, w, lay, st) == (method, world, layout, stage):
            vals.append((seed, float(d["success_rate"]), (float(d["ci95"][0]), float(d["ci95"][1]))))
    return Cell(sorted(vals))


def pct(x: float) -> str:
    return f"{100 * x:.1f}%"


def fmt(c: Cell) -> str:
    """``mean (min–max), n=K`` over seeds; one seed: ``value [CI lo–hi], n=1``; none: ``—``."""
    if c.n == 0:
        return "—"
    if c.n == 1:
        _, v, (lo, hi) = c.values[0]
        return f"{pct(v)} [{100 * lo:.1f}–{100 * hi:.1f}], n=1"
    return f"**{pct(c.mean)}** ({100 * c.lo:.1f}–{100 * c.hi:.1f}), n={c.n}"


def _worlds(res: Results) -> list[str]:
    seen = {parse_run_name(r)[1] for r, _, _ in res.evals} | {parse_run_name(r)[1] for r in res.runs}
    return [w for w in WORLDS if w in seen] or list(WORLDS)


def _methods(res: Results) -> list[str]:
    seen = {parse_run_name(r)[0] for r, _, _ in res.evals} | {parse_run_name(r)[0] for r in res.runs}
    return [m for m in METHODS if m in seen] or list(METHODS)


def main_table(res: Results, stage: int) -> list[str]:
    worlds = _worlds(res)
    head = ["method"] + [f"{lay} ({'trained' if lay == w else f'trained on {w}'})"
                         for w in worlds for lay in (w, COUNTERPART[w])]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m in _methods(res):
        if stage not in METHODS[m].stages:
            cells = ["no UGV policy (stage 1 only)"] * (len(head) - 1)
        else:
            cells = [fmt(cell(res, m, w, lay, stage)) for w in worlds for lay in (w, COUNTERPART[w])]
        lines.append("| " + " | ".join([METHODS[m].label] + cells) + " |")
    return lines


def _budget(res: Results) -> str:
    """The budget as run.json records it: env steps for the PPO runs (capped by the wall clock)
    and wall clock for SAC, or wall clock alone for every method."""
    mins = sorted({r.get("budget_minutes") for r in res.runs.values() if r.get("budget_minutes") is not None})
    steps = sorted({r.get("budget_env_steps") for r in res.runs.values() if r.get("budget_env_steps")})
    if not mins:
        return "budget not recorded"
    m = ", ".join(f"{x:g}" for x in mins)
    if steps:
        return (", ".join(f"{x / 1e6:g} M" for x in steps) + f" env steps per PPO run (every PPO method alike, "
                f"capped at {m} min of wall clock), {m} min of wall clock per SAC run")
    return m + " min of wall clock per run, the same for every method"


def _steps(n: int) -> str:
    return f"{n / 1e6:.2f} M" if n >= 100_000 else f"{n / 1e3:.1f} k"


def row_budgets(res: Results) -> str:
    """What each method's runs actually trained for (env steps from run.json, min–max over its
    runs): a run the wall clock cut short says so here, whatever its budget was."""
    parts = []
    for m in _methods(res):
        rr = [r for n, r in res.runs.items() if parse_run_name(n)[0] == m and "env_steps" in r]
        if not rr:
            continue
        lo, hi = min(int(r["env_steps"]) for r in rr), max(int(r["env_steps"]) for r in rr)
        span = _steps(lo) if lo == hi or _steps(lo) == _steps(hi) else f"{_steps(lo)}–{_steps(hi)}"
        parts.append(f"{METHODS[m].label} {span}")
    return "; ".join(parts)


def per_method_steps(res: Results) -> list[str]:
    lines = ["| method | world | runs | env steps per run (min–max) | wall clock per run (s) | reached stage 2 |",
             "|---|---|---|---|---|---|"]
    for m in _methods(res):
        for w in _worlds(res):
            rr = [r for n, r in res.runs.items() if parse_run_name(n)[:2] == (m, w)]
            if not rr:
                continue
            st = [int(r["env_steps"]) for r in rr]
            wl = [float(r["wall_s"]) for r in rr]
            s2 = sum(1 for r in rr if r.get("stage_reached") == 2)
            lines.append(f"| {METHODS[m].label} | {w} | {len(rr)} | {_steps(min(st))}–{_steps(max(st))} | "
                         f"{min(wl):.0f}–{max(wl):.0f} | {s2}/{len(rr)} |")
    return lines


def detail_table(res: Results) -> list[str]:
    lines = ["| run | env steps | wall (s) | stage reached (stage 2 at) | eval layout | stage | success [95% CI] "
             "| UAV arrival | collisions | timeouts |", "|---|---|---|---|---|---|---|---|---|---|"]
    names = sorted({r for r, _, _ in res.evals} | set(res.runs),
                   key=lambda n: (list(METHODS).index(parse_run_name(n)[0]), parse_run_name(n)[1], parse_run_name(n)[2]))
    for name in names:
        r = res.runs.get(name, {})
        steps = f"{int(r['env_steps']):,}" if "env_steps" in r else "?"
        wall = f"{float(r['wall_s']):.0f}" if "wall_s" in r else "?"
        s2 = r.get("stage2_at_env_steps")
        reached = f"{r.get('stage_reached', '?')}" + (f" ({s2:,} steps)" if s2 and METHODS[parse_run_name(name)[0]].key != "single" else "")
        evs = sorted((k, v) for k, v in res.evals.items() if k[0] == name)
        if not evs:
            lines.append(f"| {name} | {steps} | {wall} | {reached} | — | — | not evaluated | | | |")
        for (_, lay, st), d in evs:
            lo, hi = d["ci95"]
            lines.append(f"| {name} | {steps} | {wall} | {reached} | {lay} | {st} | {pct(d['success_rate'])} "
                         f"[{100 * lo:.1f}–{100 * hi:.1f}] | {pct(d.get('uav_arrival_rate', float('nan')))} | "
                         f"{pct(d.get('collision_rate', float('nan')))} | {pct(d.get('timeout_rate', float('nan')))} |")
    return lines


def spread_table(res: Results) -> list[str]:
    lines = ["| method | trained on | eval layout | stage | n | mean | std | min | max | per seed |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for m in _methods(res):
        for w in _worlds(res):
            for lay in (w, COUNTERPART[w]):
                for st in METHODS[m].stages:
                    c = cell(res, m, w, lay, st)
                    if not c.n:
                        continue
                    per = ", ".join(f"s{s}: {pct(v)}" for s, v, _ in c.values)
                    std = "—" if c.std is None else f"{100 * c.std:.1f} pp"
                    lines.append(f"| {METHODS[m].label} | {w} | {lay} | {st} | {c.n} | {pct(c.mean)} | {std} | "
                                 f"{pct(c.lo)} | {pct(c.hi)} | {per} |")
    return lines


def table3_markdown(res: Results, results_dir: str) -> str:
    episodes = sorted({int(d["episodes"]) for d in res.evals.values()})
    out = ["# Table III: every method, both worlds, seeds",
           "",
           f"Generated by `experiments.table3` from the files in `{results_dir}/` (do not edit by hand; "
           "rerun it). The runs and evaluations were made by `experiments.run_table3`; every command is in "
           f"`{results_dir}/commands.log`. Budget: {_budget(res)}; "
           f"evaluations: {', '.join(map(str, episodes)) or '—'} deterministic episodes, seeds 0…, Wilson 95% CI.",
           "",
           *([] if res.evals else ["**Not run yet**: `.venv/bin/python -m experiments.run_table3`.", ""]),
           "```bash",
           ".venv/bin/python -m experiments.run_table3            # all runs and evaluations (resumable; --help)",
           ".venv/bin/python -m experiments.table3 --readme README.md   # this page and the README block",
           ".venv/bin/python -m experiments.plot_table3           # Figs. 4 and 5 from the metrics files",
           ".venv/bin/python -m experiments.plot_trajectories --checkpoint runs/t3-icm-original-s0   # Fig. 6 + GIF",
           "```",
           "",
           "Cells: mean success over seeds **(min–max over seeds)**, n = seeds; with one seed, "
           "that evaluation's 95% CI in brackets. The complex column of each world was never trained on.",
           "",
           "## Task success (stage-2 evaluation: the UGV reaches the victim; the paper's Table III measure)",
           "", *main_table(res, 2), "",
           "Paper (Table III; original / complex): PPO2-ICM 89.1% / 67.6%, PPO2 0% / 0%, SAC 0% / 0%; "
           "no simultaneous-training row, no hard worlds.",
           "",
           "## UAV arrival alone (stage-1 evaluation: the UGV stands still; the task Fig. 4 compares)",
           "", *main_table(res, 1), "",
           "## Budget used: env steps and wall clock per run",
           "", *per_method_steps(res), "",
           "## Spread over seeds",
           "", *spread_table(res), "",
           "## Every run and evaluation",
           "", *detail_table(res), "",
           "Rows: " + "; ".join(f"**{m.label}**: {m.note}" for m in METHODS.values()) + ".",
           ""]
    return "\n".join(out)


def recipe_caption(recipe: list[dict]) -> str:
    """The recipe rows' own protocol (they are not Table III's equal-budget runs)."""
    steps = [int(r["env_steps"]) for r in recipe if r.get("env_steps")]
    span = "?" if not steps else (_steps(min(steps)) if _steps(min(steps)) == _steps(max(steps))
                                  else f"{_steps(min(steps))}–{_steps(max(steps))}")
    return ("MineSAR recipe rows: `scripts/launch_local.sh` on learner/configs/recipe.yaml, the original geometry "
            f"with obstacles, victim distance and start poses redrawn every episode, {span} env steps per seed, "
            "no wall-clock cap (`docs/results/recipe/README.md`)."
            + (" The third recipe's rows: the same without the mirror-equivariant policies and with the UAV's "
               "curiosity as the paper's (`docs/learning.md`, \"The fourth recipe\")."
               if any(r["variant"].startswith("third-recipe") for r in recipe) else ""))


def recipe_cells(recipe: list[dict], variant: str, worlds: list[str]) -> list[str] | None:
    """Table III cells of a recipe variant (trained on original only): original and complex."""
    rs = [r for r in recipe if r["variant"] == variant]
    if not rs:
        return None
    out = []
    for w in worlds:
        for lay in (w, COUNTERPART[w]):
            if w != "original":
                out.append("—")
                continue
            vals = [(r["seed"], *_task_success(r, lay)) for r in rs]
            out.append(fmt(Cell(sorted(vals))))
    return out


def _task_success(run: dict, layout: str) -> tuple[float, tuple[float, float]]:
    """(rate, 95 % interval) of the task, the UGV reaching the victim. A run never promoted has no
    UGV policy: minesar.eval then reports the UAV's arrival, which is not this table's measure, so
    it counts as 0 of its episodes."""
    f = run["final"][layout]
    if run.get("stage") == 1:
        return 0.0, wilson_interval(0, int(f["episodes"]))
    return float(f["success_rate"]), tuple(f["ci95"])


def load_recipe(folder: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))] if folder.is_dir() else []


# the recipe's pair, and the third recipe's (recipe.yaml until session 20), whose ten seeds and
# no-ICM seeds measured curiosity first and stay beside the recipe's
RECIPE_ROWS = (("recipe", "PPO2-ICM, MineSAR recipe"), ("recipe-no-icm", "PPO2 without ICM, same recipe"),
               ("third-recipe", "PPO2-ICM, the third MineSAR recipe"),
               ("third-recipe-no-icm", "PPO2 without ICM, the third recipe"))


def readme_block(res: Results, recipe: list[dict] | None = None) -> str:
    worlds = _worlds(res)
    cols = [lay for w in worlds for lay in (w, COUNTERPART[w])]
    shown = [r for r in (recipe or []) if r["variant"] in dict(RECIPE_ROWS)]  # the rows this table has
    lines = [BEGIN,
             "<!-- generated by experiments.table3 from docs/results/table3/; do not edit by hand -->",
             f"Table III, task success (the UGV reaches the victim), mean over seeds (min–max), 1000 deterministic "
             f"episodes per evaluation; budget: {_budget(res)}, whichever came first; env steps each method's runs "
             f"actually trained: {row_budgets(res) or 'not recorded'}. Training worlds {', '.join(worlds)}, each "
             "tested on its complex counterpart too (never trained on). SAC: UAV arrival (stage 1 only, as in the "
             "paper). Detail, spreads and env steps: `docs/results/table3/table3.md`."
             + (f" {recipe_caption(shown)}" if shown else ""),
             "",
             *([] if res.evals else ["**Not run yet**: `.venv/bin/python -m experiments.run_table3` (hours), then "
                                     "`.venv/bin/python -m experiments.table3 --readme README.md`.", ""]),
             "| method | " + " | ".join(cols) + " | paper (original / complex) |",
             "|" + "---|" * (len(cols) + 2)]
    for m in _methods(res):
        st = 2 if 2 in METHODS[m].stages else 1
        cells = [fmt(cell(res, m, w, lay, st)) for w in worlds for lay in (w, COUNTERPART[w])]
        if st == 1:
            cells = [c if c == "—" else f"UAV {c}" for c in cells]
        p = PAPER.get(m)
        ref = f"{pct(p['original'])} / {pct(p['complex'])}" if p else "—"
        lines.append("| " + " | ".join([METHODS[m].label, *cells, ref]) + " |")
    for variant, label in RECIPE_ROWS:
        cells = recipe_cells(recipe or [], variant, worlds)
        if cells is not None:
            lines.append("| " + " | ".join([label, *cells, "—"]) + " |")
    lines.append(END)
    return "\n".join(lines)


def replace_block(text: str, block: str) -> str:
    """``text`` with everything from BEGIN to END (inclusive) replaced by ``block`` (``readme_block``'s,
    which carries the markers itself)."""
    return replace_marked(text, "table3", block.removeprefix(BEGIN + "\n").removesuffix(END))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--results", default="docs/results/table3", help="folder of result files (default: %(default)s)")
    ap.add_argument("--out", default="docs/results/table3/table3.md", help="markdown to write (default: %(default)s)")
    ap.add_argument("--readme", default=None, help="also rewrite this file's table3 marker block (e.g. README.md)")
    ap.add_argument("--print", action="store_true", help="print the main tables to stdout")
    ap.add_argument("--recipe", default="docs/results/recipe",
                    help="the recipe sweep's JSONs (experiments.recipe_seeds), added as rows (default: %(default)s)")
    args = ap.parse_args(argv)
    folder = Path(args.results)
    if not folder.is_dir():
        print(f"error: {folder}: no such folder (run experiments.run_table3 first)", file=sys.stderr)
        return 2
    try:
        res = load_results(folder)
        md = table3_markdown(res, args.results)
        if args.readme:
            p = Path(args.readme)
            new = replace_block(p.read_text(), readme_block(res, load_recipe(Path(args.recipe))))
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    Path(args.out).write_text(md)
    print(f"wrote {args.out} ({len(res.runs)} runs, {len(res.evals)} evaluations)")
    if args.readme:
        Path(args.readme).write_text(new)
        print(f"rewrote the table3 block of {args.readme}")
    if args.print:
        print("\n".join(main_table(res, 2) + [""] + main_table(res, 1)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
