"""Observation telemetry as a real vehicle streams it, so one observation builder serves both
the simulator and a real flight bridge (docs/design.md section 3).

Messages (MAVLink 2, pymavlink ``common`` dialect) and their quantisation on the wire:

- LOCAL_POSITION_NED (#32): x, y, z (m, NED: z down), vx, vy, vz (m/s) as float32.
- ATTITUDE_QUATERNION (#31): w, x, y, z (body -> NED) and body rates (rad/s) as float32.
- OBSTACLE_DISTANCE (#330): horizontal beam ranges in 72 uint16 sectors of 1 cm
  (rounded to the nearest cm, so |error| <= 5 mm); 65535 = sector without a beam (unknown),
  max_distance + 1 = nothing within range. Sent in MAV_FRAME_BODY_FRD.
- LANDING_TARGET (#149): one per down beam that sees the victim: angle_x/angle_y of that beam
  (rad, float32) and the distance along it (m, float32).
- ATTITUDE (#30): roll, pitch, yaw (rad, NED) and body rates as float32; the UGV's heading.
- DISTANCE_SENSOR (#132): one per down-tilted beam, ``id`` = beam index, distance in uint16 cm
  (max_distance + 1 = nothing within range), orientation MAV_SENSOR_ROTATION_CUSTOM with the
  beam's direction as the quaternion (body FRD, zero rotation = along body x), as the
  MAVLink spec asks for a custom orientation.

Angles of beams follow MAVLink's body FRD convention: degrees clockwise from the nose seen
from above (positive = to the right). A caller with counter-clockwise angles negates them.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Sequence, Union

import numpy as np

from ._link import FrameReader, FrameWriter, mavlink2

__all__ = [
    "OBSTACLE_SECTORS",
    "UINT16_UNKNOWN",
    "LocalPositionNED",
    "AttitudeQuaternion",
    "Attitude",
    "DistanceReading",
    "beam_quaternion",
    "ObstacleSectors",
    "ObstacleScan",
    "LandingTarget",
    "DownBeams",
    "beam_to_landing_angles",
    "landing_angles_to_beam",
    "Telemetry",
    "TelemetryEncoder",
    "TelemetryDecoder",
]

OBSTACLE_SECTORS = 72
UINT16_UNKNOWN = 65535  # OBSTACLE_DISTANCE: "unknown / not used" sector
_MAX_CM = 65533  # max_distance + 1 must stay below UINT16_UNKNOWN

_M = mavlink2
_LocalPos = _M.MAVLink_local_position_ned_message
_AttQ = _M.MAVLink_attitude_quaternion_message
_Obstacle = _M.MAVLink_obstacle_distance_message
_Landing = _M.MAVLink_landing_target_message
_Att = _M.MAVLink_attitude_message
_Dist = _M.MAVLink_distance_sensor_message


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


@dataclass(frozen=True)
class LocalPositionNED:
    """Position (m) and velocity (m/s) in the local NED frame: x north/forward, y east, z down."""

    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float
    time_boot_ms: int = 0


@dataclass(frozen=True)
class AttitudeQuaternion:
    """Attitude body(FRD) -> local NED as w, x, y, z and body rates (rad/s)."""

    w: float
    x: float
    y: float
    z: float
    rollspeed: float
    pitchspeed: float
    yawspeed: float
    time_boot_ms: int = 0


@dataclass(frozen=True)
class Attitude:
    """Euler attitude (rad, body FRD -> NED: roll, pitch, yaw clockwise from north) and body rates."""

    roll: float
    pitch: float
    yaw: float
    rollspeed: float = 0.0
    pitchspeed: float = 0.0
    yawspeed: float = 0.0
    time_boot_ms: int = 0


@dataclass(frozen=True)
class DistanceReading:
    """One DISTANCE_SENSOR: ``distance_m`` is +inf when nothing is within ``max_distance_m``."""

    sensor_id: int
    distance_m: float
    max_distance_m: float
    orientation: int
    quaternion: tuple[float, float, float, float]
    time_boot_ms: int = 0


def beam_quaternion(azimuth_deg: float, tilt_deg: float) -> tuple[float, float, float, float]:
    """Body-FRD orientation (w, x, y, z) of a beam: yaw by ``azimuth_deg`` (clockwise), then
    pitch ``tilt_deg`` down; it rotates body x onto the beam (DISTANCE_SENSOR's custom orientation)."""
    a, t = math.radians(azimuth_deg) / 2, -math.radians(tilt_deg) / 2
    ca, sa, ct, st = math.cos(a), math.sin(a), math.cos(t), math.sin(t)
    return (ca * ct, -sa * st, ca * st, sa * ct)


def _sector_index(angle_deg: float, increment_deg: float, offset_deg: float) -> int:
    """Index of the sector (centred on offset + i*increment) holding ``angle_deg``; -1 outside 0..71.

    A negative increment (allowed by the spec) means sectors run counter-clockwise."""
    if increment_deg < 0:
        return _sector_index(-angle_deg, -increment_deg, -offset_deg)
    half = 0.5 * increment_deg
    rel = (angle_deg - offset_deg + half) % 360.0 - half  # in [-half, 360 - half)
    i = math.floor(rel / increment_deg + 0.5)
    return i if 0 <= i < OBSTACLE_SECTORS else -1


@dataclass(frozen=True)
class ObstacleSectors:
    """How our horizontal beams fill OBSTACLE_DISTANCE's 72 sectors.

    Sector i is centred on ``angle_offset_deg + i * increment_deg`` (clockwise, from the nose).
    The default 5 degrees covers the full circle and puts every beam of the UAV (every 15
    degrees) and the UGV (every 10 degrees) on its own sector centre. Two beams in one sector
    would lose one of them, so that is a ValueError here rather than a silent merge.
    """

    beam_angles_deg: tuple[float, ...]
    max_distance_m: float
    min_distance_m: float = 0.0
    increment_deg: float = 5.0
    angle_offset_deg: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "beam_angles_deg", tuple(float(a) for a in self.beam_angles_deg))
        if not self.beam_angles_deg or not _finite(*self.beam_angles_deg):
            raise ValueError("beam_angles_deg must be a non-empty sequence of finite angles")
        if not (math.isfinite(self.increment_deg) and 0.0 < self.increment_deg <= 255.0):
            raise ValueError(f"increment_deg must be in (0, 255], got {self.increment_deg!r}")
        if not math.isfinite(self.angle_offset_deg):
            raise ValueError("angle_offset_deg must be finite")
        lo, hi = self.min_distance_cm, self.max_distance_cm
        if not 0 <= lo < hi <= _MAX_CM:
            raise ValueError(f"need 0 <= min_distance < max_distance <= {_MAX_CM / 100} m, got {lo} cm, {hi} cm")
        idx = [_sector_index(a, self.increment_deg, self.angle_offset_deg) for a in self.beam_angles_deg]
        if -1 in idx:
            raise ValueError(f"beam at {self.beam_angles_deg[idx.index(-1)]} deg is outside the 72 sectors")
        if len(set(idx)) != len(idx):
            raise ValueError("two beams fall in one sector; use a smaller increment_deg")
        object.__setattr__(self, "_sectors", tuple(idx))

    @property
    def min_distance_cm(self) -> int:
        return int(round(self.min_distance_m * 100.0))

    @property
    def max_distance_cm(self) -> int:
        return int(round(self.max_distance_m * 100.0))

    @property
    def sector_indices(self) -> np.ndarray:
        """Sector index of each beam, in beam order."""
        return np.array(self._sectors, dtype=np.intp)  # type: ignore[attr-defined]

    def to_distances(self, ranges_m: Sequence[float] | np.ndarray) -> list[int]:
        """Beam ranges (m) -> the 72 uint16 sector values (cm) of OBSTACLE_DISTANCE.distances.

        Rounded to the nearest cm and clipped up to min_distance; a range >= max_distance (or
        +inf) means nothing seen and becomes max_distance + 1; NaN becomes unknown (65535),
        as do sectors without a beam.
        """
        if isinstance(ranges_m, np.ndarray) and ranges_m.ndim != 1:
            raise ValueError(f"ranges_m must be 1-D, got shape {ranges_m.shape}")
        r = ranges_m.tolist() if isinstance(ranges_m, np.ndarray) else list(ranges_m)
        if len(r) != len(self.beam_angles_deg):
            raise ValueError(f"ranges_m must have {len(self.beam_angles_deg)} values, got {len(r)}")
        lo, hi, max_m = self.min_distance_cm, self.max_distance_cm, self.max_distance_m
        out = [UINT16_UNKNOWN] * OBSTACLE_SECTORS
        for i, v in zip(self._sectors, r):  # type: ignore[attr-defined]
            v = float(v)
            if v != v:  # NaN: no reading
                continue
            c = v * 100.0
            out[i] = hi + 1 if v >= max_m else (lo if c <= lo else min(hi, int(round(c))))
        return out
@dataclass(frozen=True, eq=False)
class ObstacleScan:
    """A received OBSTACLE_DISTANCE, kept in wire units so any beam layout can read it.

    (Compared by identity: it holds an array.)"""

    distances_cm: np.ndarray  # uint16, shape (72,)
    increment_deg: float  # increment_f if non-zero, else the uint8 increment
    angle_offset_deg: float
    min_distance_cm: int
    max_distance_cm: int
    frame: int
    time_usec: int = 0

    def ranges_at(self, beam_angles_deg: Sequence[float], yaw_deg: float = 0.0) -> np.ndarray:
        """Range (m, float64) at each beam angle (deg clockwise from the nose).

        +inf where the sector says nothing within max_distance, NaN where it is unknown or the
        beam lies outside the scanned sectors. ``yaw_deg`` (vehicle heading, clockwise from
        north) is only used when the sender's frame is earth-fixed rather than BODY_FRD.
        """
        shift = 0.0 if self.frame == _M.MAV_FRAME_BODY_FRD else float(yaw_deg)
        out = np.empty(len(beam_angles_deg), dtype=np.float64)
        for k, a in enumerate(beam_angles_deg):
            i = _sector_index(float(a) + shift, self.increment_deg, self.angle_offset_deg)
            v = int(self.distances_cm[i]) if i >= 0 else UINT16_UNKNOWN
            if v == UINT16_UNKNOWN:
                out[k] = math.nan
            elif v > self.max_distance_cm:
                out[k] = math.inf
            else:
                out[k] = v / 100.0
        return out


def beam_to_landing_angles(azimuth_deg: float, tilt_deg: float) -> tuple[float, float]:
    """LANDING_TARGET angle_x, angle_y (rad) of a beam at ``azimuth_deg`` (clockwise from the
    nose) tilted ``tilt_deg`` below the horizon (0 < tilt <= 90).

    Uses the downward-camera convention ArduPilot reads (AC_PrecLand): the line of sight in
    body FRD is proportional to (-tan(angle_y), tan(angle_x), 1).
    """
    if not 0.0 < tilt_deg <= 90.0:
        raise ValueError(f"tilt_deg must be in (0, 90], got {tilt_deg!r}")
    a, t = math.radians(azimuth_deg), math.radians(tilt_deg)
    dx, dy, dz = math.cos(t) * math.cos(a), math.cos(t) * math.sin(a), math.sin(t)
    return math.atan2(dy, dz), math.atan2(-dx, dz)


def landing_angles_to_beam(angle_x: float, angle_y: float) -> tuple[float, float]:
    """Inverse of ``beam_to_landing_angles``: (azimuth_deg, tilt_deg). Azimuth is meaningless
    (returned as 0) for a beam pointing straight down."""
    fx, fy = -math.tan(angle_y), math.tan(angle_x)
    return math.degrees(math.atan2(fy, fx)), math.degrees(math.atan2(1.0, math.hypot(fx, fy)))


@dataclass(frozen=True)
class LandingTarget:
    """A victim detection: direction of the detecting beam (LANDING_TARGET angles, rad) and
    the distance along it (m)."""

    angle_x: float
    angle_y: float
    distance: float
    target_num: int = 0
    time_usec: int = 0


@dataclass(frozen=True)
class DownBeams:
    """The down-tilted victim-detecting beams: azimuths (deg, clockwise) and a common tilt.

    ``targets`` turns the per-beam victim flags into LANDING_TARGETs; ``flags`` turns received
    ones back by matching each to the beam whose direction is within ``match_tol_deg``.
    """

    azimuths_deg: tuple[float, ...]
    tilt_deg: float
    match_tol_deg: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "azimuths_deg", tuple(float(a) for a in self.azimuths_deg))
        angles = [beam_to_landing_angles(a, self.tilt_deg) for a in self.azimuths_deg]  # validates tilt
        object.__setattr__(self, "_angles", angles)
        units = [_unit(a, self.tilt_deg) for a in self.azimuths_deg]
        for i in range(len(units)):
            for j in range(i):
                if _angle_between(units[i], units[j]) <= 2.0 * self.match_tol_deg:
                    raise ValueError("two down beams point within 2*match_tol_deg of each other; LANDING_TARGET cannot tell them apart")

    def targets(
        self, ranges_m: Sequence[float] | np.ndarray, victim: Sequence[float] | np.ndarray, time_usec: int = 0
    ) -> list[LandingTarget]:
        """One LandingTarget per beam whose victim flag is > 0.5, in beam order."""
        n = len(self.azimuths_deg)
        r = np.asarray(ranges_m, dtype=np.float64)
        f = np.asarray(victim, dtype=np.float64)
        if r.shape != (n,) or f.shape != (n,):
            raise ValueError(f"ranges_m and victim must have shape ({n},), got {r.shape}, {f.shape}")
        out = []
        for k in np.flatnonzero(f > 0.5):
            ax, ay = self._angles[k]  # type: ignore[attr-defined]
            out.append(LandingTarget(ax, ay, float(r[k]), 0, int(time_usec)))
        return out

    def beam_of(self, target: LandingTarget) -> int:
        """Index of the beam that produced ``target``, or -1 if none is within match_tol_deg."""
        v = _unit(*landing_angles_to_beam(target.angle_x, target.angle_y))
        best, best_err = -1, self.match_tol_deg
        for k, a in enumerate(self.azimuths_deg):
            err = _angle_between(_unit(a, self.tilt_deg), v)
            if err <= best_err:
                best, best_err = k, err
        return best

    def flags(self, targets: Sequence[LandingTarget]) -> tuple[np.ndarray, np.ndarray]:
        """(victim flags float32 0/1, distances float32 with NaN where no detection) per beam."""
        n = len(self.azimuths_deg)
        flags = np.zeros(n, dtype=np.float32)
        dist = np.full(n, np.nan, dtype=np.float32)
        for t in targets:
            k = self.beam_of(t)
            if k >= 0:
                flags[k] = 1.0
                dist[k] = t.distance
        return flags, dist


def _unit(azimuth_deg: float, tilt_deg: float) -> tuple[float, float, float]:
    a, t = math.radians(azimuth_deg), math.radians(tilt_deg)
    return math.cos(t) * math.cos(a), math.cos(t) * math.sin(a), math.sin(t)


def _angle_between(u: tuple[float, float, float], v: tuple[float, float, float]) -> float:
    """Angle in degrees between two unit vectors."""
    return math.degrees(math.acos(max(-1.0, min(1.0, u[0] * v[0] + u[1] * v[1] + u[2] * v[2]))))


Telemetry = Union[LocalPositionNED, AttitudeQuaternion, Attitude, ObstacleScan, DistanceReading, LandingTarget]


class TelemetryEncoder:
    """Vehicle side: packs observation fields into MAVLink 2 telemetry frames.

    Defaults are an autopilot's ids (system 1, component 1). Inputs must be finite (ValueError
    otherwise) except obstacle ranges, where NaN/inf have the meanings of ``ObstacleSectors``.
    """

    def __init__(
        self,
        system_id: int = 1,
        component_id: int = 1,
        obstacle_sectors: ObstacleSectors | None = None,
        signing_key: bytes | None = None,
        link_id: int = 0,
    ) -> None:
        self._writer = FrameWriter(system_id, component_id, signing_key, link_id)
        self.obstacle_sectors = obstacle_sectors
        self._pos = _LocalPos(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._att = _AttQ(0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, [0.0, 0.0, 0.0, 0.0])

    def pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        """Any other message from this vehicle, framed (and signed) like its telemetry."""
        return self._writer.pack(msg)

    def local_position_ned(self, p: LocalPositionNED) -> bytes:
        """LOCAL_POSITION_NED (#32) from ``p`` (float32 on the wire)."""
        if not _finite(p.x, p.y, p.z, p.vx, p.vy, p.vz):
            raise ValueError(f"non-finite position/velocity: {p!r}")
        m = self._pos
        m.time_boot_ms = int(p.time_boot_ms) & 0xFFFFFFFF
        m.x, m.y, m.z, m.vx, m.vy, m.vz = p.x, p.y, p.z, p.vx, p.vy, p.vz
        return self._writer.pack(m)

    def attitude_quaternion(self, a: AttitudeQuaternion) -> bytes:
        """ATTITUDE_QUATERNION (#31) from ``a`` (float32 on the wire; repr_offset_q zero)."""
        if not _finite(a.w, a.x, a.y, a.z, a.rollspeed, a.pitchspeed, a.yawspeed):
            raise ValueError(f"non-finite attitude: {a!r}")
        m = self._att
        m.time_boot_ms = int(a.time_boot_ms) & 0xFFFFFFFF
        m.q1, m.q2, m.q3, m.q4 = a.w, a.x, a.y, a.z
        m.rollspeed, m.pitchspeed, m.yawspeed = a.rollspeed, a.pitchspeed, a.yawspeed
        return self._writer.pack(m)

    def obstacle_distance(
        self, ranges_m: Sequence[float] | np.ndarray, time_usec: int = 0, sensor_type: int = _M.MAV_DISTANCE_SENSOR_LASER
    ) -> bytes:
        """OBSTACLE_DISTANCE (#330) of the beam ranges (m), cm-quantised by ``obstacle_sectors``."""
        s = self.obstacle_sectors
        if s is None:
            raise ValueError("TelemetryEncoder needs obstacle_sectors to send OBSTACLE_DISTANCE")
        inc = s.increment_deg
        m = _Obstacle(
            int(time_usec),
            sensor_type,
            s.to_distances(ranges_m),
            max(1, min(255, int(round(inc)))),  # uint8 field for old readers; increment_f wins
            s.min_distance_cm,
            s.max_distance_cm,
            inc,
            s.angle_offset_deg,
            _M.MAV_FRAME_BODY_FRD,
        )
        return self._writer.pack(m)

    def attitude(self, a: Attitude) -> bytes:
        """ATTITUDE (#30): Euler angles and body rates (float32 on the wire)."""
        if not _finite(a.roll, a.pitch, a.yaw, a.rollspeed, a.pitchspeed, a.yawspeed):
            raise ValueError(f"non-finite attitude: {a!r}")
        m = _Att(int(a.time_boot_ms) & 0xFFFFFFFF, a.roll, a.pitch, a.yaw, a.rollspeed, a.pitchspeed, a.yawspeed)
        return self._writer.pack(m)

    def distance_sensor(self, sensor_id: int, distance_m: float, max_distance_m: float,
                        quaternion: tuple[float, float, float, float], time_boot_ms: int = 0,
                        min_distance_m: float = 0.0) -> bytes:
        """DISTANCE_SENSOR (#132), cm on the wire; a distance >= max (or inf) is max + 1 (out of range)."""
        if not (_finite(max_distance_m, min_distance_m, *quaternion) and 0 <= min_distance_m < max_distance_m) \
                or max_distance_m * 100 > _MAX_CM or math.isnan(distance_m):
            raise ValueError(f"bad distance reading: {distance_m!r} in [{min_distance_m!r}, {max_distance_m!r}]")
        hi, lo = int(round(max_distance_m * 100)), int(round(min_distance_m * 100))
        cm = hi + 1 if distance_m >= max_distance_m else max(lo, min(hi, int(round(distance_m * 100))))
        m = _Dist(int(time_boot_ms) & 0xFFFFFFFF, lo, hi, cm, _M.MAV_DISTANCE_SENSOR_LASER, int(sensor_id),
                  _M.MAV_SENSOR_ROTATION_CUSTOM, 0, 0.0, 0.0, list(quaternion), 0)
        return self._writer.pack(m)

    def landing_target(self, t: LandingTarget) -> bytes:
        """LANDING_TARGET (#149): angles and distance, plus the body-FRD position they imply."""
        if not _finite(t.angle_x, t.angle_y, t.distance) or t.distance < 0:
            raise ValueError(f"bad landing target: {t!r}")
        fx, fy = -math.tan(t.angle_y), math.tan(t.angle_x)
        k = t.distance / math.sqrt(fx * fx + fy * fy + 1.0)
        m = _Landing(
            int(t.time_usec), t.target_num, _M.MAV_FRAME_BODY_FRD, t.angle_x, t.angle_y, t.distance, 0.0, 0.0,
            fx * k, fy * k, k, [1.0, 0.0, 0.0, 0.0], _M.LANDING_TARGET_TYPE_VISION_OTHER, 1,
        )
        return self._writer.pack(m)


class TelemetryDecoder:
    """Bridge side: bytes in, typed telemetry out; never raises on input bytes.

    Frames that fail framing/CRC/signing are counted in ``rejected`` (reasons as in
    ``CommandDecoder``), as are our messages with non-finite values (``nonfinite``), an
    OBSTACLE_DISTANCE with no usable geometry (zero or non-finite increment/offset, or
    max_distance <= min_distance: ``bad_obstacle_geometry``) and, when ``source_system`` is
    set, frames from another system (``wrong_source``). Other valid messages a vehicle streams
    (HEARTBEAT, ...) are normal and counted by type name in ``ignored``.
    """

    def __init__(self, signing_key: bytes | None = None, source_system: int | None = None) -> None:
        self._reader = FrameReader(signing_key)
        self.rejected: Counter[str] = self._reader.rejected
        self.ignored: Counter[str] = Counter()
        self.source_system = source_system

    def decode(self, data: bytes) -> list[Telemetry]:
        """Telemetry in ``data`` (0..n frames), in arrival order."""
        out: list[Telemetry] = []
        for m in self._reader.read(data):
            item = self.convert(m)
            if item is not None:
                out.append(item)
        return out

    def convert(self, m: mavlink2.MAVLink_message) -> Telemetry | None:
        """One parsed message -> typed telemetry; None (and counted) for anything else or bad values.

        For a receiver that parses frames itself (the flight bridge also handles HEARTBEAT,
        COMMAND_ACK, STATUSTEXT)."""
        rejected = self.rejected
        if self.source_system is not None and m.get_srcSystem() != self.source_system:
            rejected["wrong_source"] += 1
            return None
        tm = type(m)
        item: Telemetry | None = None
        if tm is _LocalPos:
            if _finite(m.x, m.y, m.z, m.vx, m.vy, m.vz):
                item = LocalPositionNED(m.x, m.y, m.z, m.vx, m.vy, m.vz, m.time_boot_ms)
        elif tm is _AttQ:
            if _finite(m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed, m.yawspeed):
                item = AttitudeQuaternion(m.q1, m.q2, m.q3, m.q4, m.rollspeed, m.pitchspeed, m.yawspeed, m.time_boot_ms)
        elif tm is _Att:
            if _finite(m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed):
                item = Attitude(m.roll, m.pitch, m.yaw, m.rollspeed, m.pitchspeed, m.yawspeed, m.time_boot_ms)
        elif tm is _Obstacle:
            inc = m.increment_f if m.increment_f != 0 else float(m.increment)
            if not (_finite(inc, m.angle_offset) and inc != 0 and m.max_distance > m.min_distance):
                rejected["bad_obstacle_geometry"] += 1
                return None
            item = ObstacleScan(
                np.array(m.distances, dtype=np.uint16), float(inc), float(m.angle_offset),
                int(m.min_distance), int(m.max_distance), int(m.frame), int(m.time_usec),
            )
        elif tm is _Dist:
            if m.max_distance <= m.min_distance:
                rejected["bad_distance_geometry"] += 1
                return None
            q = tuple(float(v) for v in m.quaternion)
            if _finite(*q):
                d = math.inf if m.current_distance > m.max_distance else m.current_distance / 100.0
                item = DistanceReading(int(m.id), d, m.max_distance / 100.0, int(m.orientation), q,  # type: ignore[arg-type]
                                       int(m.time_boot_ms))
        elif tm is _Landing:
            if _finite(m.angle_x, m.angle_y, m.distance):
                item = LandingTarget(m.angle_x, m.angle_y, m.distance, int(m.target_num), int(m.time_usec))
        else:
            self.ignored[m.get_type()] += 1
            return None
        if item is None:
            rejected["nonfinite"] += 1
        return item
