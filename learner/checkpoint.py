"""Full training checkpoints: trainers, stage controller, counters, RNG states, config.

A checkpoint is a plain dict saved with ``torch.save`` (numpy arrays carried as tensors,
see ``minesar.nn.serialize``) and loaded with ``weights_only=True``; tensors round-trip
bit-identically. Files are written atomically (temp file + fsync + rename), so a crash
never leaves a half-written ``latest.pt``.

Layout of ``<run>/checkpoints/``: ``latest.pt`` after every save, plus
``ckpt-<update:08d>.pt`` every ``every`` updates, of which the newest ``keep`` are kept.

Resume survives damage (`CheckpointManager.load_for_resume`): a ``latest.pt`` that is
truncated, corrupt or not a checkpoint is passed over for the newest readable numbered
one, with a warning naming both files and the env steps lost (the last metrics line's
count minus the fallback's); when none is readable, one ``ValueError`` line lists them.
"""
from __future__ import annotations

import logging
import random
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from learner.config import TrainerConfig, config_to_dict
from learner.ppo import AgentTrainer
from learner.stage import StageController
from minesar.metrics import MetricsError, read_rows
from minesar.nn.serialize import atomic_torch_save, from_safe, safe_torch_load, to_safe

CHECKPOINT_FORMAT_VERSION = 1
LATEST = "latest.pt"
_REQUIRED = ("trainers", "stage", "counters", "rng", "config")
log = logging.getLogger("minesar.learner")


def capture_rng() -> dict[str, Any]:
    return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}


def restore_rng(state: Mapping[str, Any]) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])


def make_checkpoint(
    trainers: Mapping[str, AgentTrainer],
    stage: StageController,
    counters: Mapping[str, Any],
    config: TrainerConfig,
) -> dict[str, Any]:
    """The checkpoint dict (in memory). ``counters``: plain numbers the driver keeps
    (env steps per agent, update count, ...), returned as-is by ``restore_checkpoint``."""
    return {
        "format_version": CHECKPOINT_FORMAT_VERSION,
        "trainers": {name: t.state_dict() for name, t in trainers.items()},
        "stage": stage.state_dict(),
        "counters": dict(counters),
        "rng": capture_rng(),
        "config": config_to_dict(config),
    }


def restore_checkpoint(
    ckpt: Mapping[str, Any],
    trainers: Mapping[str, AgentTrainer],
    stage: StageController,
    rng: bool = True,
) -> dict[str, Any]:
    """Load a checkpoint dict into live objects; returns its counters."""
    missing = sorted(set(trainers) - set(ckpt["trainers"]))
    if missing:
        raise ValueError(f"checkpoint has no trainer for {missing}")
    for name, trainer in trainers.items():
        trainer.load_state_dict(ckpt["trainers"][name])
    stage.load_state_dict(ckpt["stage"])
    if rng:
        restore_rng(ckpt["rng"])
    return dict(ckpt["counters"])


def save_checkpoint(path: str | Path, ckpt: Mapping[str, Any]) -> Path:
    return atomic_torch_save(to_safe(dict(ckpt)), path)


def _one_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0][:160] if text else ''}"


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint file; ``ValueError`` (one line) for a damaged or foreign one."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        ckpt = from_safe(safe_torch_load(path))
    except Exception as e:  # truncated zip, corrupt pickle, unsafe content, ...
        raise ValueError(f"{path}: not a readable checkpoint ({_one_line(e)})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format_version") != CHECKPOINT_FORMAT_VERSION:
        got = ckpt.get("format_version") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ValueError(f"{path}: checkpoint format_version {got!r}, this code reads {CHECKPOINT_FORMAT_VERSION}")
    missing = [k for k in _REQUIRED if k not in ckpt]
    if missing or not isinstance(ckpt.get("counters"), dict):
        raise ValueError(f"{path}: not a complete checkpoint (missing {missing or ['counters']})")
    return ckpt


def last_metrics_env_steps(metrics_path: str | Path) -> int | None:
    """``env_steps`` of the last whole row of a metrics.jsonl (None if there is none or the file
    is damaged: it only words the warning of a resume that fell back)."""
    try:
        rows = read_rows(metrics_path)
    except (MetricsError, OSError):
        return None
    for row in reversed(rows):
        try:
            return int(row["env_steps"])
        except (ValueError, KeyError, TypeError):
            continue
    return None


class CheckpointManager:
    """``latest.pt`` on every save; a numbered file every ``every`` updates, newest ``keep`` kept."""

    def __init__(self, directory: str | Path, every: int = 50, keep: int = 5) -> None:
        if every < 1 or keep < 1:
            raise ValueError(f"CheckpointManager: every={every} and keep={keep} must be >= 1")
        self.directory = Path(directory)
        self.every = int(every)
        self.keep = int(keep)

    @property
    def latest_path(self) -> Path:
        return self.directory / LATEST

    def numbered(self) -> list[Path]:
        """Numbered checkpoints, oldest first."""
        return sorted(self.directory.glob("ckpt-*.pt"))

    def save(self, ckpt: Mapping[str, Any], update: int) -> Path:
        """Write ``latest.pt`` (and ``ckpt-<update>.pt`` when ``update % every == 0``)."""
        save_checkpoint(self.latest_path, ckpt)
        if update % self.every == 0:
            save_checkpoint(self.directory / f"ckpt-{update:08d}.pt", ckpt)
            for old in self.numbered()[: -self.keep]:
                old.unlink(missing_ok=True)
        return self.latest_path

    def load_latest(self) -> dict[str, Any] | None:
        return load_checkpoint(self.latest_path) if self.latest_path.is_file() else None

    def load_for_resume(self, metrics_path: str | Path | None = None) -> tuple[dict[str, Any], Path, str | None]:
        """``(checkpoint, its path, warning or None)``: ``latest.pt``, or, when it is missing
        or damaged, the newest readable numbered checkpoint. ``FileNotFoundError`` when there
        is no checkpoint at all, a one-line ``ValueError`` when none is readable."""
        candidates = ([self.latest_path] if self.latest_path.is_file() else []) + self.numbered()[::-1]
        if not candidates:
            raise FileNotFoundError(f"--resume: no checkpoint in {self.directory}")
        problems: list[str] = []
        for path in candidates:
            try:
                ck = load_checkpoint(path)
            except ValueError as e:
                problems.append(f"{path.name} ({str(e).split(': ', 1)[-1]})")
                continue
            if path == self.latest_path:
                return ck, path, None
            steps = int(ck["counters"].get("env_steps", 0))
            last = last_metrics_env_steps(metrics_path) if metrics_path else None
            lost = "unknown" if last is None else str(max(0, last - steps))
            what = (f"{self.latest_path.name} unreadable: {problems[0]}" if problems
                    else f"no {self.latest_path.name}")
            if len(problems) > 1:
                what += f"; also unreadable: {', '.join(problems[1:])}"
            warning = (f"--resume: {what}; resuming from {path} at env step {steps}; "
                       f"env steps lost: {lost} (the last metrics line had {last if last is not None else 'none'})")
            log.warning("%s", warning)
            return ck, path, warning
        raise ValueError(f"--resume: no readable checkpoint in {self.directory}: {'; '.join(problems)}")
