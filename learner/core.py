"""The learner's state machine, independent of how experience arrives.

`LearnerCore` ingests segments (and the episodes they finished), decides when to
update, runs the PPO2-ICM update of every agent that trains in the current stage,
drives the stage controller, writes metrics.jsonl and checkpoints, and hands out
weights. The in-process driver (multiprocessing queues) and the Zenoh learner service
are thin transports around it, so both train identically.

Counting: ``env_steps`` counts env steps of the lead agent: UAV samples in stage 1,
UGV samples in stage 2 (the UGV acts on every stage-2 step until the episode ends,
while the UAV may stop early at the victim). The stage controller counts UAV steps.
"""
from __future__ import annotations

import logging
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

import numpy as np
import torch

from learner.checkpoint import CheckpointManager, make_checkpoint, restore_checkpoint
from learner.config import TrainerConfig, save_config
from learner.ppo import AgentTrainer
from learner.stage import StageController
from learner.memtrace import MemoryTrace
from learner.periodic_eval import PeriodicEvaluator
from learner.tensorboard import TensorBoardLog
from minesar.metrics import append_row
from minesar.nn.policy import save_policy
from minesar.segment import SEGMENT_ARRAYS, EpisodeStat, Segment
from minesar.sim.spec import AGENTS, stage_agents

log = logging.getLogger("minesar.learner")


@dataclass
class _AgentWindow:
    """Episode outcomes since the last update (for metrics)."""

    returns: list[float] = field(default_factory=list)
    arrived: int = 0
    collided: int = 0
    timeout: int = 0
    success: int = 0

    def add(self, e: EpisodeStat) -> None:
        self.returns.append(e.ret)
        self.arrived += e.arrived
        self.collided += e.collided
        self.timeout += e.timeout
        self.success += e.success

    def summary(self) -> dict[str, float]:
        n = len(self.returns)
        return {
            "episodes": n,
            "mean_return": float(np.mean(self.returns)) if n else float("nan"),
            "arrival_rate": self.arrived / n if n else float("nan"),
            "collision_rate": self.collided / n if n else float("nan"),
            "timeout_rate": self.timeout / n if n else float("nan"),
            "success_rate": self.success / n if n else float("nan"),
        }


class LearnerCore:
    def __init__(self, config: TrainerConfig, run_dir: str | Path, resume: bool = False,
                 meta: Mapping[str, Any] | None = None, device: str = "cpu", tensorboard: bool = True,
                 env: Mapping[str, Any] | None = None) -> None:
        """``device``: where the updates run ("cpu", "cuda", "cuda:1"; checked here so a
        wrong one fails before any process starts). ``tensorboard``: also write the metrics
        as TensorBoard events under the run folder when the package is installed."""
        self.device = check_device(device)
        self.cfg = config
        self.run_dir = Path(run_dir)
        self.meta = dict(meta or {})
        torch.manual_seed(config.seed)
        np.random.seed(config.seed)
        self.trainers = {a: AgentTrainer(a, config.agents[a], config, device=self.device) for a in AGENTS}
        s = config.stage
        self.stage_ctl = StageController(s.window, s.threshold, s.count if s.promote else 2**62, s.single_stage)
        self.ckpt = CheckpointManager(self.run_dir / "checkpoints", config.checkpoint_every, config.keep_checkpoints)
        self.counters: dict[str, Any] = {"env_steps": 0, "uav_steps": 0, "ugv_steps": 0, "version": 0,
                                         "updates": 0, "wall_s": 0.0, "episodes": 0}
        self.resume_note: dict[str, Any] = {}
        saved_buffers: Mapping[str, Any] = {}
        if resume:
            ck, ck_path, warning = self.ckpt.load_for_resume(self.run_dir / "metrics.jsonl")
            self.counters.update(restore_checkpoint(ck, self.trainers, self.stage_ctl))
            saved_buffers = ck.get("buffers") or {}
            # the first metrics line after a resume says where from (and what a fallback lost)
            self.resume_note = {"resumed_from": ck_path.name, **({"resume_warning": warning} if warning else {})}
            log.info("resumed %s at update %d, env step %d, stage %d (counter %d)", self.run_dir,
                     self.counters["updates"], self.counters["env_steps"], self.stage_ctl.stage, self.stage_ctl.counter)
        elif (self.run_dir / "checkpoints" / "latest.pt").exists():
            raise FileExistsError(f"run {self.run_dir} already has checkpoints: pass --resume or pick a new --run-id")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.provenance = run_provenance(config, env)
        save_config(config, self.run_dir / "config.yaml", provenance=self.provenance)
        self.metrics_path = self.run_dir / "metrics.jsonl"
        self.tb = TensorBoardLog(self.run_dir, enabled=tensorboard,
                                 purge_step=self.env_steps if resume else None)
        self._t0 = time.monotonic() - float(self.counters["wall_s"])
        self._last_update_t = time.monotonic()
        self._last_update_steps = self.counters["env_steps"]
        self.buffers: dict[str, list[Segment]] = {a: [] for a in AGENTS}
        self.buffered: dict[str, int] = {a: 0 for a in AGENTS}
        self._restore_buffers(saved_buffers)
        self.windows: dict[str, _AgentWindow] = {a: _AgentWindow() for a in AGENTS}
        self.ingest = {"samples": 0, "dropped_stale": 0, "dropped_stage": 0, "bytes": 0}
        self.lags: list[int] = []
        self.per_actor: dict[str, int] = defaultdict(int)
        self._pending_uav_returns: list[float] = list(saved_buffers.get("pending_uav_returns", []))
        self.memtrace = MemoryTrace.from_env()  # MINESAR_TRACEMALLOC=N: where memory goes, every N updates
        ev = config.evaluation
        self.evaluator = PeriodicEvaluator(ev.every_steps, ev.episodes, ev.layout, ev.seed, ev.from_stage,
                                           self.run_dir, start_steps=self.env_steps,
                                           uav_history_steps=tuple(config.env.uav_history_steps)) \
            if ev.every_steps else None

    # Samples are counted (env_steps, Algorithm 1) when they arrive, so samples buffered for the
    # next update are saved with the checkpoint and come back on resume: none is counted and lost.
    def _buffers_state(self) -> dict[str, Any]:
        return {"segments": {a: [{f: getattr(s, f) for f in SEGMENT_ARRAYS} | {
                    "agent": s.agent, "policy_version": s.policy_version, "stage": s.stage}
                    for s in self.buffers[a]] for a in AGENTS},
                "pending_uav_returns": list(self._pending_uav_returns)}

    def _restore_buffers(self, state: Mapping[str, Any]) -> None:
        for a, segs in (state.get("segments") or {}).items():
            for d in segs:
                seg = Segment(episodes=[], **d)
                self.buffers[a].append(seg)
                self.buffered[a] += len(seg)

    # ------------------------------------------------------------------ properties
    @property
    def stage(self) -> int:
        return self.stage_ctl.stage

    @property
    def version(self) -> int:
        return int(self.counters["version"])

    @property
    def env_steps(self) -> int:
        return int(self.counters["env_steps"])

    def training_agents(self) -> tuple[str, ...]:
        return stage_agents(self.stage)

    def done(self) -> bool:
        stop = self.cfg.stop_at_steps or self.cfg.max_steps
        return self.env_steps >= min(stop, self.cfg.max_steps)

    # ------------------------------------------------------------------ ingest
    def add_episodes(self, episodes: Iterable[EpisodeStat]) -> None:
        """Finished episodes: metrics, and the UAV's returns feed Algorithm 1."""
        uav_returns = []
        for e in episodes:
            self.windows[e.agent].add(e)
            self.counters["episodes"] += 1
            if e.agent == "uav":
                uav_returns.append(e.ret)
        if uav_returns and self.stage == 1:  # Algorithm 1 reads them in stage 1 only; kept after, they grow forever
            self._pending_uav_returns.extend(uav_returns)

    def add_segment(self, seg: Segment, actor_id: str = "local", nbytes: int = 0) -> bool:
        """Keep a segment for the next update; False when it is dropped (too stale, wrong stage)."""
        lag = self.version - seg.policy_version
        if lag > self.cfg.max_policy_lag:
            self.ingest["dropped_stale"] += len(seg)
            return False
        if seg.stage != self.stage or seg.agent not in self.training_agents():
            self.ingest["dropped_stage"] += len(seg)
            return False
        self.lags.append(lag)
        n = len(seg)
        self.buffers[seg.agent].append(seg)
        self.buffered[seg.agent] += n
        self.ingest["samples"] += n
        self.ingest["bytes"] += nbytes
        self.per_actor[actor_id] += n
        self.counters[f"{seg.agent}_steps"] += n
        lead = "uav" if self.stage == 1 else "ugv"
        if seg.agent == lead:
            self.counters["env_steps"] += n
        if seg.agent == "uav" and self.stage == 1:
            before = self.stage
            self.stage_ctl.observe(n, self._pending_uav_returns)
            self._pending_uav_returns = []
            if self.stage != before:
                log.info("stage 2 begins at env step %d", self.env_steps)
                for trainer in self.trainers.values():
                    trainer.begin_stage(self.stage)
        return True

    def ready(self) -> bool:
        return all(self.buffered[a] >= self.cfg.agents[a].buffer_size for a in self.training_agents())

    # ------------------------------------------------------------------ update
    def update(self, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Update every training agent on its buffer, bump the version, log and checkpoint.
        ``extra``: transport metrics (actors alive, drops) written into the same line."""
        stage_before = self.stage
        m: dict[str, Any] = {}
        t0 = time.monotonic()
        for a in self.training_agents():
            if not self.buffers[a]:
                continue
            stats = self.trainers[a].update(self.buffers[a], self.env_steps)
            for k, v in stats.items():
                m[f"{a}/{k}"] = v
            self.buffers[a], self.buffered[a] = [], 0
        # samples of an agent that does not train (e.g. UGV in stage 1) are never kept
        update_s = time.monotonic() - t0
        self.counters["version"] += 1
        self.counters["updates"] += 1
        now = time.monotonic()
        self.counters["wall_s"] = now - self._t0
        dt = max(1e-9, now - self._last_update_t)
        m.update({
            "update": self.counters["updates"], "version": self.version, "env_steps": self.env_steps,
            "uav_steps": self.counters["uav_steps"], "ugv_steps": self.counters["ugv_steps"],
            "wall_s": round(self.counters["wall_s"], 3), "stage": self.stage, "stage_at_update": stage_before,
            "stage_counter": self.stage_ctl.counter, "samples_per_s": (self.env_steps - self._last_update_steps) / dt,
            "update_s": update_s,
            "samples_ingested": self.ingest["samples"], "samples_dropped_stale": self.ingest["dropped_stale"],
            "samples_dropped_stage": self.ingest["dropped_stage"],
            "ingest_mb_per_s": self.ingest["bytes"] / dt / 1e6,
            "policy_lag_min": min(self.lags) if self.lags else 0, "policy_lag_max": max(self.lags) if self.lags else 0,
            "policy_lag_mean": float(np.mean(self.lags)) if self.lags else 0.0,
            "per_actor_samples": dict(self.per_actor),
        })
        m.update(self.meta)
        m.update(self.resume_note)
        self.resume_note = {}
        if self.provenance is not None:  # the first line this process writes says how the run is trained
            m["provenance"] = self.provenance
            self.provenance = None
        m.update(extra or {})
        if self.evaluator is not None:
            m.update(self.evaluator.poll())
            if self.evaluator.due(self.env_steps, self.stage):
                self.evaluator.submit(self.policy_states(), self.version, self.env_steps, self.counters["wall_s"],
                                      self.stage)
        for a in AGENTS:
            for k, v in self.windows[a].summary().items():
                m[f"{a}/{k}"] = v
            self.windows[a] = _AgentWindow()
        self.ingest = {"samples": 0, "dropped_stale": 0, "dropped_stage": 0, "bytes": 0}
        self.lags = []
        self.per_actor = defaultdict(int)
        self._last_update_t = now
        self._last_update_steps = self.env_steps
        append_row(self.metrics_path, m)
        self.tb.write(m, self.env_steps)  # a view of the same line; metrics.jsonl is the record
        self.save_checkpoint()
        self.memtrace.tick(self.counters["updates"])
        return m

    def after_ingest(self, stage_before: int, publish: Callable[[], None], progress: Any,
                     extra: Callable[[], Mapping[str, Any]] | None = None,
                     alive: Callable[[], int] | None = None) -> dict[str, Any] | None:
        """The second half of every transport's loop, once received data is in: a stage switch
        is published at once (actors' data of the old stage is dropped, so they must hear it
        now); full buffers are an update, whose weights are published and whose line is shown.
        Returns the update's metrics line, or None when no update ran."""
        if self.stage != stage_before:
            publish()
            progress.note(f"stage {self.stage} begins at env step {self.env_steps}")
        if not self.ready():
            return None
        m = self.update(extra=extra() if extra is not None else None)
        publish()
        progress.update(m, alive=alive() if alive is not None else None)
        return m

    def close(self) -> None:
        """Stop what the core started (the periodic evaluator)."""
        if self.evaluator is not None:
            self.evaluator.close()
            self.evaluator = None

    # ------------------------------------------------------------------ weights & checkpoints
    def policy_states(self) -> dict[str, dict[str, Any]]:
        return {a: self.trainers[a].policy_state(self.stage) for a in AGENTS}

    def save_checkpoint(self) -> Path:
        self.counters["wall_s"] = time.monotonic() - self._t0
        ck = make_checkpoint(self.trainers, self.stage_ctl, self.counters, self.cfg)
        # policies in the format minesar.nn reads, so evaluation/export need no learner code
        ck["policies"] = self.policy_states()
        ck["meta"] = dict(self.meta)
        ck["buffers"] = self._buffers_state()
        path = self.ckpt.save(ck, int(self.counters["updates"]))
        pol_dir = self.run_dir / "policies"
        for a in AGENTS:
            t = self.trainers[a]
            save_policy(pol_dir / f"{a}.pt", a, t.model, t.normalizer, policy_version=self.version,
                        stage=self.stage, run=str(self.run_dir.name), env_steps=self.env_steps)
        return path


def run_provenance(config: TrainerConfig, env: Mapping[str, Any] | None) -> dict[str, Any]:
    """Every option that changes training, in one place: env (layout, randomisation and its
    ranges), stage flags, curiosity per agent, seed, the command line and code versions."""
    import sys
    from minesar.provenance import versions
    s = config.stage
    return {
        "env": dict(env) if env is not None else {"layout": "set by each actor (see actor_status)"},
        "stage": {"single_stage": s.single_stage, "promote": s.promote, "window": s.window,
                  "threshold": s.threshold, "count": s.count},
        "curiosity_enabled": {a: c.curiosity_enabled for a, c in config.agents.items()},
        "seed": config.seed, "max_steps": config.max_steps, "stop_at_steps": config.stop_at_steps, "max_policy_lag": config.max_policy_lag,
        "argv": list(sys.argv), "versions": versions(),
    }


def check_device(device: str | torch.device) -> torch.device:
    """The torch device for updates; ValueError for a malformed or absent one."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as e:
        raise ValueError(f"--device {device!r}: {e}") from e
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"--device {device}: this torch has no usable CUDA device "
                             f"(torch {torch.__version__}, cuda build {torch.version.cuda})")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(f"--device {device}: only {torch.cuda.device_count()} CUDA device(s)")
    elif dev.type != "cpu":
        raise ValueError(f"--device {device}: only cpu and cuda[:N] are supported")
    return dev
