"""Counting (and logging once) the messages a receiver drops."""
from __future__ import annotations

import logging
import threading
from collections import Counter

from minesar.wire.errors import WireError

_log = logging.getLogger("minesar.wire")

OTHER_SENDER = "<other>"
UNKNOWN_SENDER = "<unknown>"


class DropCounter:
    """Thread-safe drop counts per reason and per (sender, reason).

    The first drop of each (sender, reason) is logged at WARNING through ``logger``;
    later ones are only counted. Distinct senders are capped at ``max_senders``
    (the rest are counted under ``"<other>"``) so a flood of forged ids cannot grow
    memory without bound. Zenoh callbacks run on Zenoh's threads: `drop` may be
    called from any thread.
    """

    def __init__(self, logger: logging.Logger | None = None, max_senders: int = 1024) -> None:
        self._log = logger or _log
        self._max_senders = max_senders
        self._lock = threading.Lock()
        self._by_reason: Counter[str] = Counter()
        self._by_sender: dict[str, Counter[str]] = {}
        self._logged: set[tuple[str, str]] = set()

    def drop(self, reason: str, sender: str | None = None, detail: str = "") -> None:
        s = UNKNOWN_SENDER if sender is None else str(sender)[:80]
        with self._lock:
            self._by_reason[reason] += 1
            if s not in self._by_sender and len(self._by_sender) >= self._max_senders:
                s = OTHER_SENDER
            self._by_sender.setdefault(s, Counter())[reason] += 1
            first = (s, reason) not in self._logged
            if first:
                self._logged.add((s, reason))
        if first:
            self._log.warning("dropped message from %s: %s%s (further drops of this kind are only counted)",
                              s, reason, f" ({detail[:200]})" if detail else "")

    def record(self, err: WireError, sender: str | None = None) -> None:
        """Count a `WireError` raised by a decoder."""
        self.drop(err.reason, sender, err.detail)

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self._by_reason.values())

    def count(self, reason: str | None = None, sender: str | None = None) -> int:
        with self._lock:
            if sender is None:
                return sum(self._by_reason.values()) if reason is None else self._by_reason.get(reason, 0)
            c = self._by_sender.get(sender, Counter())
            return sum(c.values()) if reason is None else c.get(reason, 0)

    def snapshot(self) -> dict:
        """``{"total": n, "by_reason": {reason: n}, "by_sender": {sender: {reason: n}}}`` (a copy)."""
        with self._lock:
            return {
                "total": sum(self._by_reason.values()),
                "by_reason": dict(self._by_reason),
                "by_sender": {s: dict(c) for s, c in self._by_sender.items()},
            }

    def flat(self, prefix: str = "wire/dropped") -> dict[str, int]:
        """Flat metrics: ``{prefix: total, prefix/<reason>: n}`` (for metrics.jsonl)."""
        snap = self.snapshot()
        out = {prefix: snap["total"]}
        out.update({f"{prefix}/{r}": n for r, n in sorted(snap["by_reason"].items())})
        return out
