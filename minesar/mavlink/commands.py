"""The UAV action -> MAVLink command contract (docs/design.md section 3).

Every UAV action in [-1, 1]^4 becomes a MAVLink 2 SET_ATTITUDE_TARGET (#82) with
``type_mask = 128`` (attitude ignored, body rates and thrust used), body rates in rad/s and a
collective thrust in 0..1. The simulator and a real flight bridge both go through these bytes,
so a trained policy drives a real vehicle with the same scales (shipped in the policy manifest).

``CommandEncoder.encode_attitude`` packs the other form (``type_mask = 0``: a quaternion as the
target, body rates as feed-forward, the same thrust). The flight bridge sends it only to hold an
ArduPilot vehicle level on the stand before an episode starts (deploy/bridge.py).
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, fields
from typing import Any, Sequence

import numpy as np

from ._link import FrameReader, FrameWriter, _check_u8, mavlink2

__all__ = [
    "TYPE_MASK_IGNORE_ATTITUDE",
    "TYPE_MASK_ATTITUDE_AND_RATES",
    "CommandScales",
    "RateThrustCommand",
    "action_to_command",
    "command_to_action",
    "CommandEncoder",
    "CommandDecoder",
]

TYPE_MASK_IGNORE_ATTITUDE = 128
TYPE_MASK_ATTITUDE_AND_RATES = 0   # nothing ignored: the quaternion is the target, the rates feed-forward
_IDENTITY_Q = (1.0, 0.0, 0.0, 0.0)
_SetAttitudeTarget = mavlink2.MAVLink_set_attitude_target_message


@dataclass(frozen=True)
class CommandScales:
    """Action [-1,1]^4 -> SET_ATTITUDE_TARGET scales; shipped in the exported policy manifest."""

    max_roll_rate: float = 2.0  # rad/s at |action|=1
    max_pitch_rate: float = 2.0
    max_yaw_rate: float = 1.5
    hover_thrust: float = 0.5  # normalised thrust (0..1) that balances gravity when level
    # thrust mapping is linear: thrust = (a_thrust + 1) / 2 in 0..1; max thrust force = m*g/hover_thrust

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"CommandScales.{f.name} must be a finite number > 0, got {v!r}")
            object.__setattr__(self, f.name, float(v))
        if self.hover_thrust > 1.0:
            raise ValueError(f"CommandScales.hover_thrust must be in (0, 1], got {self.hover_thrust!r}")

    def to_dict(self) -> dict[str, float]:
        """Plain dict for the policy manifest (JSON/YAML friendly)."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "CommandScales":
        """Strict inverse of ``to_dict``: a manifest with a missing, unknown or bad key is an error."""
        if not isinstance(d, dict):
            raise ValueError(f"CommandScales.from_dict needs a dict, got {type(d).__name__}")
        names = [f.name for f in fields(cls)]
        unknown = sorted(str(k) for k in d if k not in names)
        if unknown:
            raise ValueError(f"CommandScales: unknown key(s) {unknown}")
        missing = [n for n in names if n not in d]
        if missing:
            raise ValueError(f"CommandScales: missing key(s) {missing}")
        return cls(**{n: d[n] for n in names})


@dataclass(frozen=True)
class RateThrustCommand:
    """Body-rate + collective-thrust setpoint, the payload of SET_ATTITUDE_TARGET with mask 128."""

    roll_rate: float  # rad/s body
    pitch_rate: float
    yaw_rate: float
    thrust: float  # 0..1 collective normalised


def _clip1(v: float) -> float:
    return -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)


def action_to_command(action: Sequence[float] | np.ndarray, scales: CommandScales) -> RateThrustCommand:
    """Map a policy action (4 values: roll, pitch, yaw rate, thrust in [-1, 1]) to a command.

    Values are clipped to [-1, 1] (Gaussian policies sample outside it); NaN/inf or anything
    other than exactly 4 values is a ValueError, because a silently sanitised bad action would
    hide a diverged policy.
    """
    if isinstance(action, np.ndarray):
        if action.shape != (4,):
            raise ValueError(f"action must have shape (4,), got {action.shape}")
        vals = action.tolist()
    else:
        try:
            vals = list(action)
        except TypeError:
            raise ValueError(f"action must be 4 numbers, got {type(action).__name__}") from None
        if len(vals) != 4:
            raise ValueError(f"action must have 4 values, got {len(vals)}")
    try:
        r, p, y, t = (float(v) for v in vals)
    except (TypeError, ValueError):
        raise ValueError(f"action must be 4 numbers, got {vals!r}") from None
    if not (math.isfinite(r) and math.isfinite(p) and math.isfinite(y) and math.isfinite(t)):
        raise ValueError(f"action must be finite, got {vals!r}")
    return RateThrustCommand(
        roll_rate=_clip1(r) * scales.max_roll_rate,
        pitch_rate=_clip1(p) * scales.max_pitch_rate,
        yaw_rate=_clip1(y) * scales.max_yaw_rate,
        thrust=(_clip1(t) + 1.0) * 0.5,
    )


def command_to_action(cmd: RateThrustCommand, scales: CommandScales) -> np.ndarray:
    """Inverse of ``action_to_command`` (float32, shape (4,)), clipped to [-1, 1].

    Used to record the action a received/bridged command corresponds to (e.g. prev_action).
    """
    return np.array(
        [
            _clip1(cmd.roll_rate / scales.max_roll_rate),
            _clip1(cmd.pitch_rate / scales.max_pitch_rate),
            _clip1(cmd.yaw_rate / scales.max_yaw_rate),
            _clip1(cmd.thrust * 2.0 - 1.0),
        ],
        dtype=np.float32,
    )


class CommandEncoder:
    """Packs commands to MAVLink 2 SET_ATTITUDE_TARGET (#82) bytes, type_mask 128, q=[1,0,0,0].

    One pymavlink object and one message object are reused for every call (this runs every env
    step). Refuses (ValueError) non-finite rates or thrust outside 0..1 rather than send them.
    Values travel as float32, so a decoded command equals the sent one to float32 precision.
    ``time_boot_ms`` is a uint32 on the wire and wraps modulo 2**32 (about 49.7 days).
    """

    def __init__(
        self,
        system_id: int = 255,
        component_id: int = 190,
        target_system: int = 1,
        target_component: int = 1,
        signing_key: bytes | None = None,
        link_id: int = 0,
    ) -> None:
        self._writer = FrameWriter(system_id, component_id, signing_key, link_id)
        self.target_system = _check_u8("target_system", target_system)
        self.target_component = _check_u8("target_component", target_component)
        self._msg = _SetAttitudeTarget(
            0, self.target_system, self.target_component, TYPE_MASK_IGNORE_ATTITUDE, _IDENTITY_Q, 0.0, 0.0, 0.0, 0.0
        )

    def encode(self, cmd: RateThrustCommand, time_boot_ms: int) -> bytes:
        """One framed (and, with a key, signed) SET_ATTITUDE_TARGET."""
        _check_command(cmd, time_boot_ms)
        m = self._msg
        m.time_boot_ms = int(time_boot_ms) & 0xFFFFFFFF
        m.body_roll_rate = cmd.roll_rate
        m.body_pitch_rate = cmd.pitch_rate
        m.body_yaw_rate = cmd.yaw_rate
        m.thrust = cmd.thrust
        return self._writer.pack(m)

    def encode_attitude(self, q: Sequence[float], cmd: RateThrustCommand, time_boot_ms: int) -> bytes:
        """A SET_ATTITUDE_TARGET with attitude ``q`` (w, x, y, z, unit) as the target, ``cmd``'s body
        rates as feed-forward and its thrust (type_mask 0)."""
        _check_command(cmd, time_boot_ms)
        qw, qx, qy, qz = (float(v) for v in q)
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if not (math.isfinite(n) and abs(n - 1.0) < 1e-3):
            raise ValueError(f"attitude target must be a finite unit quaternion, got {tuple(q)!r}")
        m = _SetAttitudeTarget(int(time_boot_ms) & 0xFFFFFFFF, self.target_system, self.target_component,
                               TYPE_MASK_ATTITUDE_AND_RATES, (qw, qx, qy, qz), cmd.roll_rate, cmd.pitch_rate,
                               cmd.yaw_rate, cmd.thrust)
        return self._writer.pack(m)


def _check_command(cmd: RateThrustCommand, time_boot_ms: int) -> None:
    r, p, y, t = cmd.roll_rate, cmd.pitch_rate, cmd.yaw_rate, cmd.thrust
    if not (math.isfinite(r) and math.isfinite(p) and math.isfinite(y)):
        raise ValueError(f"command rates must be finite, got {cmd!r}")
    if not 0.0 <= t <= 1.0:  # also false for NaN
        raise ValueError(f"command thrust must be in 0..1, got {t!r}")
    if time_boot_ms < 0:
        raise ValueError(f"time_boot_ms must be >= 0, got {time_boot_ms!r}")


class CommandDecoder:
    """The simulated autopilot's receive side: bytes in, validated commands out.

    Drops, and counts in ``self.rejected`` (a Counter keyed by reason), anything that is not a
    well-formed, CRC-valid MAVLink 2 SET_ATTITUDE_TARGET for our target system/component with
    type_mask 128, finite rates and thrust within 0..1. With a signing key, unsigned and badly
    signed (wrong key, replayed or stale timestamp) frames are dropped too.
    Reasons: the framing ones of ``FrameReader`` (``truncated``, ``bad_crc``, ``bad_prefix``,
    ``unsigned``, ``bad_signature``, ``mavlink1``, ...) plus ``wrong_msg_id``, ``wrong_target``,
    ``wrong_type_mask``, ``nonfinite``, ``thrust_range``. Each ``decode`` call handles one whole
    buffer: a partial frame at its end is counted as ``truncated`` and discarded.
    Never raises on input bytes. ``accepted`` counts the commands returned.
    """

    def __init__(self, target_system: int = 1, target_component: int = 1, signing_key: bytes | None = None) -> None:
        self.target_system = _check_u8("target_system", target_system)
        self.target_component = _check_u8("target_component", target_component)
        self._reader = FrameReader(signing_key)
        self.rejected: Counter[str] = self._reader.rejected
        self.accepted = 0

    def decode(self, data: bytes) -> list[RateThrustCommand]:
        """Validated commands in ``data`` (0..n frames), in arrival order."""
        out: list[RateThrustCommand] = []
        rejected = self.rejected
        isfinite = math.isfinite
        for m in self._reader.read(data):
            if type(m) is not _SetAttitudeTarget:
                rejected["wrong_msg_id"] += 1
            elif m.target_system != self.target_system or m.target_component != self.target_component:
                rejected["wrong_target"] += 1
            elif m.type_mask != TYPE_MASK_IGNORE_ATTITUDE:
                rejected["wrong_type_mask"] += 1
            elif not (
                isfinite(m.body_roll_rate) and isfinite(m.body_pitch_rate) and isfinite(m.body_yaw_rate) and isfinite(m.thrust)
            ):
                rejected["nonfinite"] += 1
            elif not 0.0 <= m.thrust <= 1.0:
                rejected["thrust_range"] += 1
            else:
                out.append(RateThrustCommand(m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust))
        self.accepted += len(out)
        return out
