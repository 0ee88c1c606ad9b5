"""End-to-end stage-1 env steps/s (updates included) of this tree against a baseline revision, or
of one config against the same config with some keys set (``--set``), interleaved.

The baseline is exported with ``git archive REV`` into a temporary folder (the shared
working tree is not touched) and both trees run the same command alternately, ``--rounds``
times each, so load from other processes hits both alike:

    python -m learner --local --envs E --workers W --stage1-only --max-minutes S/60

The rate is samples ingested per second between updates after the first 20 % of the run
(start-up excluded), from each run's metrics.jsonl. On a machine shared with other work the
wall rate measures the share of the cores a run got as much as its cost, so the CPU time
the learner and its workers used per env step between the first and last counted update
(psutil samples of the process tree every 0.25 s; start-up excluded) is printed too: it is the work a sample costs, and cores / that cost is
the most an idle machine could reach. Printed: each run, the medians, the ratios, the load.

    .venv/bin/python -m experiments.bench_e2e [--baseline aca256a] [--seconds 40] [--rounds 2]
        [--envs 16] [--workers 1,2] [--out docs/results/bench/bench_e2e.txt]

With ``--set KEY=VALUE`` (dotted config key, YAML value; repeatable) the two arms are this tree
on ``--config`` and this tree on ``--config`` with those keys set, and no baseline is exported.
What observation history costs:

    .venv/bin/python -m experiments.bench_e2e --config learner/configs/recipe.yaml \
        --set 'env.uav_history_steps=[0, 10, 20, 40]' --workers 1 --out docs/results/bench/bench_history.txt
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from experiments.recipe_plan import apply_overrides
from minesar.metrics import read_rows


ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable


def _load() -> str:
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def export(rev: str, dest: Path) -> None:
    data = subprocess.run(["git", "archive", "--format=tar", rev], cwd=ROOT, check=True, capture_output=True).stdout
    tar = dest.with_suffix(".tar")
    tar.write_bytes(data)
    with tarfile.open(tar) as t:
        t.extractall(dest, filter="data")
    tar.unlink()


def parse_sets(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings (dotted key, YAML value) as overrides; a malformed one is refused."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SystemExit(f"--set {item!r}: want KEY=VALUE (a dotted config key, a YAML value)")
        out[key.strip()] = yaml.safe_load(value)
    return out


def run(tree: Path, runs: Path, envs: int, workers: int, seconds: float, config: Path) -> dict[str, float]:
    run_dir = runs / f"r{time.monotonic_ns()}"
    cmd = [PY, "-m", "learner", "--local", "--envs", str(envs), "--workers", str(workers), "--stage1-only",
           "--config", str(config), "--run-id", run_dir.name, "--runs-dir", str(runs),
           "--quiet", "--max-minutes", str(seconds / 60)]
    if (tree / "learner" / "tensorboard.py").exists():
        cmd.append("--no-tensorboard")
    env = dict(os.environ, PYTHONPATH=str(tree))
    import psutil
    t0, t0_wall = time.monotonic(), time.time()
    proc = subprocess.Popen(cmd, cwd=tree, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    samples: list[tuple[float, float]] = []  # (seconds since start, CPU seconds of the process tree)
    ps = psutil.Process(proc.pid)
    while proc.poll() is None:
        try:
            tree_procs = [ps, *ps.children(recursive=True)]
            cpu = 0.0
            for p in tree_procs:
                try:
                    c = p.cpu_times()
                    cpu += c.user + c.system
                except psutil.NoSuchProcess:
                    pass
            samples.append((time.monotonic() - t0, cpu))
        except psutil.NoSuchProcess:
            break
        time.sleep(0.25)
    if proc.wait(timeout=seconds + 180) != 0:
        raise RuntimeError(f"{tree}: learner exited with {proc.returncode}")
    all_rows = read_rows(run_dir / "metrics.jsonl", missing_ok=False)
    rows = [r for r in all_rows if r["wall_s"] >= 0.2 * seconds]
    if len(rows) < 2 or len(samples) < 2:
        return {"rate": float("nan"), "update_s": float("nan"), "cpu_us": float("nan")}
    rate = sum(r["samples_ingested"] for r in rows[1:]) / (rows[-1]["wall_s"] - rows[0]["wall_s"])
    # CPU of the whole tree between the first and last counted update (start-up excluded).
    # metrics' wall_s counts from LearnerCore's start, which writes config.yaml: its mtime
    # places wall_s on this clock (to the 0.25 s sampling period, alike for both trees)
    off = (run_dir / "config.yaml").stat().st_mtime - t0_wall

    def cpu_at(t: float) -> float:
        best = min(samples, key=lambda x: abs(x[0] - off - t))
        return best[1]
    cpu = cpu_at(rows[-1]["wall_s"]) - cpu_at(rows[0]["wall_s"])
    steps = rows[-1]["env_steps"] - rows[0]["env_steps"]
    return {"rate": rate, "update_s": statistics.mean(r["update_s"] for r in rows),
            "cpu_us": 1e6 * cpu / max(1, steps)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default="aca256a", help="git revision to compare against (default: %(default)s)")
    ap.add_argument("--config", default="configs/paper.yaml", help="the trainer config, relative to each tree (default: %(default)s)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="compare --config with these keys set against --config as it is, in this tree (repeatable)")
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--workers", default="1,2", help="comma list of worker counts (default: %(default)s)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    sets = parse_sets(args.sets)
    if not (ROOT / args.config).is_file():
        raise SystemExit(f"--config {args.config}: no such file in {ROOT}")
    against = f"{args.config} with {', '.join(args.sets)}" if sets else args.baseline
    lines = [f"bench_e2e: this tree vs {against}, stage 1, {args.envs} envs, {args.seconds:.0f} s per run, "
             f"{args.rounds} interleaved rounds, {os.cpu_count()} cpus, load avg at start {_load()}"]
    print(lines[0], flush=True)
    with tempfile.TemporaryDirectory(prefix="bench_e2e_") as d:
        tmp = Path(d)
        if sets:   # one tree, two configs: "baseline" is --config as it is, "this" the config with the keys set
            changed = tmp / "set.yaml"
            changed.write_text(yaml.safe_dump(apply_overrides(yaml.safe_load((ROOT / args.config).read_text()), sets)))
            arms = {"baseline": (ROOT, ROOT / args.config), "this": (ROOT, changed)}
        else:
            base = tmp / "base"
            export(args.baseline, base)
            arms = {"baseline": (base, base / args.config), "this": (ROOT, ROOT / args.config)}
        for w in [int(x) for x in args.workers.split(",")]:
            got: dict[str, list[dict[str, float]]] = {k: [] for k in arms}
            for r in range(args.rounds):
                for k in (list(arms) if r % 2 == 0 else list(arms)[::-1]):
                    res = run(arms[k][0], tmp / "runs", args.envs, w, args.seconds, config=arms[k][1])
                    got[k].append(res)
                    print(f"  workers {w} round {r} {k:<8}: {res['rate']:7.0f} env steps/s, mean update "
                          f"{res['update_s']:.2f} s, {res['cpu_us']:.0f} CPU us per env step (load {_load()})",
                          flush=True)
            med = {k: statistics.median(x["rate"] for x in v) for k, v in got.items()}
            upd = {k: statistics.median(x["update_s"] for x in v) for k, v in got.items()}
            cpu = {k: statistics.median(x["cpu_us"] for x in v) for k, v in got.items()}
            ncpu = os.cpu_count() or 1
            lines.append(f"workers {w}: baseline {med['baseline']:7.0f} env steps/s (update {upd['baseline']:.2f} s), "
                         f"this {med['this']:7.0f} (update {upd['this']:.2f} s): x{med['this'] / med['baseline']:.2f}")
            lines.append(f"           CPU per env step (learner + workers, start-up excluded): baseline "
                         f"{cpu['baseline']:.0f} us, this {cpu['this']:.0f} us: x{cpu['baseline'] / cpu['this']:.2f} "
                         f"less work; {ncpu} idle cores at that cost: {ncpu * 1e6 / cpu['baseline']:.0f} vs "
                         f"{ncpu * 1e6 / cpu['this']:.0f} env steps/s at most")
    lines.append(f"load avg at end {_load()}")
    print("\n".join(lines))
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
