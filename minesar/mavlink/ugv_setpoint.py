"""The UGV command contract: a body-frame velocity setpoint in SET_POSITION_TARGET_LOCAL_NED (#84).

The bridge sends every UGV action as ``coordinate_frame = MAV_FRAME_BODY_NED`` (8) and
``type_mask = UGV_TYPE_MASK`` (1479: position, acceleration and yaw ignored; vx, vy, vz and
yaw_rate used) with vx the forward speed (m/s), vy = vz = 0 and yaw_rate in rad/s (positive =
turning right, NED). PX4 and ArduPilot rovers both follow it. The policy manifest takes its
frame and mask from here (``deploy.manifest``).

The receiving side (the simulated rover, ``deploy.vehicle``) accepts what a PX4 rover accepts
of a velocity setpoint: any body frame (BODY_NED, BODY_OFFSET_NED, BODY_FRD), position
ignored, velocity used, the yaw rate used or ignored (then 0). Anything else is refused with a
`SetpointRefused` whose ``reason`` the receiver counts.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ._link import _check_u8, mavlink2
from .ids import AUTOPILOT_COMPONENT

__all__ = [
    "UGV_FRAME",
    "UGV_TYPE_MASK",
    "BODY_FRAMES",
    "UGVSetpoint",
    "SetpointRefused",
    "encode_ugv_setpoint",
    "decode_ugv_setpoint",
]

M = mavlink2
_SetPositionTarget = M.MAVLink_set_position_target_local_ned_message

UGV_FRAME = M.MAV_FRAME_BODY_NED  # 8: velocities in the vehicle's body frame
# bits (POSITION_TARGET_TYPEMASK): x, y, z ignored (1, 2, 4); ax, ay, az ignored (64, 128, 256);
# yaw ignored (1024). vx, vy, vz (8, 16, 32) and yaw_rate (2048) are used.
UGV_TYPE_MASK = 1 | 2 | 4 | 64 | 128 | 256 | 1024  # = 1479
BODY_FRAMES = (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD)
_POSITION_IGNORED = 1 | 2 | 4
_VELOCITY_IGNORED = 8 | 16 | 32
_YAW_RATE_IGNORED = 2048
# the reasons decode_ugv_setpoint refuses a message for, in the order it checks them
REFUSAL_REASONS = ("wrong_msg_id", "wrong_target", "wrong_frame", "wrong_type_mask", "nonfinite")


@dataclass(frozen=True)
class UGVSetpoint:
    """What the UGV is told to do: drive forward at ``forward_m_s`` and turn at ``yaw_rate_rad_s``
    (positive = right, NED), both in the vehicle's body frame."""

    forward_m_s: float
    yaw_rate_rad_s: float


class SetpointRefused(ValueError):
    """A SET_POSITION_TARGET_LOCAL_NED that is not a UGV velocity setpoint for this vehicle.
    ``reason`` is one of ``REFUSAL_REASONS`` (what a receiver counts)."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"UGV setpoint refused ({reason}): {detail}")
        self.reason = reason


def encode_ugv_setpoint(sp: UGVSetpoint, time_boot_ms: int, target_system: int,
                        target_component: int = AUTOPILOT_COMPONENT) -> mavlink2.MAVLink_message:
    """The SET_POSITION_TARGET_LOCAL_NED message for ``sp`` (pack it with a FrameWriter).
    ValueError for a non-finite speed or rate (never sent) or a bad target id."""
    v, w = sp.forward_m_s, sp.yaw_rate_rad_s
    if not (isinstance(v, (int, float)) and isinstance(w, (int, float)) and math.isfinite(v) and math.isfinite(w)):
        raise ValueError(f"UGV setpoint must be finite numbers, got {sp!r}")
    if isinstance(time_boot_ms, bool) or not isinstance(time_boot_ms, int) or time_boot_ms < 0:
        raise ValueError(f"time_boot_ms must be an int >= 0, got {time_boot_ms!r}")
    return _SetPositionTarget(time_boot_ms & 0xFFFFFFFF, _check_u8("target_system", target_system),
                              _check_u8("target_component", target_component), UGV_FRAME, UGV_TYPE_MASK,
                              0.0, 0.0, 0.0, float(v), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, float(w))


def decode_ugv_setpoint(msg: mavlink2.MAVLink_message, target_system: int,
                        target_component: int = AUTOPILOT_COMPONENT) -> UGVSetpoint:
    """The setpoint ``msg`` carries for ``target_system`` (component ``target_component`` or 0,
    broadcast). Raises `SetpointRefused` naming why it is not one: another message, another
    vehicle, a frame that is not a body frame, a mask that does not command a velocity (position
    used, or the velocity ignored), or a non-finite value."""
    if type(msg) is not _SetPositionTarget:
        raise SetpointRefused("wrong_msg_id", f"{msg.get_type()} is not SET_POSITION_TARGET_LOCAL_NED")
    if msg.target_system != target_system or msg.target_component not in (0, target_component):
        raise SetpointRefused("wrong_target", f"for {msg.target_system}/{msg.target_component}, "
                                              f"this is {target_system}/{target_component}")
    if msg.coordinate_frame not in BODY_FRAMES:
        raise SetpointRefused("wrong_frame", f"coordinate_frame {msg.coordinate_frame} is not a body frame "
                                             f"{BODY_FRAMES}")
    mask = msg.type_mask
    if mask & _POSITION_IGNORED != _POSITION_IGNORED or mask & _VELOCITY_IGNORED:
        raise SetpointRefused("wrong_type_mask", f"type_mask {mask}: a velocity setpoint ignores the position "
                                                 f"(bits 0-2) and uses the velocity (bits 3-5)")
    rate = 0.0 if mask & _YAW_RATE_IGNORED else msg.yaw_rate
    if not all(math.isfinite(x) for x in (msg.vx, msg.vy, msg.vz, rate)):
        raise SetpointRefused("nonfinite", f"vx={msg.vx} vy={msg.vy} vz={msg.vz} yaw_rate={msg.yaw_rate}")
    return UGVSetpoint(float(msg.vx), float(rate))
