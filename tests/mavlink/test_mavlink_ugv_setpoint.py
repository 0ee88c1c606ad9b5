"""minesar.mavlink.ugv_setpoint: the UGV velocity setpoint through the wire and every refusal."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from minesar.mavlink import FrameReader, FrameWriter
from minesar.mavlink.ids import BRIDGE_COMPONENT, BRIDGE_SYSTEM_ID, UGV_SYSTEM_ID
from minesar.mavlink.ugv_setpoint import (UGV_FRAME, UGV_TYPE_MASK, SetpointRefused, UGVSetpoint,
                                          decode_ugv_setpoint, encode_ugv_setpoint)


def wire(msg) -> M.MAVLink_message:
    (got,) = FrameReader().read(FrameWriter(BRIDGE_SYSTEM_ID, BRIDGE_COMPONENT).pack(msg))
    return got


@pytest.mark.parametrize("sp", [UGVSetpoint(3.0, 0.0), UGVSetpoint(1.5, -1.0), UGVSetpoint(-0.75, 0.5),
                                UGVSetpoint(0.0, 0.0)])
def test_round_trip(sp) -> None:
    m = wire(encode_ugv_setpoint(sp, 4242, UGV_SYSTEM_ID))
    assert (m.coordinate_frame, m.type_mask) == (M.MAV_FRAME_BODY_NED, 1479) == (UGV_FRAME, UGV_TYPE_MASK)
    assert (m.target_system, m.target_component, m.time_boot_ms) == (UGV_SYSTEM_ID, 1, 4242)
    assert (m.vy, m.vz, m.x, m.y, m.z, m.afx, m.yaw) == (0.0,) * 7
    assert decode_ugv_setpoint(m, UGV_SYSTEM_ID) == sp  # float32 on the wire: these values are exact


def test_the_mask_commands_velocity_and_yaw_rate_only() -> None:
    b = M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE | M.POSITION_TARGET_TYPEMASK_Z_IGNORE \
        | M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE \
        | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    assert UGV_TYPE_MASK == b


def sp_msg(frame=UGV_FRAME, mask=UGV_TYPE_MASK, vx=1.5, vy=0.0, rate=-1.0, target=UGV_SYSTEM_ID, comp=1):
    return wire(M.MAVLink_set_position_target_local_ned_message(0, target, comp, frame, mask, 0, 0, 0, vx, vy, 0, 0,
                                                                0, 0, 0, rate))


@pytest.mark.parametrize("msg, reason", [
    (M.MAVLink_set_attitude_target_message(0, 2, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.5), "wrong_msg_id"),
    (dict(target=3), "wrong_target"),
    (dict(comp=191), "wrong_target"),
    (dict(frame=M.MAV_FRAME_LOCAL_NED), "wrong_frame"),
    (dict(mask=0), "wrong_type_mask"),                       # position used: a position setpoint
    (dict(mask=UGV_TYPE_MASK | 8 | 16 | 32), "wrong_type_mask"),  # velocity ignored: nothing commanded
    (dict(mask=UGV_TYPE_MASK & ~4), "wrong_type_mask"),       # z position used
    (dict(vx=math.nan), "nonfinite"),
    (dict(vy=math.inf), "nonfinite"),
    (dict(rate=math.nan), "nonfinite"),
])
def test_setpoints_that_are_not_ours_are_refused_with_a_reason(msg, reason) -> None:
    m = sp_msg(**msg) if isinstance(msg, dict) else wire(msg)
    with pytest.raises(SetpointRefused, match=rf"UGV setpoint refused \({reason}\)") as e:
        decode_ugv_setpoint(m, UGV_SYSTEM_ID)
    assert e.value.reason == reason


def test_what_a_px4_rover_also_accepts() -> None:
    """Any body frame, broadcast component, and the yaw rate ignored (then zero, even if NaN)."""
    for frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD):
        assert decode_ugv_setpoint(sp_msg(frame=frame), UGV_SYSTEM_ID) == UGVSetpoint(1.5, -1.0)
    assert decode_ugv_setpoint(sp_msg(comp=0), UGV_SYSTEM_ID) == UGVSetpoint(1.5, -1.0)
    assert decode_ugv_setpoint(sp_msg(mask=UGV_TYPE_MASK | 2048, rate=math.nan), UGV_SYSTEM_ID) == UGVSetpoint(1.5, 0.0)


@pytest.mark.parametrize("sp, t, target, match", [
    (UGVSetpoint(math.nan, 0.0), 0, 2, "must be finite numbers"),
    (UGVSetpoint(1.0, math.inf), 0, 2, "must be finite numbers"),
    (UGVSetpoint("1", 0.0), 0, 2, "must be finite numbers"),
    (UGVSetpoint(1.0, 0.0), -1, 2, "time_boot_ms must be an int >= 0"),
    (UGVSetpoint(1.0, 0.0), 0, 256, "target_system must be an int in 0..255"),
])
def test_bad_setpoints_are_not_sent(sp, t, target, match) -> None:
    with pytest.raises(ValueError, match=match):
        encode_ugv_setpoint(sp, t, target)
