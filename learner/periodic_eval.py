"""Evaluate the policy while it trains, without holding training up.

Every ``evaluation.every_steps`` env steps (from stage ``evaluation.from_stage`` on), the learner
hands its current policies to one spawned evaluator process. That process runs at a lower
priority (``nice``), so on a busy machine it takes only CPU time training leaves over, and it
plays ``evaluation.episodes`` deterministic episodes of ``evaluation.layout`` (fixed) through
`minesar.eval.run_episodes`, the harness ``python -m minesar.eval`` uses. It saves the policies
it evaluated to ``runs/NAME/evals/v<version>/`` (a policy folder that ``minesar.eval`` and
``deploy.export`` take), so the first good one is a file, not only a number.

Results come back to the learner and go into the next metrics line (``eval/*`` keys, and so
TensorBoard): ``eval/success_rate`` with the env step, policy version and training wall clock of
the weights it measured. An evaluation due while the last one still runs waits for it (none
piles up; ``eval/deferred`` counts the updates it waited). An evaluation still running when the
run stops is not recorded.
"""
from __future__ import annotations

import logging
import multiprocessing as mp
import os
import queue
import time
from pathlib import Path
from typing import Any, Mapping

log = logging.getLogger("minesar.learner")

NICE = 10  # the evaluator's priority below the learner's and the actors'


def _evaluator_main(jobs: Any, results: Any, layout: str, episodes: int, seed: int, out_dir: str,
                    uav_history_steps: tuple[int, ...] = (0,)) -> None:
    import signal

    import torch
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the learner decides when to stop
    torch.set_num_threads(1)
    try:
        os.nice(NICE)
    except OSError:  # pragma: no cover - not allowed here: run at the same priority
        pass
    from minesar.eval import run_episodes, summarize
    from minesar.nn.policy import Policy, save_policy_state
    from minesar.sim.env_config import EnvConfig
    # the fixed layout, observed as the run observes it (the UAV's stacked frames)
    env = EnvConfig(layout=layout, uav_history_steps=list(uav_history_steps)).validate()
    while True:
        job = jobs.get()
        if job is None:
            return
        t0 = time.monotonic()
        states: Mapping[str, Any] = job["policies"]
        policies = {a: Policy.from_state(st, a, source=f"policy v{job['version']}[{a}]") for a, st in states.items()}
        res = summarize(run_episodes(policies, env, job["stage"], [seed + i for i in range(episodes)]))
        folder = Path(out_dir) / f"v{job['version']:06d}"
        for a, st in states.items():
            save_policy_state(folder / f"{a}.pt", st)
        results.put({**{k: job[k] for k in ("version", "env_steps", "wall_s", "stage")}, **res,
                     "eval_s": time.monotonic() - t0, "policies": str(folder)})


class PeriodicEvaluator:
    """The learner's side: `due`/`submit` after an update, `poll` for finished results."""

    def __init__(self, every_steps: int, episodes: int, layout: str, seed: int, from_stage: int,
                 run_dir: str | Path, start_steps: int = 0, uav_history_steps: tuple[int, ...] = (0,)) -> None:
        if every_steps < 1:
            raise ValueError(f"evaluation.every_steps: must be >= 1 to evaluate, got {every_steps}")
        self.every_steps, self.from_stage = int(every_steps), int(from_stage)
        self.next_at = (int(start_steps) // self.every_steps + 1) * self.every_steps
        self.busy = False
        self.deferred = 0
        self.done = 0
        ctx = mp.get_context("spawn")
        self._jobs, self._results = ctx.Queue(), ctx.Queue()
        self.proc = ctx.Process(target=_evaluator_main, name="minesar-evaluator", daemon=True,
                                args=(self._jobs, self._results, layout, episodes, seed,
                                      str(Path(run_dir) / "evals"), tuple(uav_history_steps)))
        self.proc.start()

    def due(self, env_steps: int, stage: int) -> bool:
        return stage >= self.from_stage and env_steps >= self.next_at

    def submit(self, policies: Mapping[str, Any], version: int, env_steps: int, wall_s: float, stage: int) -> bool:
        """Hand these policies over if the evaluator is free (else count the wait); True if sent."""
        if self.busy or not self.proc.is_alive():
            self.deferred += 1
            return False
        self._jobs.put({"policies": dict(policies), "version": int(version), "env_steps": int(env_steps),
                        "wall_s": float(wall_s), "stage": int(stage)})
        self.busy = True
        self.next_at = (int(env_steps) // self.every_steps + 1) * self.every_steps
        return True

    def poll(self) -> dict[str, Any]:
        """The finished evaluation as ``eval/*`` metrics (empty if none finished since)."""
        try:
            r = self._results.get_nowait()
        except queue.Empty:
            if self.busy and not self.proc.is_alive():
                log.warning("the evaluator process died (exit %s); no more periodic evaluations",
                            self.proc.exitcode)
                self.busy = False
            return {}
        self.busy = False
        self.done += 1
        lo, hi = r["ci95"]
        return {"eval/success_rate": r["success_rate"], "eval/ci95_low": lo, "eval/ci95_high": hi,
                "eval/uav_arrival_rate": r["uav_arrival_rate"], "eval/collision_rate": r["collision_rate"],
                "eval/timeout_rate": r["timeout_rate"], "eval/episodes": r["episodes"],
                "eval/env_steps": r["env_steps"], "eval/version": r["version"], "eval/wall_s": round(r["wall_s"], 2),
                "eval/stage": r["stage"], "eval/eval_s": round(r["eval_s"], 2), "eval/deferred": self.deferred,
                "eval/policies": r["policies"]}

    def close(self, timeout: float = 5.0) -> None:
        try:
            self._jobs.put(None)
        except (OSError, ValueError):  # pragma: no cover - queue already closed
            pass
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.terminate()
        for q in (self._jobs, self._results):
            q.cancel_join_thread()
            q.close()
