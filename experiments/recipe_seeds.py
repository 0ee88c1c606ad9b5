"""Run the recipe's seeds (and its ablations) through the main job, resumably, one at a time.

    .venv/bin/python -m experiments.recipe_seeds                         # every variant and seed of the plan
    .venv/bin/python -m experiments.recipe_seeds --variant recipe --seeds 0-4
    .venv/bin/python -m experiments.recipe_seeds --dry-run               # the commands, nothing run
    .venv/bin/python -m experiments.recipe_seeds --commit                # git-commit each result as it lands
    .venv/bin/python -m experiments.recipe_seeds --variant deep-victim --goal-seeds 9   # a candidate: stop once
                                                                         # 9 of its 10 seeds are out of reach

For each (variant, seed) of `experiments.recipe_plan`: ``scripts/launch_local.sh --config
CONFIG --seed S --run-id VARIANT-sS --max-steps 3000000`` (the learner service and its actors
over Zenoh, the recipe's periodic evaluation on), then ``python -m minesar.eval --layout L
--episodes 1000 --seed 0`` on original and complex, then one JSON per run in
``docs/results/recipe/``: env steps and training wall clock to the first periodic evaluation at
>= 95 % on original, the stage-2 promotion step, the final figures, the machine's load while it
trained (a loaded machine's wall clock is not a timing), the commands. ``experiments.recipe_table``
makes the tables from those JSONs.

Resumable: a run whose JSON exists is done; an interrupted training run resumes from its
checkpoint (``--resume``); evaluations are redone. Runs go one after another: two side by side
on 2 cores would share them and make wall clock meaningless.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import yaml

from experiments.recipe_plan import (EVAL_EPISODES, EVAL_LAYOUTS, GOOD_EVAL, VARIANTS, Variant, apply_overrides,
                                     by_name, meets_goal, run_id)
from minesar.metrics import read_rows

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
RECIPE = ROOT / "learner" / "configs" / "recipe.yaml"
OUT = ROOT / "docs" / "results" / "recipe"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


class LoadSampler:
    """The 1-minute load average every 10 s while a run trains (the table flags loaded runs).

    With a ``log``, each sample is also appended there (the run's folder), and the summary covers
    every session the run trained in: a resumed run's first good evaluation may have come in an
    earlier session, whose load judges that timing as much as this one's."""

    def __init__(self, log: Path | None = None, every_s: float = 10.0) -> None:
        self.samples: list[float] = []
        self.log = log
        self.every_s = every_s
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            load = os.getloadavg()[0]
            self.samples.append(load)
            if self.log is not None:
                with self.log.open("a") as fh:
                    fh.write(f"{time.time():.0f} {load:.2f}\n")

    def __enter__(self) -> "LoadSampler":
        if self.log is not None:
            self.log.parent.mkdir(parents=True, exist_ok=True)
            if self.log.is_file() and not self.log.read_bytes().endswith(b"\n"):
                with self.log.open("a") as fh:   # a session killed mid-line: this one starts on a line of its own
                    fh.write("\n")
        self._t.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._t.join()

    def _all_samples(self) -> list[float]:
        if self.log is None or not self.log.is_file():
            return list(self.samples)
        out = []
        for line in self.log.read_text().splitlines():
            try:
                _, load = line.split()
                out.append(float(load))
            except ValueError:
                continue   # a line cut short by a kill mid-write
        return out

    def summary(self) -> dict[str, float]:
        s = sorted(self._all_samples()) or [os.getloadavg()[0]]
        return {"load_median": s[len(s) // 2], "load_max": s[-1], "cores": os.cpu_count() or 0,
                "load_samples": len(s)}


def summarize_run(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """From a run's metrics rows: promotion, first good periodic evaluation, the end."""
    promoted = next((r for r in rows if r.get("stage") == 2), None)
    evals = [r for r in rows if r.get("eval/success_rate") is not None]
    good = next((r for r in evals if r["eval/success_rate"] >= GOOD_EVAL), None)
    last = rows[-1] if rows else {}
    return {
        "stage2_at_env_steps": promoted["env_steps"] if promoted else None,
        "stage2_at_wall_s": promoted["wall_s"] if promoted else None,
        "first_good_eval": None if good is None else {
            "env_steps": good["eval/env_steps"], "wall_s": good["eval/wall_s"], "version": good["eval/version"],
            "success_rate": good["eval/success_rate"], "policies": good.get("eval/policies")},
        "evals": [{"env_steps": r["eval/env_steps"], "wall_s": r["eval/wall_s"], "success_rate": r["eval/success_rate"],
                   "uav_arrival_rate": r["eval/uav_arrival_rate"]} for r in evals],
        "env_steps": last.get("env_steps"), "wall_s": last.get("wall_s"), "stage": last.get("stage"),
    }


def _run(cmd: list[str], log: Path, dry: bool) -> int:
    line = " ".join(shlex.quote(c) for c in cmd).replace(f"{ROOT}/", "")
    print(("[dry-run] " if dry else "$ ") + line, flush=True)
    if dry:
        return 0
    with log.open("a") as fh:
        fh.write(f"\n$ {line}\n")
        fh.flush()
        return subprocess.run(cmd, cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT).returncode


def variant_config(v: Variant, max_steps: int = 3_000_000) -> dict[str, Any]:
    """The config a run of ``v`` trains: recipe.yaml with the variant's overrides, for ``max_steps``."""
    cfg = apply_overrides(yaml.safe_load(RECIPE.read_text()), v.overrides)
    if "max_steps" in v.overrides:   # the schedules decay over the variant's max_steps; the budget cuts it
        cfg["stop_at_steps"] = max_steps
    else:
        cfg["max_steps"] = max_steps
    return cfg


def run_one(variant_name: str, seed: int, args: argparse.Namespace) -> Path | None:
    v = by_name(variant_name)
    rid = run_id(v.name, seed)
    out = Path(args.out) / f"{rid}.json"
    if out.exists():
        print(f"{rid}: done ({out.relative_to(ROOT) if out.is_relative_to(ROOT) else out})")
        return None
    runs = ROOT / "runs"   # where launch_local.sh's learner writes runs/RUN_ID
    run_dir = runs / rid
    runs.mkdir(parents=True, exist_ok=True)
    cfg_path = runs / f"{rid}.config.yaml"
    cfg = variant_config(v, args.max_steps)
    if not args.dry_run:
        cfg_path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    log = runs / f"{rid}.log"
    resume = ["--resume"] if (run_dir / "checkpoints" / "latest.pt").is_file() else []
    train = ["bash", str(ROOT / "scripts" / "launch_local.sh"), "--config", str(cfg_path), "--seed", str(seed),
             "--run-id", rid, "--listen", f"tcp/127.0.0.1:{args.port or _free_port()}", *resume, *v.launch_args]
    t0 = time.time()
    with LoadSampler(run_dir / "load.txt") as load:
        rc = _run(train, log, args.dry_run)
    if rc != 0:
        print(f"{rid}: training exited {rc} (see {log}); not evaluated", file=sys.stderr)
        return None
    finals: dict[str, Any] = {}
    eval_cmds = []
    for layout in EVAL_LAYOUTS:
        j = runs / f"{rid}.eval_{layout}.json"
        cmd = [PY, "-m", "minesar.eval", "--checkpoint", str(run_dir), "--layout", layout,
               "--episodes", str(args.episodes), "--workers", "2", "--seed", "0", "--json", str(j)]
        eval_cmds.append(" ".join(shlex.quote(c) for c in cmd).replace(f"{ROOT}/", ""))
        if _run(cmd, log, args.dry_run) != 0:
            print(f"{rid}: evaluation on {layout} failed (see {log})", file=sys.stderr)
            return None
        if not args.dry_run:
            r = json.loads(j.read_text())
            finals[layout] = {k: r[k] for k in ("episodes", "seed", "success_rate", "ci95", "uav_arrival_rate",
                                                 "collision_rate", "timeout_rate", "mean_episode_s")}
    if args.dry_run:
        return None
    rows = read_rows(run_dir / "metrics.jsonl")
    result = {"variant": v.name, "label": v.label, "seed": seed, "run_id": rid,
              "overrides": v.overrides, "config": cfg, **summarize_run(rows), "final": finals,
              "machine": load.summary(), "session_wall_s": round(time.time() - t0, 1),
              "commands": {"train": " ".join(shlex.quote(c) for c in train).replace(f"{ROOT}/", ""),
                           "eval": eval_cmds}}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1))
    tmp.rename(out)
    print(f"{rid}: original {finals['original']['success_rate']:.1%}, complex {finals['complex']['success_rate']:.1%}"
          f" -> {out}", flush=True)
    if args.commit:
        subprocess.run(["git", "add", str(out)], cwd=ROOT, check=False)
        subprocess.run(["git", "commit", "-q", "-m", f"recipe sweep: {rid}", "--", str(out)], cwd=ROOT, check=False)
    return out


def out_of_reach(variant: str, seeds: list[int], need: int, out: Path) -> str | None:
    """Why ``need`` of ``seeds`` can no longer meet the goal, from the results already in ``out``;
    None while they still can. A candidate stops there: its remaining seeds cannot change the verdict."""
    done = [json.loads(p.read_text()) for p in (out / f"{run_id(variant, s)}.json" for s in seeds) if p.is_file()]
    misses = sorted(r["seed"] for r in done if not meets_goal(r))
    if len(seeds) - len(misses) >= need:
        return None
    return (f"{variant}: {len(misses)} of its {len(seeds)} seeds missed the goal (seeds "
            f"{', '.join(map(str, misses))}), so {need} of {len(seeds)} is out of reach")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.recipe_seeds", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variant", action="append", default=None,
                    help=f"variant(s) to run (default: all, in order: {', '.join(v.name for v in VARIANTS)})")
    ap.add_argument("--seeds", default=None, help="seeds, e.g. 0-4 or 0,3,7 (default: each variant's own)")
    ap.add_argument("--max-steps", type=int, default=3_000_000, help="env steps per run (default: %(default)s)")
    ap.add_argument("--episodes", type=int, default=EVAL_EPISODES, help="evaluation episodes per layout")
    ap.add_argument("--out", default=str(OUT), help="result JSONs (default: docs/results/recipe)")
    ap.add_argument("--port", type=int, default=None, help="learner port (default: a free one per run)")
    ap.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    ap.add_argument("--commit", action="store_true", help="git-commit each result JSON as it lands")
    ap.add_argument("--goal-seeds", type=int, default=None, metavar="N",
                    help="stop a variant once N of its seeds can no longer meet the goal (a candidate's rule: "
                         "the issue's 9 of 10); default: run every seed")
    args = ap.parse_args(argv)
    try:
        variants = [by_name(n) for n in (args.variant or [v.name for v in VARIANTS])]
        seeds = _seeds(args.seeds) if args.seeds else None
    except (KeyError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.max_steps < 1 or args.episodes < 1:
        print("error: --max-steps and --episodes must be >= 1", file=sys.stderr)
        return 2
    if args.goal_seeds is not None and args.goal_seeds < 1:
        print("error: --goal-seeds must be >= 1", file=sys.stderr)
        return 2
    for v in variants:
        plan = seeds if seeds is not None else list(v.seeds)
        for seed in plan:
            why = None if args.goal_seeds is None else out_of_reach(v.name, plan, args.goal_seeds, Path(args.out))
            if why:
                print(f"stopping {why}", flush=True)
                break
            run_one(v.name, seed, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
