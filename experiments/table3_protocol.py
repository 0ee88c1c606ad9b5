"""Names shared by the Table III experiments (``run_table3`` runs it, ``table3`` tabulates it,
``plot_table3`` draws it): the methods, the worlds and their complex counterparts, and how the
files in docs/results/table3/ are named. One place, so the three cannot drift apart.

Files, for a run NAME = METHOD-WORLD-sSEED (e.g. ``icm-original-s0``):
  NAME.metrics.jsonl          the run's metrics.jsonl (one row per update / 4096 SAC steps)
  NAME.run.json               what ran: command, budget, env steps, wall clock, stage reached
  NAME.LAYOUT.stageK.json     a ``python -m minesar.eval --json`` result (K = 1: UAV alone,
                              success = UAV arrival; K = 2: the task, success = UGV at victim)
"""
from __future__ import annotations

import re
from dataclasses import dataclass


@dataclass(frozen=True)
class Method:
    key: str
    label: str                 # the row name in Table III
    kind: str                  # "learner" (python -m learner --local) or "sac" (experiments.train_sac)
    flags: tuple[str, ...]     # extra learner flags
    stages: tuple[int, ...]    # evaluations: 1 = UAV alone, 2 = the two-agent task
    default_seeds: int
    note: str                  # what the row means, for the table's legend


METHODS: dict[str, Method] = {m.key: m for m in (
    Method("icm", "PPO2-ICM, two-stage (Algorithm 1)", "learner", (), (1, 2), 3,
           "the paper's method: UAV first, UGV once 50 windows of 10k steps average >= 5000"),
    Method("noicm", "PPO2 without ICM, two-stage", "learner", ("--no-curiosity",), (1, 2), 3,
           "the same with the curiosity module off for both agents"),
    Method("sac", "SAC (stage 1, UAV only)", "sac", (), (1,), 1,
           "Stable-Baselines3 SAC on the stage-1 Gymnasium task, as in the paper: UAV only, no UGV policy"),
    Method("single", "PPO2-ICM, simultaneous (one stage)", "learner", ("--single-stage",), (1, 2), 1,
           "both agents train from the first step (--single-stage), the paper's multi-stage ablation"),
)}

# world trained on -> its complex counterpart (never trained on); docs/world.md
COUNTERPART: dict[str, str] = {"original": "complex", "hard": "hard-complex"}
WORLDS: tuple[str, ...] = tuple(COUNTERPART)

_RUN = re.compile(r"^(?P<method>[a-z0-9]+)-(?P<world>[a-z0-9-]+?)-s(?P<seed>\d+)$")


def run_name(method: str, world: str, seed: int) -> str:
    return f"{method}-{world}-s{seed}"


def parse_run_name(name: str) -> tuple[str, str, int]:
    """(method, world, seed) of a run name; ValueError for anything else."""
    m = _RUN.match(name)
    if not m or m["method"] not in METHODS:
        raise ValueError(f"not a Table III run name (METHOD-WORLD-sSEED): {name!r}")
    return m["method"], m["world"], int(m["seed"])


def eval_name(run: str, layout: str, stage: int) -> str:
    return f"{run}.{layout}.stage{stage}.json"


def metrics_name(run: str) -> str:
    return f"{run}.metrics.jsonl"


def summary_name(run: str) -> str:
    return f"{run}.run.json"
