"""Where a long-running learner's memory goes, on demand (the soak saw its RSS grow).

``MINESAR_TRACEMALLOC=N`` turns on ``tracemalloc`` and, every N updates, logs the allocation
sites whose live Python memory grew most since the first report, with the RSS beside it: a
site that keeps growing is a leak in Python objects; RSS growing with no such site points at
the allocator or native code (torch, zenoh). Off (and free) unless the variable is set.
"""
from __future__ import annotations

import logging
import os
import resource
import tracemalloc

log = logging.getLogger("minesar.learner")
ENV_VAR = "MINESAR_TRACEMALLOC"


def rss_mb() -> float:
    """This process's resident memory now (Linux /proc; peak RSS elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class MemoryTrace:
    def __init__(self, every: int, top: int = 8) -> None:
        self.every, self.top = every, top
        self.base: tracemalloc.Snapshot | None = None
        self.base_rss = 0.0
        if every > 0:
            tracemalloc.start(4)

    @classmethod
    def from_env(cls) -> "MemoryTrace":
        raw = os.environ.get(ENV_VAR, "")
        try:
            every = int(raw) if raw else 0
        except ValueError:
            raise ValueError(f"{ENV_VAR}={raw!r}: want a whole number of updates") from None
        return cls(max(every, 0))

    def tick(self, update: int) -> list[str]:
        """Report every ``every`` updates; returns the lines logged (for tests)."""
        if self.every <= 0 or update % self.every:
            return []
        snap = tracemalloc.take_snapshot().filter_traces((tracemalloc.Filter(False, tracemalloc.__file__),))
        if self.base is None:
            self.base, self.base_rss = snap, rss_mb()
            lines = [f"memtrace update {update}: baseline, rss {self.base_rss:.0f} MB, "
                     f"python live {sum(s.size for s in snap.statistics('filename')) / 2**20:.1f} MB"]
        else:
            stats = snap.compare_to(self.base, "lineno")[: self.top]
            live = sum(s.size for s in snap.statistics("filename")) / 2**20
            lines = [f"memtrace update {update}: rss {rss_mb():.0f} MB ({rss_mb() - self.base_rss:+.1f} since baseline), "
                     f"python live {live:.1f} MB"]
            lines += [f"  {st.size_diff / 2**20:+8.2f} MB {st.count_diff:+7d} blocks  {st.traceback[0]}" for st in stats]
        for line in lines:
            log.warning(line)
        return lines
