"""In-process training: envs in worker processes on this machine, one learner.

Workers (multiprocessing, spawn) each run a `minesar.collector.Collector` over K envs
with batched single-thread torch inference and send segments through a bounded queue;
the learner process runs `LearnerCore`. Collection and updates overlap (a worker keeps
stepping with the weights it has while the learner updates), exactly as the Zenoh
actors do; segments more than ``max_policy_lag`` versions old are dropped.
"""
from __future__ import annotations

import logging
import multiprocessing as mp
import queue
import signal
import time
from typing import Any, Callable

from learner.config import TrainerConfig
from learner.core import LearnerCore
from learner.progress import ProgressPrinter
from minesar.sim.env_config import EnvConfig

log = logging.getLogger("minesar.learner")


def _worker(worker_id: int, env: EnvConfig, num_envs: int, seed: int, horizon: int, weights_q: mp.Queue,
            results_q: mp.Queue, stop: Any) -> None:
    import torch
    torch.set_num_threads(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop
    from minesar.collector import Collector
    col = Collector(env, num_envs=num_envs, stage=1, seed=seed)
    msg = None
    while msg is None and not stop.is_set():
        try:
            msg = weights_q.get(timeout=0.5)
        except queue.Empty:
            continue
    while not stop.is_set():
        # take the newest weights waiting, if any
        while True:
            try:
                msg = weights_q.get_nowait()
            except queue.Empty:
                break
        if msg is not None:
            col.set_weights(msg["policies"], msg["version"], msg["stage"])
            msg = None
        before = col.env_steps
        segs, stats = col.collect(horizon)
        item = (worker_id, segs, stats, col.env_steps - before)
        while not stop.is_set():
            try:
                results_q.put(item, timeout=0.5)
                break
            except queue.Full:
                continue


class LocalTrainer:
    def __init__(self, cfg: TrainerConfig, run_dir: str, num_envs: int, workers: int,
                 resume: bool = False, quiet: bool = False, device: str = "cpu", tensorboard: bool = True) -> None:
        """Envs of ``cfg.env`` (layout, randomisation, vehicle) in ``workers`` processes."""
        if workers < 1 or num_envs < 1:
            raise ValueError(f"--workers ({workers}) and --envs ({num_envs}) must be >= 1")
        if num_envs < workers:
            raise ValueError(f"--envs {num_envs} must be >= --workers {workers}")
        self.cfg, self.env, self.num_envs, self.workers = cfg, cfg.env, num_envs, workers
        self.core = LearnerCore(cfg, run_dir, resume=resume, meta={**cfg.env.flags(), "envs": num_envs},
                                env={**cfg.env.provenance(), "envs": num_envs, "workers": workers},
                                device=device, tensorboard=tensorboard)
        self.ctx = mp.get_context("spawn")
        self.stop = self.ctx.Event()
        self.results_q: mp.Queue = self.ctx.Queue(maxsize=2 * workers)
        self.procs: list[Any] = []
        self.weights_qs: list[mp.Queue] = []
        self.horizon = min(cfg.agents[a].time_horizon for a in cfg.agents)
        self.progress = ProgressPrinter(quiet=quiet)
        self._interrupted = False

    def _spawn(self, i: int) -> None:
        per = self.num_envs // self.workers + (1 if i < self.num_envs % self.workers else 0)
        wq = self.ctx.Queue()
        seed = self.cfg.seed * 100003 + i * 1009 + self.core.counters["updates"] * 7
        p = self.ctx.Process(target=_worker, name=f"minesar-worker-{i}",
                             args=(i, self.env, per, seed, self.horizon, wq, self.results_q, self.stop),
                             daemon=True)
        p.start()
        if i < len(self.procs):
            self.procs[i], self.weights_qs[i] = p, wq
        else:
            self.procs.append(p)
            self.weights_qs.append(wq)
        wq.put(self._weights_msg())

    def _weights_msg(self) -> dict[str, Any]:
        return {"policies": self.core.policy_states(), "version": self.core.version, "stage": self.core.stage}

    def _broadcast(self) -> None:
        msg = self._weights_msg()
        for wq in self.weights_qs:
            wq.put(msg)

    def _on_signal(self, signum, frame) -> None:  # noqa: ARG002
        self._interrupted = True

    def run(self, max_wall_s: float | None = None,
            until: Callable[[dict[str, Any]], bool] | None = None) -> dict[str, Any]:
        """Train until max_steps (or max_wall_s, or ``until(metrics)`` is true after an update,
        or SIGINT/SIGTERM); always leaves a checkpoint."""
        old_int = signal.signal(signal.SIGINT, self._on_signal)
        old_term = signal.signal(signal.SIGTERM, self._on_signal)
        core = self.core
        t_start = time.monotonic()
        last: dict[str, Any] = {}
        try:
            for i in range(self.workers):
                self._spawn(i)
            while not core.done() and not self._interrupted:
                if max_wall_s is not None and time.monotonic() - t_start > max_wall_s:
                    break
                try:
                    wid, segs, stats, _ = self.results_q.get(timeout=1.0)
                except queue.Empty:
                    self._restart_dead()
                    continue
                stage_seen = core.stage
                core.add_episodes(stats)
                for s in segs:
                    core.add_segment(s, actor_id=f"worker-{wid}")
                m = core.after_ingest(stage_seen, self._broadcast, self.progress,
                                      alive=lambda: sum(p.is_alive() for p in self.procs))
                if m is not None:
                    last = m
                    if until is not None and until(last):
                        break
        finally:
            self.stop.set()
            core.save_checkpoint()
            core.close()
            for p in self.procs:
                p.join(timeout=5)
                if p.is_alive():
                    p.terminate()
            # weights nobody will read must not hold the interpreter at exit
            for q in (*self.weights_qs, self.results_q):
                q.cancel_join_thread()
                q.close()
            signal.signal(signal.SIGINT, old_int)
            signal.signal(signal.SIGTERM, old_term)
            self.progress.close()
        return last

    def _restart_dead(self) -> None:
        for i, p in enumerate(self.procs):
            if not p.is_alive() and not self.stop.is_set():
                log.warning("worker %d died (exit %s); restarting", i, p.exitcode)
                self._spawn(i)
