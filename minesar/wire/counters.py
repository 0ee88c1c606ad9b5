"""Counting the messages a receiver drops, with logging bounded per reason and time."""
from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from typing import Callable

from minesar.wire.errors import WireError

_log = logging.getLogger("minesar.wire")

OTHER_SENDER = "<other>"
UNKNOWN_SENDER = "<unknown>"


class DropCounter:
    """Thread-safe drop counts per reason and per (sender, reason), with logs bounded in size.

    Logging is rate-limited per reason, across senders: at most ``log_per_window`` WARNING
    lines per reason per ``window_s`` (3 per minute), whoever sends, then a summary line per
    window in which anything was dropped (counts by reason and distinct senders). Logging once
    per new sender, as before, let a flood of forged ids choose the log's size (267 lines in
    one flood of issue 18). Distinct senders are capped at ``max_senders`` (the rest are
    counted under ``"<other>"``) so forged ids cannot grow memory either. Reasons come from
    this code (`WireError` keys), never from a peer. Zenoh callbacks run on Zenoh's threads:
    `drop` may be called from any thread. Call `maybe_summary` now and then (the learner's
    main loop does) so the last window's summary is written even when drops stop.
    """

    def __init__(self, logger: logging.Logger | None = None, max_senders: int = 1024, *,
                 log_per_window: int = 3, window_s: float = 60.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._log = logger or _log
        self._max_senders = max_senders
        self._log_per_window = log_per_window
        self._window_s = window_s
        self._clock = clock
        self._lock = threading.Lock()
        self._by_reason: Counter[str] = Counter()
        self._by_sender: dict[str, Counter[str]] = {}
        self._window_start = clock()
        self._window: Counter[str] = Counter()          # drops per reason in this window
        self._window_senders: dict[str, set[str]] = {}  # distinct senders per reason (capped)
        self.logged_lines = 0                            # WARNING lines written (tests, metrics)
        self.suppressed = 0                              # drops not logged on their own line

    def drop(self, reason: str, sender: str | None = None, detail: str = "") -> None:
        s = UNKNOWN_SENDER if sender is None else str(sender)[:80]
        summary = None
        with self._lock:
            summary = self._roll(self._clock())
            self._by_reason[reason] += 1
            if s not in self._by_sender and len(self._by_sender) >= self._max_senders:
                s = OTHER_SENDER
            self._by_sender.setdefault(s, Counter())[reason] += 1
            self._window[reason] += 1
            senders = self._window_senders.setdefault(reason, set())
            if len(senders) < self._max_senders:
                senders.add(s)
            log_it = self._window[reason] <= self._log_per_window
            if log_it:
                self.logged_lines += 1
            else:
                self.suppressed += 1
        if summary:
            self._log.warning("%s", summary)
        if log_it:
            last = self._window[reason] == self._log_per_window
            self._log.warning("dropped message from %s: %s%s%s", s, reason,
                              f" ({detail[:200]})" if detail else "",
                              f" (further drops of this reason within {self._window_s:g} s are only counted "
                              "and summed up)" if last else "")

    def _roll(self, now: float) -> str | None:
        """Close the window if it is over; the summary line of what it dropped (lock held)."""
        if now - self._window_start < self._window_s:
            return None
        text = None
        if self._window:
            parts = ", ".join(f"{r} {n} ({len(self._window_senders.get(r, ()))}"
                              f"{'+' if len(self._window_senders.get(r, ())) >= self._max_senders else ''} senders)"
                              for r, n in self._window.most_common())
            text = (f"dropped in the last {now - self._window_start:.0f} s: {parts}; "
                    f"{sum(self._by_reason.values())} since start")
            self.logged_lines += 1
        self._window_start = now
        self._window = Counter()
        self._window_senders = {}
        return text

    def maybe_summary(self) -> None:
        """Write the summary of a finished window that had drops (cheap when it has not ended)."""
        with self._lock:
            summary = self._roll(self._clock())
        if summary:
            self._log.warning("%s", summary)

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


class LineBudget:
    """At most ``per_window`` log lines per ``window_s`` for one kind of event (e.g. actors
    joining), whatever their rate; `allow` says whether this one may be logged, and the count of
    those that were not is returned once per window by `take_suppressed` (for a summary line)."""

    def __init__(self, per_window: int = 20, window_s: float = 60.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._per_window, self._window_s, self._clock = per_window, window_s, clock
        self._lock = threading.Lock()
        self._start = clock()
        self._used = 0
        self._suppressed = 0

    def allow(self) -> bool:
        with self._lock:
            self._roll()
            self._used += 1
            if self._used <= self._per_window:
                return True
            self._suppressed += 1
            return False

    def _roll(self) -> None:
        now = self._clock()
        if now - self._start >= self._window_s:
            self._start, self._used = now, 0

    def take_suppressed(self) -> int:
        """Events not logged since the last call, once the window they fell in has ended."""
        with self._lock:
            self._roll()
            if self._used:  # the window is still open
                return 0
            n, self._suppressed = self._suppressed, 0
            return n
