"""The attitude reference (deploy/reference.py): the policy's rate commands through the training
vehicle's own attitude dynamics, sent as SET_ATTITUDE_TARGET quaternions (type_mask 0)."""
from __future__ import annotations

import dataclasses
import math

import pytest
from pymavlink.dialects.v20 import common as M

from deploy.bridge import _to_local_q, _to_mine
from deploy.reference import AttitudeReference
from minesar.mavlink import FrameReader
from minesar.mavlink.telemetry import AttitudeQuaternion
from minesar.mavlink.commands import TYPE_MASK_ATTITUDE_AND_RATES, CommandEncoder, CommandScales, RateThrustCommand
from minesar.sim.uav import UAVDynamics, UAVParams, UAVState

PARAMS = dataclasses.asdict(UAVParams())


def tilt_deg(q) -> float:
    w, x, y, z = q
    return math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y)))))


def test_full_roll_rate_stops_at_the_training_tilt_limit() -> None:
    ref = AttitudeReference(PARAMS, CommandScales(), 10.0)
    ref.reset((1.0, 0.0, 0.0, 0.0))
    tilts = [tilt_deg(ref.step(RateThrustCommand(2.0, 0.0, 0.0, 0.5))[0]) for _ in range(20)]
    assert max(tilts) <= UAVParams().max_tilt_deg + 1e-6  # 2 rad/s for 2 s would be 229 deg
    assert tilts[-1] > UAVParams().max_tilt_deg - 1.0     # and it does get there


def test_it_is_the_training_vehicle_attitude_for_attitude() -> None:
    ref = AttitudeReference(PARAMS, CommandScales(), 10.0)
    ref.reset((1.0, 0.0, 0.0, 0.0))
    train, s = UAVDynamics(UAVParams(), CommandScales()), UAVState(3.0, 0.0, 2.0)
    for i in range(30):
        c = RateThrustCommand(0.4 * math.sin(i), -0.8, 1.0, 0.5)
        q, rates = ref.step(c)
        train.step(s, c, 0.1)
        assert q == pytest.approx(s.quaternion(), abs=1e-12) and rates == pytest.approx((s.p, s.q, s.r), abs=1e-12)
    assert s.tilt > 0.3   # it went somewhere: the comparison is not of two vehicles at rest


def test_it_starts_at_the_measured_attitude_and_refuses_to_run_before() -> None:
    ref = AttitudeReference(PARAMS, CommandScales(), 10.0)
    with pytest.raises(RuntimeError, match="before reset"):
        ref.step(RateThrustCommand(0.0, 0.0, 0.0, 0.5))
    c, s = math.cos(0.4), math.sin(0.4)
    ref.reset((c, 0.0, 0.0, s))
    q, _ = ref.step(RateThrustCommand(0.0, 0.0, 0.0, 0.5))
    assert q == pytest.approx((c, 0.0, 0.0, s), abs=1e-9)


def test_mine_frame_attitudes_go_back_to_the_autopilot_frame() -> None:
    off = (3.0, -2.0, 0.5, 1.1)
    q_local = (0.9, 0.1, -0.2, 0.3)
    n = math.sqrt(sum(v * v for v in q_local))
    q_local = tuple(v / n for v in q_local)
    mine = _to_mine(AttitudeQuaternion(*q_local, 0.0, 0.0, 0.0, 0), off)
    assert _to_local_q((mine.w, mine.x, mine.y, mine.z), off) == pytest.approx(q_local, abs=1e-12)
    assert _to_local_q(q_local, None) == q_local


def test_attitude_targets_on_the_wire() -> None:
    enc = CommandEncoder(255, 190, 1, 1)
    q = (math.cos(0.1), math.sin(0.1), 0.0, 0.0)
    (m,) = FrameReader().read(enc.encode_attitude(q, RateThrustCommand(0.3, -0.2, 0.1, 0.55), 1234))
    assert m.get_type() == "SET_ATTITUDE_TARGET" and m.type_mask == TYPE_MASK_ATTITUDE_AND_RATES == 0
    assert tuple(m.q) == pytest.approx(q, abs=1e-6) and m.time_boot_ms == 1234
    assert (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust) == pytest.approx((0.3, -0.2, 0.1, 0.55),
                                                                                          abs=1e-6)
    assert not m.type_mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
    for bad in ((1.0, 1.0, 0.0, 0.0), (float("nan"), 0.0, 0.0, 1.0)):
        with pytest.raises(ValueError, match="unit quaternion"):
            enc.encode_attitude(bad, RateThrustCommand(0.0, 0.0, 0.0, 0.5), 0)
    with pytest.raises(ValueError, match="thrust"):
        enc.encode_attitude(q, RateThrustCommand(0.0, 0.0, 0.0, 1.5), 0)
