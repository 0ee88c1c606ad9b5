"""minesar.rotation: the one reading of Euler angles from a (w, x, y, z) quaternion."""
from __future__ import annotations

import math

import numpy as np
import pytest

from minesar.rotation import roll_pitch_yaw_rad, yaw_rad


def _quaternion_zyx(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Yaw about z, then pitch about y, then roll about x (MAVLink's ATTITUDE order)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def test_euler_angles_round_trip_through_a_quaternion():
    rng = np.random.default_rng(0)
    for roll, pitch, yaw in rng.uniform([-3.0, -1.5, -3.1], [3.0, 1.5, 3.1], size=(200, 3)):
        q = _quaternion_zyx(roll, pitch, yaw)
        assert roll_pitch_yaw_rad(*q) == pytest.approx((roll, pitch, yaw), abs=1e-9)
        assert yaw_rad(*q) == pytest.approx(yaw, abs=1e-9)
        # -q is the same rotation
        assert roll_pitch_yaw_rad(*(-c for c in q)) == pytest.approx((roll, pitch, yaw), abs=1e-9)


def test_pitch_survives_rounding_past_the_pole():
    s = math.sqrt(0.5) * (1 + 1e-12)  # 2 (w y - z x) a hair above 1
    roll, pitch, yaw = roll_pitch_yaw_rad(s, 0.0, s, 0.0)
    assert pitch == pytest.approx(math.pi / 2)


def test_the_world_the_sitl_quad_and_the_readings_share_the_heading():
    from deploy.quad import MotorQuad
    from minesar.sim import make_env
    from minesar.sim.uav import UAVState

    q = _quaternion_zyx(0.2, -0.1, 1.3)
    uav, quad = UAVState(0.0, 0.0, 2.0), MotorQuad()
    for body in (uav, quad):
        body.qw, body.qx, body.qy, body.qz = q
        assert body.yaw == pytest.approx(1.3)
    env = make_env("original", seed=0)
    env.reset(seed=0)
    env.uav.qw, env.uav.qx, env.uav.qy, env.uav.qz = q
    r = env.sensors("uav")
    assert (r.roll_rad, r.pitch_rad, r.yaw_rad) == pytest.approx((0.2, -0.1, 1.3))


def test_same_hemisphere_keeps_the_attitude_and_takes_the_references_sign():
    from minesar.rotation import same_hemisphere
    q = (math.cos(2.0), 0.1, -0.2, math.sin(2.0))   # w < 0
    n = math.sqrt(sum(v * v for v in q))
    q = tuple(v / n for v in q)
    flipped = same_hemisphere(q, (1.0, 0.0, 0.0, 0.0))
    assert flipped == tuple(-v for v in q) and flipped[0] > 0
    assert roll_pitch_yaw_rad(*flipped) == pytest.approx(roll_pitch_yaw_rad(*q))   # one attitude
    assert same_hemisphere(q, q) == q
    assert same_hemisphere(flipped, q) == q
