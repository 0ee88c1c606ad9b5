"""PX4's MAVLink conventions that clients rely on: custom-mode encoding, commands, results.

PX4 puts its flight mode into HEARTBEAT.custom_mode as ``main_mode << 16 | sub_mode << 24``
(px4_custom_mode.h); QGroundControl and MAVSDK decode it that way. "Hold" is AUTO.LOITER,
"Offboard" is main mode 6. Base mode carries MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and, when
armed, MAV_MODE_FLAG_SAFETY_ARMED.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
AUTO_READY, AUTO_TAKEOFF, AUTO_LOITER, AUTO_MISSION, AUTO_RTL, AUTO_LAND = 1, 2, 3, 4, 5, 6


def custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


MODE_HOLD = custom_mode(MAIN_AUTO, AUTO_LOITER)
MODE_OFFBOARD = custom_mode(MAIN_OFFBOARD)

_NAMES = {MODE_HOLD: "HOLD", MODE_OFFBOARD: "OFFBOARD", custom_mode(MAIN_MANUAL): "MANUAL",
          custom_mode(MAIN_POSCTL): "POSCTL", custom_mode(MAIN_ALTCTL): "ALTCTL",
          custom_mode(MAIN_AUTO, AUTO_LAND): "LAND", custom_mode(MAIN_AUTO, AUTO_RTL): "RTL"}


def mode_name(mode: int) -> str:
    main, sub = (mode >> 16) & 0xFF, (mode >> 24) & 0xFF
    return _NAMES.get(mode, f"main{main}.sub{sub}")


def mode_from_command(param2: float, param3: float) -> int:
    """DO_SET_MODE's custom main (param2) and sub (param3) mode as a custom_mode value."""
    return custom_mode(int(param2) & 0xFF, int(param3) & 0xFF)


CMD_ARM_DISARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM          # 400
CMD_DO_SET_MODE = mavlink2.MAV_CMD_DO_SET_MODE                   # 176
CMD_REQUEST_MESSAGE = mavlink2.MAV_CMD_REQUEST_MESSAGE           # 512
CMD_SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
CMD_REQUEST_CAPABILITIES = mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES  # 520
FORCE_DISARM_MAGIC = 21196  # param2 of ARM_DISARM that forces a disarm in flight (PX4, ArduPilot)

ACCEPTED = mavlink2.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink2.MAV_RESULT_DENIED
UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED
FAILED = mavlink2.MAV_RESULT_FAILED
RESULT_NAMES = {ACCEPTED: "ACCEPTED", TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED", DENIED: "DENIED",
                UNSUPPORTED: "UNSUPPORTED", FAILED: "FAILED", mavlink2.MAV_RESULT_IN_PROGRESS: "IN_PROGRESS"}

BASE_CUSTOM = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
BASE_ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
