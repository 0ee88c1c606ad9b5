"""Observations from received telemetry: what the flight bridge feeds the exported policies.

The vector itself is assembled by ``minesar.sim.spec.uav_observation`` / ``ugv_observation``,
the same functions the env calls, so field order and scaling cannot drift apart. This module
only turns MAVLink telemetry back into the inputs of those functions:

- forward / UGV lidar: OBSTACLE_DISTANCE sectors at the beam angles (cm -> fraction of range);
- down beams: one DISTANCE_SENSOR per beam (``id`` = beam index) and the victim flags from
  the LANDING_TARGETs stamped with the same tick;
- position: LOCAL_POSITION_NED (x, y, altitude = -z); attitude: ATTITUDE_QUATERNION (UAV),
  ATTITUDE yaw (UGV); the UGV's "UAV relative vector" from both vehicles' LOCAL_POSITION_NED,
  which must share one local origin (one mine map, as in the SITL).

What differs from the env's vector is the wire's resolution only: ranges travel in whole cm,
so a range field differs by at most 0.005 m / range (5e-4 for a 10 m beam); every other field
travels as float32 and arrives exactly (the UGV's derived fields to float32 rounding).
A sector the vehicle marks unknown reads as "nothing within range" and is counted.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from minesar.mavlink.telemetry import (Attitude, AttitudeQuaternion, DistanceReading, DownBeams, LandingTarget,
                                       LocalPositionNED, ObstacleScan, Telemetry)
from minesar.sim.spec import (UAV_DOWN_BEAM_ANGLES_DEG, UAV_FORWARD_BEAM_ANGLES_DEG, UGV_BEAM_ANGLES_DEG,
                              uav_observation, ugv_observation)

__all__ = ["SensorGeometry", "UAVObserver", "UGVObserver"]


@dataclass(frozen=True)
class SensorGeometry:
    """Beam ranges (m) and the down-beam tilt (deg): the scaling of the range fields."""

    uav_forward_range: float
    uav_down_range: float
    down_beam_tilt_deg: float
    ugv_lidar_range: float

    def __post_init__(self) -> None:
        for name in ("uav_forward_range", "uav_down_range", "down_beam_tilt_deg", "ugv_lidar_range"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"sensor geometry: {name} must be a finite number > 0, got {v!r}")

    @classmethod
    def from_layout(cls, layout: Any) -> "SensorGeometry":
        return cls(layout.uav_forward_range, layout.uav_down_range, layout.down_beam_tilt_deg, layout.ugv_lidar_range)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "SensorGeometry":
        try:
            return cls(float(d["uav_forward_range"]), float(d["uav_down_range"]), float(d["down_beam_tilt_deg"]),
                       float(d["ugv_lidar_range"]))
        except (KeyError, TypeError) as e:
            raise ValueError(f"sensor geometry: missing or bad field ({e})") from None


def _fractions(ranges_m: np.ndarray, max_range: float, counts: Counter[str]) -> list[float]:
    """Metres (inf = nothing, NaN = unknown) -> the env's fraction of range, clipped to 1."""
    out = []
    for r in ranges_m.tolist():
        if r != r:
            counts["unknown_range"] += 1
            out.append(1.0)
        else:
            out.append(min(r / max_range, 1.0))
    return out


class UAVObserver:
    """Keeps the UAV's latest telemetry; ``observation()`` is the policy input for its last tick."""

    def __init__(self, geometry: SensorGeometry) -> None:
        self.geometry = geometry
        self.down = DownBeams(UAV_DOWN_BEAM_ANGLES_DEG, geometry.down_beam_tilt_deg)
        self.counts: Counter[str] = Counter()
        self.position: LocalPositionNED | None = None
        self.attitude: AttitudeQuaternion | None = None
        self.scan: ObstacleScan | None = None
        self.down_m: dict[int, DistanceReading] = {}
        self.targets: dict[int, list[LandingTarget]] = {}  # by tick (ms)

    def update(self, item: Telemetry) -> None:
        if isinstance(item, LocalPositionNED):
            self.position = item
        elif isinstance(item, AttitudeQuaternion):
            self.attitude = item
        elif isinstance(item, ObstacleScan):
            self.scan = item
        elif isinstance(item, DistanceReading):
            if 0 <= item.sensor_id < len(UAV_DOWN_BEAM_ANGLES_DEG):
                self.down_m[item.sensor_id] = item
            else:
                self.counts["unknown_distance_sensor"] += 1
        elif isinstance(item, LandingTarget):
            tick = item.time_usec // 1000
            self.targets.setdefault(tick, []).append(item)
            for old in [t for t in self.targets if t < tick - 1000]:  # keep a second of history
                del self.targets[old]

    @property
    def tick_ms(self) -> int | None:
        """Time stamp of the latest position: the tick an action computed now answers."""
        return None if self.position is None else int(self.position.time_boot_ms)

    def ready(self) -> bool:
        return (self.position is not None and self.attitude is not None and self.scan is not None
                and len(self.down_m) == len(UAV_DOWN_BEAM_ANGLES_DEG))

    def observation(self, prev_action: np.ndarray) -> np.ndarray:
        """The UAV vector (``UAV_OBS_FIELDS``) from the latest tick; ``prev_action`` is what was sent."""
        if not self.ready():
            raise RuntimeError("UAV telemetry incomplete: need LOCAL_POSITION_NED, ATTITUDE_QUATERNION, "
                               "OBSTACLE_DISTANCE and every down-beam DISTANCE_SENSOR")
        g = self.geometry
        p, a, scan = self.position, self.attitude, self.scan
        assert p is not None and a is not None and scan is not None
        forward = _fractions(scan.ranges_at(UAV_FORWARD_BEAM_ANGLES_DEG), g.uav_forward_range, self.counts)
        down_m = np.array([self.down_m[k].distance_m for k in range(len(UAV_DOWN_BEAM_ANGLES_DEG))], np.float64)
        down = _fractions(down_m, g.uav_down_range, self.counts)
        tick = self.down_m[0].time_boot_ms
        flags, _ = self.down.flags(self.targets.get(tick, []))
        return uav_observation(forward, down, flags.tolist(), (p.x, p.y, -p.z), (a.w, a.x, a.y, a.z),
                               np.asarray(prev_action, np.float32))


class UGVObserver:
    """Keeps the UGV's latest telemetry; the UAV's position comes from the UAV's observer."""

    def __init__(self, geometry: SensorGeometry) -> None:
        self.geometry = geometry
        self.counts: Counter[str] = Counter()
        self.position: LocalPositionNED | None = None
        self.attitude: Attitude | None = None
        self.scan: ObstacleScan | None = None

    def update(self, item: Telemetry) -> None:
        if isinstance(item, LocalPositionNED):
            self.position = item
        elif isinstance(item, Attitude):
            self.attitude = item
        elif isinstance(item, ObstacleScan):
            self.scan = item

    @property
    def tick_ms(self) -> int | None:
        return None if self.position is None else int(self.position.time_boot_ms)

    def ready(self) -> bool:
        return self.position is not None and self.attitude is not None and self.scan is not None

    def observation(self, uav_position: LocalPositionNED, prev_action: int) -> np.ndarray:
        """The UGV vector (``UGV_OBS_FIELDS``); ``prev_action`` the Table I index sent last (-1: none)."""
        if not self.ready():
            raise RuntimeError("UGV telemetry incomplete: need LOCAL_POSITION_NED, ATTITUDE and OBSTACLE_DISTANCE")
        p, a, scan = self.position, self.attitude, self.scan
        assert p is not None and a is not None and scan is not None
        ranges = _fractions(scan.ranges_at(UGV_BEAM_ANGLES_DEG), self.geometry.ugv_lidar_range, self.counts)
        return ugv_observation(ranges, (p.x, p.y), a.yaw, (uav_position.x, uav_position.y), int(prev_action))
