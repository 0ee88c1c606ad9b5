"""Telemetry logs in the .tlog format QGroundControl, MAVProxy and pymavlink read:
each frame preceded by its receive/send time as a big-endian uint64 of microseconds since
the Unix epoch (pymavlink ``mavutil.mavlink_connection("x.tlog")`` reads it back)."""
from __future__ import annotations

import struct
import time
from pathlib import Path


class TlogWriter:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.f = open(self.path, "wb")
        self.frames = 0

    def write(self, frame: bytes, t: float | None = None) -> None:
        self.f.write(struct.pack(">Q", int((time.time() if t is None else t) * 1e6)) + frame)
        self.frames += 1

    def close(self) -> None:
        self.f.close()
