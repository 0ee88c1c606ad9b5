import math

import numpy as np
import pytest

from minesar.mavlink.commands import CommandScales, RateThrustCommand
from minesar.sim.uav import UAVDynamics, UAVParams, UAVState
from minesar.sim.ugv import UGVParams, UGVState, ugv_step

SC = CommandScales()


def run(cmd, seconds, state=None, params=UAVParams()):
    s = state or UAVState(0.0, 0.0, 2.0)
    dyn = UAVDynamics(params, SC)
    for _ in range(int(seconds * 10)):
        dyn.step(s, cmd, 0.1)
    return s


def test_hover_thrust_holds_altitude():
    s = run(RateThrustCommand(0, 0, 0, SC.hover_thrust), 10.0)
    assert abs(s.altitude - 2.0) < 1e-9 and abs(s.x) < 1e-9 and abs(s.y) < 1e-9


def test_more_thrust_climbs_less_sinks():
    assert run(RateThrustCommand(0, 0, 0, 0.6), 1.0).altitude > 2.1
    assert run(RateThrustCommand(0, 0, 0, 0.4), 1.0).altitude < 1.9


def test_yaw_rate_turns_heading():
    s = run(RateThrustCommand(0, 0, 0.5, SC.hover_thrust), 1.0)
    # 0.5 rad/s for 1 s minus the rate-loop lag (tau = 0.05 s)
    assert 0.5 - 0.05 * 0.5 - 0.01 < s.yaw < 0.5
    s = run(RateThrustCommand(0, 0, -1.0, SC.hover_thrust), 1.0)
    assert s.yaw < -0.9


def test_pitch_down_accelerates_forward_roll_right_accelerates_right():
    # nose down = negative pitch rate (z down, y right frame)
    s = UAVState(0, 0, 2.0)
    dyn = UAVDynamics(UAVParams(), SC)
    dyn.step(s, RateThrustCommand(0, -1.0, 0, SC.hover_thrust), 0.1)
    for _ in range(5):
        dyn.step(s, RateThrustCommand(0, 0, 0, SC.hover_thrust), 0.1)
    assert s.vx > 0.3 and abs(s.vy) < 1e-6
    s = UAVState(0, 0, 2.0)
    dyn.step(s, RateThrustCommand(1.0, 0, 0, SC.hover_thrust), 0.1)
    for _ in range(5):
        dyn.step(s, RateThrustCommand(0, 0, 0, SC.hover_thrust), 0.1)
    assert s.vy > 0.3 and abs(s.vx) < 1e-6


def test_tilt_forward_follows_yaw():
    s = UAVState(0, 0, 2.0, yaw=math.pi / 2)  # facing +y
    dyn = UAVDynamics(UAVParams(), SC)
    dyn.step(s, RateThrustCommand(0, -1.0, 0, SC.hover_thrust), 0.1)
    for _ in range(5):
        dyn.step(s, RateThrustCommand(0, 0, 0, SC.hover_thrust), 0.1)
    assert s.vy > 0.3 and abs(s.vx) < 1e-6


def test_tilt_limit_and_drag_bound_speed():
    p = UAVParams(max_tilt_deg=20.0)
    s = run(RateThrustCommand(0, -2.0, 0, 0.55), 6.0, params=p)
    assert s.tilt <= math.radians(20.0) + 1e-6
    # terminal horizontal speed with linear drag is about g*tan(tilt)/drag
    assert abs(math.hypot(s.vx, s.vy)) < 9.81 * math.tan(math.radians(20.0)) / p.drag * 1.2


def test_quaternion_stays_unit():
    s = run(RateThrustCommand(1.3, -0.7, 0.9, 0.5), 5.0)
    assert abs(s.qw ** 2 + s.qx ** 2 + s.qy ** 2 + s.qz ** 2 - 1.0) < 1e-9


def test_ugv_table_actions():
    s = UGVState(0, 0, 0)
    ugv_step(s, 4, UGVParams(), 1.0)  # action id 5 in the paper: 3 m/s straight
    assert np.allclose([s.x, s.y, s.yaw], [3.0, 0.0, 0.0])
    s = UGVState(0, 0, 0)
    ugv_step(s, 0, UGVParams(turn_rate=1.0), 0.5)  # 1.5 m/s turning left (-1)
    assert s.yaw < 0 and s.y < 0 and s.x > 0
    s = UGVState(0, 0, 0)
    ugv_step(s, 7, UGVParams(), 1.0)  # 0.75 m/s turning right
    assert s.yaw > 0 and s.y > 0
    # arc length is exact: a full circle comes back
    s = UGVState(0, 0, 0)
    for _ in range(int(2 * math.pi / 0.1 + 0.5)):
        ugv_step(s, 2, UGVParams(turn_rate=1.0), 0.1)
    assert math.hypot(s.x, s.y) < 0.1


def test_dead_time_flies_the_previous_command_first():
    # yaw: no tilt limit in the way; 1 rad/s from t = 0.1 s, with the firmware's dead time or none
    def yaws(delay: float) -> list[float]:
        s, dyn, out = UAVState(0.0, 0.0, 2.0), UAVDynamics(UAVParams(rate_delay_s=delay, rate_tau=0.02), SC), []
        for i in range(5):
            dyn.step(s, RateThrustCommand(0, 0, 1.0 if i else 0.0, SC.hover_thrust), 0.1)
            out.append(s.yaw)
        return out
    plain, late = yaws(0.0), yaws(0.064)
    assert late[0] == plain[0] == 0.0
    # every step turns 64 ms less, once: the command of the step before flies first
    assert late[1] == pytest.approx(plain[1] - 0.064 * 1.0, abs=0.01)
    assert late[4] - late[1] == pytest.approx(plain[4] - plain[1], abs=0.01)
    assert late[4] == pytest.approx(plain[4] - 0.064, abs=0.01)


def test_dead_time_is_within_one_control_step():
    dyn = UAVDynamics(UAVParams(rate_delay_s=0.1), SC)
    with pytest.raises(ValueError, match="below the control step"):
        dyn.step(UAVState(0.0, 0.0, 2.0), RateThrustCommand(0, 0, 0, SC.hover_thrust), 0.1)


def test_the_yaw_axis_can_lag_on_its_own():
    # a 1 rad/s step on roll and yaw together: with yaw_rate_tau the yaw rate rises on its own
    # time constant (first order: 1 - exp(-t / tau)) while roll keeps rate_tau's
    def rates(**kw) -> tuple[float, float]:
        s, dyn = UAVState(0.0, 0.0, 2.0), UAVDynamics(UAVParams(rate_tau=0.02, substeps=40, **kw), SC)
        dyn.step(s, RateThrustCommand(0.2, 0, 1.0, SC.hover_thrust), 0.1)
        return s.p, s.r
    p0, r0 = rates()
    p1, r1 = rates(yaw_rate_tau=0.4)
    assert p1 == pytest.approx(p0) and r0 == pytest.approx(1 - math.exp(-0.1 / 0.02), abs=0.02)
    assert r1 == pytest.approx(1 - math.exp(-0.1 / 0.4), abs=0.02)   # ~0.22 of the step after 0.1 s
    assert rates(yaw_rate_tau=None) == (p0, r0)
