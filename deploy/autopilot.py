"""How the bridge talks to each autopilot family it flies: PX4 and ArduPilot.

Both read the same SET_ATTITUDE_TARGET (body rates + thrust, type_mask 128), but differ in
- the mode that accepts it: PX4 OFFBOARD (main mode 6, only with a live setpoint stream);
  ArduCopter GUIDED_NOGPS (20; GUIDED, 4, would need a position estimate), ArduRover GUIDED (15);
- how modes are numbered: PX4 ``main << 16 | sub << 24`` in custom_mode, ArduPilot one number
  per vehicle type (ArduCopter/mode.h, Rover/mode.h). The bridge's PX4 "HOLD" request
  (DO_SET_MODE 1, 4, 3) would mean AUTO on ArduCopter, and OFFBOARD (1, 6) RTL;
- what must be configured first (ArduCopter): ``GUID_OPTIONS`` bit 3 (8) so the thrust field
  is thrust, not a climb rate (ArduCopter/mode.h, Option::SetAttitudeTarget_ThrustAsThrust);
  ``ATC_ANGLE_BOOST = 0`` so the firmware adds no tilt compensation to the policy's thrust
  (ModeGuided::angle_control_run -> set_throttle_out(thrust, apply_angle_boost=true));
  and it reads ``MOT_THST_HOVER``, the airframe's hover throttle: the policy's thrust is scaled by
  MOT_THST_HOVER / the manifest's hover thrust, so an airframe with thrust to spare (it hovers
  lower) keeps that margin for attitude control instead of climbing;
- streams: ArduPilot sends telemetry only when asked (MAV_CMD_SET_MESSAGE_INTERVAL);
- order: PX4 refuses OFFBOARD without setpoints, so the bridge streams, arms, then switches;
  ArduPilot accepts GUIDED_NOGPS on the ground, so the bridge switches, then arms.
Hold (the UAV has arrived): PX4 AUTO.LOITER; ArduCopter BRAKE (17: holds position with no pilot
input; ALT_HOLD and LOITER would follow the RC throttle), ArduRover HOLD (4).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink2

from deploy import px4

M = mavlink2

# ArduCopter/mode.h, Rover/mode.h
COPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 7: "CIRCLE",
                9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE", 18: "THROW",
                19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG",
                25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL", 28: "TURTLE"}
ROVER_MODES = {0: "MANUAL", 1: "ACRO", 3: "STEERING", 4: "HOLD", 5: "LOITER", 6: "FOLLOW", 7: "SIMPLE", 9: "CIRCLE",
               10: "AUTO", 11: "RTL", 12: "SMART_RTL", 15: "GUIDED", 16: "INITIALISING"}
COPTER_GUIDED_NOGPS, COPTER_BRAKE = 20, 17
ROVER_GUIDED, ROVER_HOLD = 15, 4
GUID_OPTIONS_THRUST_AS_THRUST = 8  # bit 3
HOVER_PARAM = "MOT_THST_HOVER"     # ArduCopter's hover throttle (learnt in flight with MOT_HOVER_LEARN)
HOVER_RANGE = (0.05, 0.9)


@dataclass(frozen=True)
class RequiredParam:
    """A parameter the bridge needs set: ``ok(value)`` tells, ``fix(value)`` gives what to set."""

    name: str
    ok: Callable[[float], bool]
    fix: Callable[[float], float]
    why: str
    integer: bool = True
    settable: bool = True   # False: a property of the vehicle, read and checked, never set by the bridge


@dataclass(frozen=True)
class Profile:
    """One autopilot family's conventions, as the bridge uses them."""

    name: str
    fly_mode: int                       # custom_mode in which setpoints are flown
    hold_mode: int                      # custom_mode the bridge asks for when the UAV arrives
    mode_names: Callable[[int], str]
    mode_params: Callable[[int], tuple[float, float, float]]  # DO_SET_MODE param1..3 for a custom_mode
    mode_before_arm: bool               # switch to fly_mode, then arm (ArduPilot); else arm, then switch (PX4)
    needs_setpoints_for_mode: bool      # PX4 refuses OFFBOARD without a live stream
    required: tuple[RequiredParam, ...] = ()
    streams: tuple[int, ...] = ()       # message ids to request (SET_MESSAGE_INTERVAL) at the control rate
    # After the UAV's part of an episode ends (arrival, crash, timeout), keep sending the stand's
    # level attitude target at hover thrust until the next start, instead of stopping the setpoints
    # (and asking hold_mode on arrival). ArduCopter keeps flying the last body rates for GUID_TIMEOUT
    # (3 s) after the setpoints stop, and BRAKE tilts to stop a vehicle the stand already holds:
    # either way its attitude target leaves the held pose and its integrators wind up (its crash
    # check read "AngErr=141>30"), and the next episode starts from that state (docs/deploy.md, "The
    # harness, not the policy"). PX4 falls back to HOLD by itself and deploy.sitl disarms a crash.
    stand_after_end: bool = False


def _px4_params(mode: int) -> tuple[float, float, float]:
    return float(px4.BASE_CUSTOM), float((mode >> 16) & 0xFF), float((mode >> 24) & 0xFF)


def _ap_params(mode: int) -> tuple[float, float, float]:
    return float(px4.BASE_CUSTOM), float(mode), 0.0


PX4 = Profile("PX4", px4.MODE_OFFBOARD, px4.MODE_HOLD, px4.mode_name, _px4_params, mode_before_arm=False,
              needs_setpoints_for_mode=True)

_AP_STREAMS = (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
               M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)

ARDUCOPTER = Profile(
    "ArduCopter", COPTER_GUIDED_NOGPS, COPTER_BRAKE, lambda m: COPTER_MODES.get(m, f"mode{m}"), _ap_params,
    mode_before_arm=True, needs_setpoints_for_mode=False, stand_after_end=True,
    required=(
        RequiredParam("GUID_OPTIONS", lambda v: int(v) & GUID_OPTIONS_THRUST_AS_THRUST != 0,
                      lambda v: float(int(v) | GUID_OPTIONS_THRUST_AS_THRUST),
                      "bit 3 (8) makes SET_ATTITUDE_TARGET thrust a thrust; without it ArduCopter reads it as a climb rate"),
        RequiredParam("ATC_ANGLE_BOOST", lambda v: v == 0, lambda v: 0.0,
                      "0: no angle boost added to the policy's thrust (the policy compensates tilt itself)"),
        RequiredParam(HOVER_PARAM, lambda v: HOVER_RANGE[0] <= v <= HOVER_RANGE[1], lambda v: v,
                      f"the throttle that hovers this airframe ({HOVER_RANGE[0]:g}-{HOVER_RANGE[1]:g}): the bridge "
                      "scales the policy's thrust so that its hover is the vehicle's", integer=False, settable=False),
    ),
    streams=_AP_STREAMS)

ARDUROVER = Profile("ArduRover", ROVER_GUIDED, ROVER_HOLD, lambda m: ROVER_MODES.get(m, f"mode{m}"), _ap_params,
                    mode_before_arm=True, needs_setpoints_for_mode=False, streams=_AP_STREAMS)


def profile_for(heartbeat: mavlink2.MAVLink_heartbeat_message) -> Profile | None:
    """The profile for a vehicle's HEARTBEAT, or None for an autopilot the bridge cannot fly."""
    if heartbeat.autopilot == M.MAV_AUTOPILOT_PX4:
        return PX4
    if heartbeat.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA:
        if heartbeat.type in (M.MAV_TYPE_GROUND_ROVER, M.MAV_TYPE_SURFACE_BOAT):
            return ARDUROVER
        return ARDUCOPTER
    return None
