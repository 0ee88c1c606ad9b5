"""Observation telemetry: LOCAL_POSITION_NED, ATTITUDE_QUATERNION, OBSTACLE_DISTANCE, LANDING_TARGET."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from minesar.mavlink import (
    OBSTACLE_SECTORS,
    UINT16_UNKNOWN,
    AttitudeQuaternion,
    DownBeams,
    LandingTarget,
    LocalPositionNED,
    ObstacleScan,
    ObstacleSectors,
    TelemetryDecoder,
    TelemetryEncoder,
    beam_to_landing_angles,
    landing_angles_to_beam,
)
from minesar.sim.spec import UAV_DOWN_BEAM_ANGLES_DEG, UAV_FORWARD_BEAM_ANGLES_DEG, UGV_BEAM_ANGLES_DEG

KEY = bytes(range(32))
FWD = ObstacleSectors(UAV_FORWARD_BEAM_ANGLES_DEG, max_distance_m=20.0)
finite32 = st.floats(-1e4, 1e4, width=32)


def f32(x: float) -> float:
    return float(np.float32(x))


def one(dec: TelemetryDecoder, buf: bytes) -> object:
    out = dec.decode(buf)
    assert len(out) == 1, (out, dec.rejected)
    return out[0]


# --- position and attitude ------------------------------------------------------------------


@settings(max_examples=100, deadline=None)
@given(st.lists(finite32, min_size=6, max_size=6), st.integers(0, 2**32 - 1))
def test_local_position_ned_round_trip(v: list[float], t: int) -> None:
    p = LocalPositionNED(*v, time_boot_ms=t)
    assert one(TelemetryDecoder(), TelemetryEncoder().local_position_ned(p)) == p  # float32 inputs: exact


def test_local_position_quantisation_is_float32() -> None:
    p = LocalPositionNED(1.1, -2.2, -3.3, 0.1, 0.2, -0.3, 5)
    got = one(TelemetryDecoder(), TelemetryEncoder().local_position_ned(p))
    assert got == LocalPositionNED(*(f32(x) for x in (1.1, -2.2, -3.3, 0.1, 0.2, -0.3)), 5)


@settings(max_examples=100, deadline=None)
@given(st.lists(finite32, min_size=7, max_size=7), st.integers(0, 2**32 - 1))
def test_attitude_quaternion_round_trip(v: list[float], t: int) -> None:
    a = AttitudeQuaternion(*v, time_boot_ms=t)
    buf = TelemetryEncoder().attitude_quaternion(a)
    assert one(TelemetryDecoder(), buf) == a
    m = mavlink2.MAVLink(None, 0, 0).parse_char(buf)
    assert (m.q1, m.q2, m.q3, m.q4) == (a.w, a.x, a.y, a.z)  # w first, as MAVLink orders it


def test_encoder_refuses_nonfinite() -> None:
    enc = TelemetryEncoder()
    with pytest.raises(ValueError):
        enc.local_position_ned(LocalPositionNED(0, 0, float("nan"), 0, 0, 0))
    with pytest.raises(ValueError):
        enc.attitude_quaternion(AttitudeQuaternion(1, 0, 0, 0, float("inf"), 0, 0))


# --- OBSTACLE_DISTANCE ----------------------------------------------------------------------


@pytest.mark.parametrize("angles", [UAV_FORWARD_BEAM_ANGLES_DEG, UGV_BEAM_ANGLES_DEG])
def test_real_beam_layouts_fit_default_sectors(angles: tuple[float, ...]) -> None:
    s = ObstacleSectors(angles, max_distance_m=30.0)
    idx = s.sector_indices
    assert len(set(idx.tolist())) == len(angles)
    np.testing.assert_array_equal(idx, np.round(np.asarray(angles) / 5.0).astype(int) % 72)


def test_obstacle_distance_wire_format() -> None:
    ranges = [1.234, 20.0, float("inf"), float("nan"), 0.0, 5.0, 19.996, 7.77, 12.0]
    buf = TelemetryEncoder(obstacle_sectors=FWD).obstacle_distance(ranges, time_usec=99)
    m = mavlink2.MAVLink(None, 0, 0).parse_char(buf)
    assert m.get_type() == "OBSTACLE_DISTANCE" and m.id == 330
    assert len(m.distances) == OBSTACLE_SECTORS
    assert (m.min_distance, m.max_distance, m.increment, m.increment_f, m.angle_offset) == (0, 2000, 5, 5.0, 0.0)
    assert m.frame == mavlink2.MAV_FRAME_BODY_FRD and m.time_usec == 99
    idx = FWD.sector_indices
    d = np.array(m.distances)
    assert d[idx].tolist() == [123, 2001, 2001, UINT16_UNKNOWN, 0, 500, 2000, 777, 1200]
    others = np.setdiff1d(np.arange(72), idx)
    assert (d[others] == UINT16_UNKNOWN).all()  # sectors without a beam: unknown per the spec
    assert d[0] == 0 and d[72 - 12] == 123  # beam 0 deg -> sector 0, beam -60 deg -> sector 60


def test_obstacle_distance_decode_meanings() -> None:
    ranges = [1.234, 20.0, float("inf"), float("nan"), 0.0, 5.0, 19.996, 7.77, -1.0]
    dec = TelemetryDecoder()
    scan = one(dec, TelemetryEncoder(obstacle_sectors=FWD).obstacle_distance(ranges))
    assert isinstance(scan, ObstacleScan)
    got = scan.ranges_at(UAV_FORWARD_BEAM_ANGLES_DEG)
    assert got[0] == pytest.approx(1.23)
    assert math.isinf(got[1]) and math.isinf(got[2])  # at/over max range: nothing seen
    assert math.isnan(got[3])  # unknown
    assert got[4] == 0.0 and got[5] == 5.0 and got[6] == 20.0 and got[7] == pytest.approx(7.77)
    assert got[8] == 0.0  # below min_distance clips to it
    assert math.isnan(scan.ranges_at([2.5 + 5 * 3])[0])  # a sector without a beam


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 19.99), min_size=9, max_size=9))
def test_obstacle_distance_round_trip_within_cm(ranges: list[float]) -> None:
    scan = one(TelemetryDecoder(), TelemetryEncoder(obstacle_sectors=FWD).obstacle_distance(ranges))
    got = scan.ranges_at(UAV_FORWARD_BEAM_ANGLES_DEG)
    np.testing.assert_allclose(got, ranges, atol=0.005 + 1e-9, rtol=0)


def test_obstacle_distance_ugv_layout_with_min_distance() -> None:
    s = ObstacleSectors(UGV_BEAM_ANGLES_DEG, max_distance_m=12.0, min_distance_m=0.1)
    rng = np.random.default_rng(0)
    r = rng.uniform(0.1, 11.99, size=len(UGV_BEAM_ANGLES_DEG))
    scan = one(TelemetryDecoder(), TelemetryEncoder(obstacle_sectors=s).obstacle_distance(r))
    assert (scan.min_distance_cm, scan.max_distance_cm) == (10, 1200)
    np.testing.assert_allclose(scan.ranges_at(UGV_BEAM_ANGLES_DEG), r, atol=0.005 + 1e-9, rtol=0)


def test_obstacle_sectors_validation() -> None:
    with pytest.raises(ValueError, match="one sector"):
        ObstacleSectors((0.0, 1.0), max_distance_m=10.0)
    with pytest.raises(ValueError, match="outside"):
        ObstacleSectors((0.0, 100.0), max_distance_m=10.0, increment_deg=1.0)  # covers 72 deg only
    with pytest.raises(ValueError):
        ObstacleSectors((0.0,), max_distance_m=700.0)  # beyond uint16 cm
    with pytest.raises(ValueError):
        ObstacleSectors((0.0,), max_distance_m=1.0, min_distance_m=2.0)
    with pytest.raises(ValueError):
        FWD.to_distances([1.0] * 8)
    with pytest.raises(ValueError):
        FWD.to_distances(np.ones((9, 1)))
    assert FWD.to_distances([-np.inf] + [1.0] * 8)[FWD.sector_indices[0]] == 0  # clips up to min_distance
    with pytest.raises(ValueError):
        TelemetryEncoder().obstacle_distance([1.0] * 9)  # no sector map configured


def test_foreign_sector_layout_and_earth_frame() -> None:
    """A real vehicle's layout (10 deg sectors from -90 deg, north-aligned) still reads right."""
    d = [UINT16_UNKNOWN] * 72
    d[0], d[9], d[18] = 300, 450, 4001  # -90 deg, 0 deg, +90 deg
    mav = mavlink2.MAVLink(None, 1, 1)
    buf = mavlink2.MAVLink_obstacle_distance_message(1, 0, d, 10, 20, 4000, 0.0, -90.0, mavlink2.MAV_FRAME_GLOBAL).pack(mav)
    scan = one(TelemetryDecoder(), buf)
    assert scan.increment_deg == 10.0  # increment_f is 0: the uint8 increment is used
    got = scan.ranges_at([-90.0, 0.0, 90.0, 3.0, 180.0], yaw_deg=0.0)
    assert got[:4].tolist() == [3.0, 4.5, math.inf, 4.5] and math.isnan(got[4])
    # heading 90 deg east: the body's nose looks at the north-aligned sector of +90 deg
    assert math.isinf(scan.ranges_at([0.0], yaw_deg=90.0)[0])


def test_counter_clockwise_sectors() -> None:
    d = [UINT16_UNKNOWN] * 72
    d[1] = 250  # counter-clockwise increment: sector 1 is 5 deg to the LEFT of the nose
    mav = mavlink2.MAVLink(None, 1, 1)
    buf = mavlink2.MAVLink_obstacle_distance_message(1, 0, d, 5, 0, 4000, -5.0, 0.0, 12).pack(mav)
    got = one(TelemetryDecoder(), buf).ranges_at([-5.0, 5.0])
    assert got[0] == 2.5 and math.isnan(got[1])


def test_obstacle_distance_bad_geometry_rejected() -> None:
    mav = mavlink2.MAVLink(None, 1, 1)
    buf = mavlink2.MAVLink_obstacle_distance_message(1, 0, [100] * 72, 0, 0, 4000, 0.0, 0.0, 12).pack(mav)
    dec = TelemetryDecoder()
    assert dec.decode(buf) == [] and dec.rejected == {"bad_obstacle_geometry": 1}


# --- LANDING_TARGET -------------------------------------------------------------------------


def test_landing_angles_follow_ardupilot_convention() -> None:
    # ArduPilot AC_PrecLand: line of sight in body FRD ~ (-tan(angle_y), tan(angle_x), 1)
    for az, tilt in [(0.0, 45.0), (90.0, 45.0), (-40.0, 30.0), (20.0, 80.0)]:
        ax, ay = beam_to_landing_angles(az, tilt)
        los = np.array([-math.tan(ay), math.tan(ax), 1.0])
        los /= np.linalg.norm(los)
        a, t = math.radians(az), math.radians(tilt)
        np.testing.assert_allclose(los, [math.cos(t) * math.cos(a), math.cos(t) * math.sin(a), math.sin(t)], atol=1e-12)
    assert beam_to_landing_angles(0.0, 45.0) == pytest.approx((0.0, -math.pi / 4))
    assert beam_to_landing_angles(90.0, 45.0) == pytest.approx((math.pi / 4, 0.0))
    with pytest.raises(ValueError):
        beam_to_landing_angles(0.0, 0.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(-179.0, 179.0), st.floats(1.0, 89.0))
def test_landing_angles_inverse(az: float, tilt: float) -> None:
    got_az, got_tilt = landing_angles_to_beam(*beam_to_landing_angles(az, tilt))
    assert got_az == pytest.approx(az, abs=1e-9) and got_tilt == pytest.approx(tilt, abs=1e-9)


def test_landing_target_round_trip() -> None:
    t = LandingTarget(*beam_to_landing_angles(20.0, 35.0), distance=4.2, target_num=0, time_usec=123)
    buf = TelemetryEncoder().landing_target(t)
    got = one(TelemetryDecoder(), buf)
    assert got == LandingTarget(f32(t.angle_x), f32(t.angle_y), f32(4.2), 0, 123)
    m = mavlink2.MAVLink(None, 0, 0).parse_char(buf)
    assert m.id == 149 and m.frame == mavlink2.MAV_FRAME_BODY_FRD and m.position_valid == 1
    a, tl = math.radians(20.0), math.radians(35.0)
    expect = 4.2 * np.array([math.cos(tl) * math.cos(a), math.cos(tl) * math.sin(a), math.sin(tl)])
    np.testing.assert_allclose([m.x, m.y, m.z], expect, atol=1e-5)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.booleans(), min_size=7, max_size=7),
    st.lists(st.floats(0.125, 30.0, width=32), min_size=7, max_size=7),
    st.floats(10.0, 85.0),
)
def test_down_beam_detections_round_trip(flags: list[bool], ranges: list[float], tilt: float) -> None:
    beams = DownBeams(UAV_DOWN_BEAM_ANGLES_DEG, tilt_deg=tilt)
    enc, dec = TelemetryEncoder(), TelemetryDecoder()
    targets = beams.targets(ranges, np.array(flags, dtype=np.float32), time_usec=5)
    assert len(targets) == sum(flags)
    got = dec.decode(b"".join(enc.landing_target(t) for t in targets))
    victim, dist = beams.flags(got)
    np.testing.assert_array_equal(victim, np.array(flags, dtype=np.float32))
    expect = np.where(flags, np.array(ranges, dtype=np.float32), np.nan)
    np.testing.assert_array_equal(dist, expect.astype(np.float32))


def test_down_beams_must_be_distinguishable() -> None:
    with pytest.raises(ValueError, match="apart"):
        DownBeams(UAV_DOWN_BEAM_ANGLES_DEG, tilt_deg=90.0)  # all straight down: one direction
    with pytest.raises(ValueError):
        DownBeams((0.0, 0.5), tilt_deg=30.0)


def test_unmatched_landing_target_is_ignored_by_beams() -> None:
    beams = DownBeams(UAV_DOWN_BEAM_ANGLES_DEG, tilt_deg=30.0)
    stray = LandingTarget(*beam_to_landing_angles(10.0, 30.0), distance=3.0)  # between two beams
    assert beams.beam_of(stray) == -1
    victim, _ = beams.flags([stray])
    assert not victim.any()


# --- decoder behaviour ----------------------------------------------------------------------


def test_mixed_stream_signed() -> None:
    enc = TelemetryEncoder(obstacle_sectors=FWD, signing_key=KEY)
    p = LocalPositionNED(1, 2, -3, 0, 0, 0, 10)
    a = AttitudeQuaternion(1, 0, 0, 0, 0, 0, 0, 10)
    hb = mavlink2.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3)
    buf = (
        enc.local_position_ned(p)
        + enc.attitude_quaternion(a)
        + enc._writer.pack(hb)
        + enc.obstacle_distance([5.0] * 9)
        + enc.landing_target(LandingTarget(0.1, -0.5, 2.0))
    )
    dec = TelemetryDecoder(signing_key=KEY, source_system=1)
    out = dec.decode(buf)
    assert [type(x).__name__ for x in out] == ["LocalPositionNED", "AttitudeQuaternion", "ObstacleScan", "LandingTarget"]
    assert out[0] == p and out[1] == a
    assert dec.ignored == {"HEARTBEAT": 1} and not dec.rejected
    # wrong key / unsigned / other system
    assert TelemetryDecoder(signing_key=bytes(32)).decode(enc.local_position_ned(p)) == []
    unsigned = TelemetryEncoder().local_position_ned(p)
    dec2 = TelemetryDecoder(signing_key=KEY)
    assert dec2.decode(unsigned) == [] and dec2.rejected == {"unsigned": 1}
    dec3 = TelemetryDecoder(source_system=7)
    assert dec3.decode(unsigned) == [] and dec3.rejected == {"wrong_source": 1}


def test_decoder_rejects_nonfinite_and_garbage() -> None:
    mav = mavlink2.MAVLink(None, 1, 1)
    buf = mavlink2.MAVLink_local_position_ned_message(0, float("nan"), 0, 0, 0, 0, 0).pack(mav)
    good = TelemetryEncoder().local_position_ned(LocalPositionNED(0, 0, 0, 0, 0, 0))
    bad_crc = bytearray(good)
    bad_crc[12] ^= 0xFF
    dec = TelemetryDecoder()
    assert dec.decode(buf + bytes(bad_crc) + good[:9]) == []
    assert dec.rejected == {"nonfinite": 1, "bad_crc": 1, "truncated": 1}


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400))
def test_decoder_never_raises(data: bytes) -> None:
    dec = TelemetryDecoder()
    for x in dec.decode(data) + dec.decode(b"\xfd" + data):
        assert isinstance(x, (LocalPositionNED, AttitudeQuaternion, ObstacleScan, LandingTarget))
