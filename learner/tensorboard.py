"""Every scalar of a metrics.jsonl line also as TensorBoard events, when ``tensorboard`` is installed.

Why: ML-Agents and SB3 users expect ``tensorboard --logdir runs`` to show a run's curves.
``metrics.jsonl`` stays the source of truth (plots, tests and the stage controller's
records read it); the events are a view of the same numbers, written under
``runs/NAME/`` so each run appears under its name. Nested maps (``per_actor_samples``)
become ``per_actor_samples/<actor>``; the x axis is env steps. Without the optional
``tensorboard`` package (extra ``tensorboard``) nothing is written and nothing fails.
"""
from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any, Iterator, Mapping

log = logging.getLogger("minesar.learner")


def available() -> bool:
    """True when TensorBoard's event writer can be imported."""
    try:
        import tensorboard  # noqa: F401
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
    except Exception:  # ImportError, or a broken install: never stop training for a view
        return False
    return True


def scalars(metrics: Mapping[str, Any], prefix: str = "") -> Iterator[tuple[str, float]]:
    """``(tag, value)`` for every finite number in ``metrics`` (bools as 0/1), nested maps flattened."""
    for k, v in metrics.items():
        tag = f"{prefix}{k}"
        if isinstance(v, Mapping):
            yield from scalars(v, tag + "/")
        elif isinstance(v, bool):
            yield tag, float(v)
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            f = float(v)
            if math.isfinite(f):
                yield tag, f
        elif hasattr(v, "item") and getattr(v, "ndim", 1) == 0:  # numpy scalars
            try:
                f = float(v.item())
            except (TypeError, ValueError):
                continue
            if math.isfinite(f):
                yield tag, f


class TensorBoardLog:
    """Writes metrics lines as scalars; a no-op when TensorBoard is absent or disabled."""

    def __init__(self, log_dir: str | Path, enabled: bool = True, purge_step: int | None = None) -> None:
        self.writer = None
        if not enabled or not available():
            return
        from torch.utils.tensorboard import SummaryWriter
        try:
            # purge_step: a resumed run drops events a crashed run wrote past its checkpoint
            self.writer = SummaryWriter(log_dir=str(log_dir), purge_step=purge_step)
        except Exception as e:  # unwritable folder: keep training, say so once
            log.warning("tensorboard: cannot write events under %s (%s); metrics.jsonl only", log_dir, e)

    @property
    def active(self) -> bool:
        return self.writer is not None

    def write(self, metrics: Mapping[str, Any], step: int) -> int:
        """Add every scalar of ``metrics`` at ``step``; returns how many were written."""
        if self.writer is None:
            return 0
        n = 0
        for tag, value in scalars(metrics):
            self.writer.add_scalar(tag, value, global_step=step)
            n += 1
        self.writer.flush()
        return n

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
