"""The learner's ingest queue, bounded in items and in bytes.

A count bound alone lets a peer that sends large payloads (a trajectory message may be up to
16 MiB) fill ``maxsize`` x 16 MiB; the byte bound caps that. Beyond either bound `put` waits
(the subscriber callback then holds Zenoh, whose BLOCK congestion control holds the actors),
exactly as a full count-bounded queue did. One item is always admitted into an empty queue,
whatever its size, so a legal message larger than the byte bound cannot wedge the learner.
"""
from __future__ import annotations

import queue
import time
from typing import Any


class ByteBoundedQueue(queue.Queue):
    """`queue.Queue` of ``(key, data)`` items whose ``len(data)`` sum stays under ``max_bytes``."""

    def __init__(self, maxsize: int, max_bytes: int) -> None:
        if max_bytes <= 0:
            raise ValueError(f"max_bytes: must be > 0, got {max_bytes}")
        super().__init__(maxsize)
        self.max_bytes = int(max_bytes)
        self.nbytes = 0

    @staticmethod
    def _size(item: Any) -> int:
        return len(item[1])

    def _room(self, n: int) -> bool:
        if self.maxsize > 0 and len(self.queue) >= self.maxsize:
            return False
        return not self.queue or self.nbytes + n <= self.max_bytes

    def put(self, item: Any, block: bool = True, timeout: float | None = None) -> None:
        n = self._size(item)
        with self.not_full:
            if not block:
                if not self._room(n):
                    raise queue.Full
            elif timeout is None:
                while not self._room(n):
                    self.not_full.wait()
            else:
                if timeout < 0:
                    raise ValueError("'timeout' must be a non-negative number")
                end = time.monotonic() + timeout
                while not self._room(n):
                    remaining = end - time.monotonic()
                    if remaining <= 0.0:
                        raise queue.Full
                    self.not_full.wait(remaining)
            self._put(item)
            self.unfinished_tasks += 1
            self.not_empty.notify()

    def _put(self, item: Any) -> None:
        self.queue.append(item)
        self.nbytes += self._size(item)

    def _get(self) -> Any:
        item = self.queue.popleft()
        self.nbytes -= self._size(item)
        return item
