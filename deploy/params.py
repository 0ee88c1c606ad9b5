"""The MAVLink parameter protocol for one simulated vehicle: what ground stations ask on connect.

QGroundControl and MAVProxy download every parameter (PARAM_REQUEST_LIST, then
PARAM_REQUEST_READ by index for any they missed) before they call a vehicle connected. This
serves a vehicle's real settings, each bound to the attribute it stands for, so setting one
changes how the vehicle behaves.

Protocol (https://mavlink.io/en/services/parameter.html, pymavlink's common.xml):
- PARAM_REQUEST_LIST: one PARAM_VALUE per parameter (index 0..count-1, param_count = count).
- PARAM_REQUEST_READ: by index (param_index >= 0) or by name (param_index = -1).
- PARAM_SET: the new value is echoed by PARAM_VALUE. A refused set (read-only, outside its
  range, not an integer for an integer parameter, NaN) is answered with PARAM_ERROR (#345,
  MAV_PARAM_ERROR_READ_ONLY / _VALUE_OUT_OF_RANGE) and then PARAM_VALUE with the unchanged value:
  PARAM_ERROR is still work-in-progress in common.xml, and the echo of the unchanged value is
  how the stable protocol tells a client its set did not take (QGroundControl and MAVProxy both
  compare). An unknown name or index gets PARAM_ERROR DOES_NOT_EXIST only.
- Integer parameters (MAV_PARAM_TYPE_INT32) travel as PX4 sends them: the int32's bytes in the
  float field (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), which QGroundControl and MAVProxy
  expect from a MAV_AUTOPILOT_PX4 vehicle; a PARAM_SET is read by the type it says it carries.
  Real parameters are plain float32.
"""
from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
__all__ = ["Param", "ParamServer"]


@dataclass
class Param:
    """One parameter: its name (<= 16 characters), how to read it and, unless read-only, set it."""

    name: str
    get: Callable[[], float]
    set: Callable[[float], None] | None = None  # None: read-only
    minimum: float = -math.inf
    maximum: float = math.inf
    integer: bool = False
    doc: str = ""

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16 or not self.name.isascii():
            raise ValueError(f"parameter name {self.name!r}: 1..16 ASCII characters")


_INT_TYPES = {M.MAV_PARAM_TYPE_UINT8: ">xxxB", M.MAV_PARAM_TYPE_INT8: ">xxxb", M.MAV_PARAM_TYPE_UINT16: ">xxH",
              M.MAV_PARAM_TYPE_INT16: ">xxh", M.MAV_PARAM_TYPE_UINT32: ">I", M.MAV_PARAM_TYPE_INT32: ">i"}


def encode_int32(v: int) -> float:
    """An int32 as PX4 puts it in PARAM_VALUE.param_value: its bytes read as a float32."""
    return struct.unpack(">f", struct.pack(">i", v))[0]


def decode_set_value(value: float, param_type: int) -> float:
    """PARAM_SET.param_value as a number: integer types carry their bytes (PX4 / MAVProxy / QGC)."""
    fmt = _INT_TYPES.get(param_type)
    if fmt is None:
        return float(value)
    raw = struct.pack(">f", value)  # value arrived as a float32: always packable
    return float(struct.unpack(">" + fmt[-1], raw[fmt.count("x"):])[0])


def _param_id(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]


class ParamServer:
    """Answers the parameter protocol for ``params``; ``send`` frames and sends a message."""

    def __init__(self, params: list[Param], send: Callable[[mavlink2.MAVLink_message], None]) -> None:
        names = [p.name for p in params]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"duplicate parameter names {dup}")
        self.params = list(params)
        self.index = {p.name: i for i, p in enumerate(self.params)}
        self.send = send
        self.counts: Counter[str] = Counter()  # requests served and refused, by kind

    def value(self, name: str) -> float:
        return float(self.params[self.index[name]].get())

    def _value_msg(self, i: int) -> mavlink2.MAVLink_param_value_message:
        p = self.params[i]
        if p.integer:
            value, kind = encode_int32(int(p.get())), M.MAV_PARAM_TYPE_INT32
        else:
            value, kind = float(p.get()), M.MAV_PARAM_TYPE_REAL32
        return M.MAVLink_param_value_message(p.name.encode(), value, kind, len(self.params), i)

    def _error(self, m: mavlink2.MAVLink_message, name: str, index: int, error: int) -> None:
        self.send(M.MAVLink_param_error_message(m.get_srcSystem(), m.get_srcComponent(), name.encode(), index, error))

    def handle(self, m: mavlink2.MAVLink_message) -> bool:
        """Serve ``m`` if it is a parameter request for us; True when it was one."""
        t = m.get_type()
        if t == "PARAM_REQUEST_LIST":
            self.counts["list"] += 1
            for i in range(len(self.params)):
                self.send(self._value_msg(i))
        elif t == "PARAM_REQUEST_READ":
            name = _param_id(m.param_id)
            i = m.param_index if m.param_index >= 0 else self.index.get(name, -1)
            if not 0 <= i < len(self.params):
                self.counts["read_unknown"] += 1
                self._error(m, name, m.param_index, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            else:
                self.counts["read"] += 1
                self.send(self._value_msg(i))
        elif t == "PARAM_SET":
            self._set(m)
        else:
            return False
        return True

    def _set(self, m: mavlink2.MAVLink_message) -> None:
        name = _param_id(m.param_id)
        i = self.index.get(name)
        if i is None:
            self.counts["set_unknown"] += 1
            self._error(m, name, -1, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return
        p, v = self.params[i], decode_set_value(m.param_value, m.param_type)
        if p.set is None:
            error = M.MAV_PARAM_ERROR_READ_ONLY
        elif not math.isfinite(v) or not p.minimum <= v <= p.maximum or (p.integer and v != round(v)):
            error = M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
        else:
            error = M.MAV_PARAM_ERROR_NO_ERROR
        if error == M.MAV_PARAM_ERROR_NO_ERROR:
            self.counts["set"] += 1
            p.set(v)
        else:
            self.counts["set_refused"] += 1
            self._error(m, name, i, error)
        self.send(self._value_msg(i))  # the value now in force: new when accepted, unchanged when refused
