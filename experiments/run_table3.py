"""Run the whole Table III protocol: every method on every world with seeds, equal wall-clock
budget per run, then 1000-episode deterministic evaluations on the world trained on and on its
complex counterpart; results (eval JSONs, metrics, run summaries) land in docs/results/table3/.

    .venv/bin/python -m experiments.run_table3                       # the full protocol (hours)
    .venv/bin/python -m experiments.run_table3 --minutes 10 --worlds original,hard --methods icm,noicm,sac,single
    .venv/bin/python -m experiments.run_table3 --dry-run             # print the commands, run nothing
    .venv/bin/python -m experiments.run_table3 --minutes 0.3 --episodes 20 --out /tmp/t3/out --runs-dir /tmp/t3/runs  # smoke

Methods (``experiments.table3_protocol``): ``icm`` PPO2-ICM with Algorithm 1
(``python -m learner --local ...``), ``noicm`` the same with ``--no-curiosity``, ``sac``
(``experiments.train_sac``, stage 1 only as in the paper), ``single`` simultaneous training
(``--single-stage``). Seeds: 3 for icm and noicm, 1 for sac and single by default. Every run
gets the same ``--minutes`` of wall clock on this machine (the equal budget; env steps differ
by method and are reported by experiments.table3). Evaluations: ``python -m minesar.eval
--checkpoint runs/RUN --layout L --stage K --episodes N --workers 2 --seed 0``; stage 1 (the UAV
alone: its arrival, the quantity Fig. 4 and the paper's SAC and PPO2 rows are about) for every
run, stage 2 (the task: the UGV reaches the victim, Table III's measure) for every run with a
UGV policy, i.e. all but SAC. A run that Algorithm 1 never promoted is still evaluated in stage
2: its UGV is untrained, and that is what the method delivered in the budget; its run.json says
which stage it reached.

Resumable: a run whose ``NAME.run.json`` exists in --out is done; an interrupted learner run
resumes from its checkpoint with what is left of its budget (``--resume``); an interrupted SAC
run restarts; an evaluation whose JSON exists is skipped (JSONs are written to a temporary name
and renamed, so a killed evaluation leaves nothing). Every command is appended to
``OUT/commands.log``. Runs go sequentially: two runs side by side on 2 cores would share them
and make wall clock meaningless.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from experiments.table3_protocol import COUNTERPART, METHODS, eval_name, metrics_name, run_name, summary_name
from minesar.metrics import read_rows


ROOT = Path(__file__).resolve().parents[1]

PY = sys.executable


def _log(out: Path, cmd: list[str], dry: bool) -> None:
    """Print and record a command, paths relative to the repository root (what a reader types)."""
    line = " ".join(shlex.quote(c) for c in cmd).replace(f"{ROOT}/", "")
    print(("[dry-run] " if dry else "$ ") + line, flush=True)
    if not dry:
        with (out / "commands.log").open("a") as fh:
            fh.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')}  {line}\n")


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Env steps, wall clock and stage facts of a run from its metrics rows."""
    last = rows[-1] if rows else {}
    s2 = next((r for r in rows if r.get("stage") == 2), None)
    return {"env_steps": int(last.get("env_steps", 0)), "wall_s": float(last.get("wall_s", 0.0)),
            "updates": len(rows), "stage_reached": int(max((r.get("stage", 1) for r in rows), default=1)),
            "stage2_at_env_steps": None if s2 is None else int(s2["env_steps"]),
            "stage2_at_wall_s": None if s2 is None else float(s2["wall_s"])}


def train_cmd(args: argparse.Namespace, method: str, world: str, seed: int, run_id: str,
              minutes: float, resume: bool) -> list[str]:
    m = METHODS[method]
    if m.kind == "sac":
        return [PY, "-m", "experiments.train_sac", "--layout", world, "--seed", str(seed), "--max-minutes",
                f"{minutes:.4g}", "--run-id", run_id, "--runs-dir", args.runs_dir, "--quiet", "--force"]
    cmd = [PY, "-m", "learner", "--local", "--envs", str(args.envs),
           *(["--workers", str(args.train_workers)] if args.train_workers else []),
           "--config", args.config, "--layout", world, "--seed", str(seed), "--max-minutes", f"{minutes:.4g}",
           *(["--stop-at-steps", str(args.steps)] if args.steps else []),
           "--run-id", run_id, "--runs-dir", args.runs_dir, "--quiet", "--no-tensorboard", *m.flags]
    return cmd + (["--resume"] if resume else [])


def do_train(args: argparse.Namespace, out: Path, method: str, world: str, seed: int) -> bool:
    """Train one run unless done; True when its files are in --out afterwards."""
    name = run_name(method, world, seed)
    summary = out / summary_name(name)
    if summary.is_file():
        print(f"[skip] {name}: trained ({summary.name} exists)")
        return True
    run_id = f"{args.prefix}{name}"
    run_dir = Path(args.runs_dir) / run_id
    m = METHODS[method]
    minutes, resume = args.minutes, False
    if m.kind == "learner" and (run_dir / "checkpoints" / "latest.pt").is_file():
        done_s = summarise(read_rows(run_dir / "metrics.jsonl"))["wall_s"]
        minutes = args.minutes - done_s / 60.0
        resume = True
        print(f"[resume] {name}: {done_s:.0f} s done, {max(minutes, 0) * 60:.0f} s of the budget left")
    cmd = train_cmd(args, method, world, seed, run_id, max(minutes, 0.01), resume)
    _log(out, cmd, args.dry_run)
    if args.dry_run:
        return False
    t0 = time.monotonic()
    rc = 0
    if minutes > 0.01:
        run_dir.mkdir(parents=True, exist_ok=True)
        with (run_dir / "table3-train.log").open("a") as logf:
            rc = subprocess.run(cmd, cwd=ROOT, stdout=logf, stderr=subprocess.STDOUT).returncode
    if rc != 0:
        print(f"[fail] {name}: exit {rc}, see {run_dir / 'table3-train.log'}", file=sys.stderr)
        return False
    rows = read_rows(run_dir / "metrics.jsonl")
    if not rows:
        print(f"[fail] {name}: no metrics in {run_dir}", file=sys.stderr)
        return False
    shutil.copyfile(run_dir / "metrics.jsonl", out / metrics_name(name))
    info = {"run": name, "run_id": run_id, "method": method, "label": m.label, "world": world, "seed": seed,
            "budget_minutes": args.minutes, "budget_env_steps": args.steps if m.kind == "learner" else None,
            "command": [c.replace(f"{ROOT}/", "") for c in cmd], "runs_dir": args.runs_dir, "cpus": os.cpu_count(),
            "finished": time.strftime("%Y-%m-%d %H:%M:%S"), "this_invocation_wall_s": time.monotonic() - t0,
            **summarise(rows)}
    tmp = summary.with_suffix(".tmp")
    tmp.write_text(json.dumps(info, indent=2))
    os.replace(tmp, summary)
    print(f"[done] {name}: {info['env_steps']} env steps, {info['wall_s']:.0f} s, stage {info['stage_reached']}")
    return True


def eval_episodes(args: argparse.Namespace, method: str, stage: int) -> int:
    """Episodes of one evaluation: --episodes for the task (stage 2) and for SAC's only row;
    --stage1-episodes for the UAV-alone evaluations of the methods that also have a task row."""
    if stage == 1 and METHODS[method].kind != "sac" and args.stage1_episodes:
        return args.stage1_episodes
    return args.episodes


def eval_cmd(args: argparse.Namespace, method: str, run_id: str, layout: str, stage: int, json_out: Path) -> list[str]:
    n = eval_episodes(args, method, stage)
    if METHODS[method].kind == "sac":
        return [PY, "-m", "experiments.train_sac", "--eval-only", "--run-id", run_id, "--runs-dir", args.runs_dir,
                "--layout", layout, "--episodes", str(n), "--workers", str(args.eval_workers),
                "--eval-seed", str(args.eval_seed), "--json", str(json_out)]
    return [PY, "-m", "minesar.eval", "--checkpoint", str(Path(args.runs_dir) / run_id), "--layout", layout,
            "--stage", str(stage), "--episodes", str(n), "--workers", str(args.eval_workers),
            "--seed", str(args.eval_seed), "--json", str(json_out)]


def do_evals(args: argparse.Namespace, out: Path, method: str, world: str, seed: int) -> int:
    """Evaluate one trained run on its world and the counterpart; the number of failures."""
    name = run_name(method, world, seed)
    run_id = f"{args.prefix}{name}"
    fails = 0
    for layout in (world, COUNTERPART[world]):
        for stage in METHODS[method].stages:
            target = out / eval_name(name, layout, stage)
            if target.is_file():
                print(f"[skip] {target.name} exists")
                continue
            tmp = target.with_name(target.name + ".tmp")
            cmd = eval_cmd(args, method, run_id, layout, stage, tmp)
            _log(out, [*cmd[:-1], str(target)], args.dry_run)
            if args.dry_run:
                continue
            r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
            if r.returncode != 0 or not tmp.is_file():
                print(f"[fail] eval {target.name}: {r.stderr.strip()[-300:]}", file=sys.stderr)
                fails += 1
                continue
            res = json.loads(tmp.read_text())
            res.update({"run": name, "method": method, "world_trained": world, "train_seed": seed})
            tmp.write_text(json.dumps(res, indent=2))
            os.replace(tmp, target)
            print(f"[done] {target.name}: success {res['success_rate']:.1%} ({res['wall_s']:.0f} s)")
    return fails


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0,
                    help="wall clock per training run, every method alike (default: %(default)s); with --steps, "
                         "the cap of the PPO runs and the whole budget of SAC")
    ap.add_argument("--steps", type=int, default=0,
                    help="env-step budget of every PPO run (python -m learner --stop-at-steps: the config's "
                         "schedules are kept, decaying over its max_steps, and cut at the budget); 0: wall clock only (default)")
    ap.add_argument("--worlds", default=",".join(COUNTERPART),
                    help=f"comma list of worlds to train on, from {sorted(COUNTERPART)} (default: %(default)s)")
    ap.add_argument("--methods", default=",".join(METHODS),
                    help=f"comma list from {list(METHODS)} (default: %(default)s)")
    ap.add_argument("--seeds", action="append", default=[], metavar="METHOD=N",
                    help="seeds per method, e.g. --seeds icm=5 (defaults: "
                         + ", ".join(f"{k}={m.default_seeds}" for k, m in METHODS.items()) + ")")
    ap.add_argument("--first-seed", type=int, default=0, help="seeds are FIRST..FIRST+N-1 (default: %(default)s)")
    ap.add_argument("--episodes", type=int, default=1000, help="evaluation episodes (default: %(default)s)")
    ap.add_argument("--stage1-episodes", type=int, default=0,
                    help="episodes of the UAV-alone (stage 1) evaluations of methods that also have a task "
                         "evaluation (default: --episodes); SAC's stage-1 rows always get --episodes")
    ap.add_argument("--eval-workers", type=int, default=2)
    ap.add_argument("--eval-seed", type=int, default=0, help="evaluation episode i uses seed EVAL_SEED+i")
    ap.add_argument("--envs", type=int, default=16, help="learner envs (default: %(default)s, as docs/results/stage1/README.md)")
    ap.add_argument("--train-workers", type=int, default=0,
                    help="learner env worker processes (default: the learner's own, which follows the machine)")
    ap.add_argument("--config", default="configs/paper.yaml")
    ap.add_argument("--runs-dir", default="runs", help="where runs train (default: %(default)s; not committed)")
    ap.add_argument("--prefix", default="t3-", help="run-id prefix inside --runs-dir (default: %(default)s)")
    ap.add_argument("--out", default="docs/results/table3", help="committed results folder (default: %(default)s)")
    ap.add_argument("--phase", choices=("all", "train", "eval"), default="all",
                    help="train only, evaluate only (trained runs), or both per run (default)")
    ap.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    return ap


def plan(args: argparse.Namespace) -> list[tuple[str, str, int]]:
    """(method, world, seed) in run order: seed-major, so a partial protocol has every method's first seeds."""
    worlds = [w.strip() for w in args.worlds.split(",") if w.strip()]
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [w for w in worlds if w not in COUNTERPART] + [m for m in methods if m not in METHODS]
    if bad:
        raise ValueError(f"unknown world(s)/method(s) {bad}; worlds {sorted(COUNTERPART)}, methods {list(METHODS)}")
    seeds = {k: m.default_seeds for k, m in METHODS.items()}
    for spec in args.seeds:
        k, _, n = spec.partition("=")
        if k not in METHODS or not n.isdigit():
            raise ValueError(f"--seeds: expected METHOD=N with METHOD in {list(METHODS)}, got {spec!r}")
        seeds[k] = int(n)
    order = []
    for i in range(max(seeds[m] for m in methods)):
        for world in worlds:
            for m in methods:
                if i < seeds[m]:
                    order.append((m, world, args.first_seed + i))
    return order


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        runs = plan(args)
        if args.minutes <= 0 or args.episodes < 1 or args.eval_workers < 1 or args.steps < 0 or args.train_workers < 0 \
                or args.stage1_episodes < 0:
            raise ValueError("--minutes, --episodes and --eval-workers must be positive, --steps and --train-workers >= 0")
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if any(METHODS[m].kind == "sac" for m, _, _ in runs) and not args.dry_run:
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            print("error: the sac method needs stable-baselines3 (extra 'bench': pip install -e '.[bench]'); "
                  "or leave it out with --methods icm,noicm,single", file=sys.stderr)
            return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    print(f"Table III protocol: {len(runs)} runs of {args.minutes:g} min, {args.episodes}-episode evals -> {out}")
    fails = 0
    for method, world, seed in runs:
        ok = True
        if args.phase in ("all", "train"):
            ok = do_train(args, out, method, world, seed)
            fails += not ok and not args.dry_run
        if args.phase in ("all", "eval") and (ok or args.dry_run):
            if not args.dry_run and not (out / summary_name(run_name(method, world, seed))).is_file():
                print(f"[skip] evals of {run_name(method, world, seed)}: not trained")
                continue
            fails += do_evals(args, out, method, world, seed)
    print(f"finished in {(time.monotonic() - t0) / 60:.1f} min, {fails} failure(s); "
          f"tabulate: .venv/bin/python -m experiments.table3 --results {out}")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
