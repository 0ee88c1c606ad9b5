"""MAVLink message layer: the whole MAVLink contract of MineSAR.

``commands`` (the UAV's SET_ATTITUDE_TARGET), ``ugv_setpoint`` (the UGV's
SET_POSITION_TARGET_LOCAL_NED), ``telemetry`` and ``observation`` (sensors in, observation out),
``episode`` (the worlds' episode protocol, NAMED_VALUE_INT) and ``ids`` (system and component ids).

Pure numpy + pymavlink (MAVLink 2, ``pymavlink.dialects.v20.common``); no torch, no zenoh, so
the simulator, the exported policy and the flight bridge can all import it.
"""
from .commands import (
    TYPE_MASK_IGNORE_ATTITUDE,
    CommandDecoder,
    CommandEncoder,
    CommandScales,
    RateThrustCommand,
    action_to_command,
    command_to_action,
)
from ._link import FrameReader, FrameWriter, signing_timestamp_now
from .telemetry import (
    OBSTACLE_SECTORS,
    UINT16_UNKNOWN,
    Attitude,
    AttitudeQuaternion,
    DistanceReading,
    DownBeams,
    LandingTarget,
    LocalPositionNED,
    ObstacleScan,
    ObstacleSectors,
    Telemetry,
    TelemetryDecoder,
    TelemetryEncoder,
    beam_quaternion,
    beam_to_landing_angles,
    landing_angles_to_beam,
)

__all__ = [
    "FrameReader",
    "FrameWriter",
    "signing_timestamp_now",
    "Attitude",
    "DistanceReading",
    "beam_quaternion",
    "TYPE_MASK_IGNORE_ATTITUDE",
    "CommandDecoder",
    "CommandEncoder",
    "CommandScales",
    "RateThrustCommand",
    "action_to_command",
    "command_to_action",
    "OBSTACLE_SECTORS",
    "UINT16_UNKNOWN",
    "AttitudeQuaternion",
    "DownBeams",
    "LandingTarget",
    "LocalPositionNED",
    "ObstacleScan",
    "ObstacleSectors",
    "Telemetry",
    "TelemetryDecoder",
    "TelemetryEncoder",
    "beam_to_landing_angles",
    "landing_angles_to_beam",
]
