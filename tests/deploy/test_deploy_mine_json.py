"""The mine world as ArduPilot's JSON backend, without the firmware: the motor-level body, the
wire formats SIM_JSON reads and writes, and the frame map that keeps the EKF's world continuous."""
from __future__ import annotations

import math
import re
import struct

import numpy as np
import pytest

from deploy.bridge import _to_mine
from deploy.mine_json import SERVO_FORMAT, SERVO_MAGIC, FrameMap, json_frame, parse_servo
from deploy.quad import MotorQuad, QuadParams
from minesar.mavlink.telemetry import AttitudeQuaternion, LocalPositionNED


def settle(q: MotorQuad, pwm, seconds: float, dt: float = 1 / 400) -> None:
    for _ in range(int(seconds / dt)):
        q.step(pwm, dt)


def test_thrust_curve_inverts_ardupilots_linearisation() -> None:
    P = QuadParams()
    for f in (0.0, 0.05, 0.3, 0.5, 0.77, 1.0):
        assert P.thrust_fraction(P.pwm_for(f)) == pytest.approx(f, abs=1e-9)
    assert P.thrust_fraction(1000) == 0.0 and P.thrust_fraction(P.pwm_min + 0.1 * 1000) == 0.0  # below spin-min
    assert P.thrust_fraction(2000) == 1.0
    assert P.pwm_min < P.pwm_for(0.5) < P.pwm_max
    fw = P.firmware_params()
    assert fw["MOT_THST_EXPO"] == P.expo and fw["MOT_SPIN_MIN"] == P.spin_min and fw["FRAME_TYPE"] == 1


def test_hover_and_specific_force() -> None:
    q = MotorQuad()
    hover = [q.p.pwm_for(q.p.hover_thrust)] * 4
    q.thrust = [q.motor_max * q.p.hover_thrust] * 4  # motors already spun up
    settle(q, hover, 1.0)
    assert abs(q.vz) < 1e-3 and abs(q.z) < 1e-2          # hovers at the policy's hover thrust
    ax, ay, az = q.accel_body
    assert abs(ax) < 1e-6 and abs(ay) < 1e-6 and az == pytest.approx(-9.81, abs=1e-3)  # the IMU reads thrust, not g
    q2 = MotorQuad()
    settle(q2, [1000] * 4, 0.5)                           # motors off: free fall, accelerometer ~0 (drag only)
    assert q2.vz > 3.0 and abs(q2.accel_body[2]) == pytest.approx(q2.p.drag * q2.vz, rel=1e-2)  # only drag


def test_x_mixing_signs() -> None:
    P = QuadParams()
    lo, hi = P.pwm_for(0.45), P.pwm_for(0.55)
    cases = {  # motors: 1 front-right CCW, 2 back-left CCW, 3 front-left CW, 4 back-right CW
        "right up -> roll left (negative p)": ([hi, lo, lo, hi], lambda q: q.wx < -0.1 and abs(q.wy) < 1e-6),
        "front up -> pitch up (positive q)": ([hi, lo, hi, lo], lambda q: q.wy > 0.1 and abs(q.wx) < 1e-6),
        "CCW up -> yaw right (positive r)": ([hi, hi, lo, lo], lambda q: q.wz > 0.01 and abs(q.wx) < 1e-6),
    }
    for what, (pwm, ok) in cases.items():
        q = MotorQuad()
        settle(q, pwm, 0.1)
        assert ok(q), (what, q.wx, q.wy, q.wz)


def test_servo_packet_parsing() -> None:
    pkt = struct.pack(SERVO_FORMAT, SERVO_MAGIC, 400, 7, *([1500] * 16))
    assert parse_servo(pkt) == (400, 7, tuple([1500] * 16))
    assert parse_servo(pkt[:-2]) is None                                          # short
    assert parse_servo(struct.pack(SERVO_FORMAT, 29569, 400, 7, *([1500] * 16))) is None  # 32-channel magic
    assert parse_servo(struct.pack(SERVO_FORMAT, SERVO_MAGIC, 0, 7, *([1500] * 16))) is None  # no frame rate


def sim_json_parse(line: str) -> dict:
    """What SIM_JSON::parse_sensors reads: strstr for the section then the key, skip `key":`, then
    atof / sscanf("[%f, %f, %f]"). Fails (KeyError / ValueError) where the C parser would."""
    out = {}
    for section, key, n in (("", "timestamp", 0), ("imu", "gyro", 3), ("imu", "accel_body", 3), ("", "position", 3),
                            ("", "velocity", 3), ("", "quaternion", 4)):
        p = line.find(section) + len(section) + 1
        i = line.find(key, p)
        if i < 0:
            raise KeyError(key)
        v = line[i + len(key) + 2:]
        if n == 0:
            out[key] = float(re.match(r"[-+0-9.eE]+", v).group(0))
        else:
            m = re.match(r"\[" + r"\s*,\s*".join([r"([-+0-9.eE]+)"] * n) + r"\]", v)
            if m is None:
                raise ValueError(f"{key}: {v[:40]!r}")
            out[key] = [float(g) for g in m.groups()]
    return out


def test_json_line_is_what_sim_json_parses() -> None:
    raw = json_frame(12.345678, (0.1, -0.2, 0.3), (0.0, 0.5, -9.81), (3.0, -1.5, -2.0), (1.0, 0.0, -0.1),
                     (0.99, 0.01, -0.02, 0.1))
    assert raw.startswith(b"\n") and raw.endswith(b"\n") and b": " not in raw and b" " not in raw
    got = sim_json_parse(raw.decode().strip())
    assert got["timestamp"] == pytest.approx(12.345678)
    assert got["gyro"] == pytest.approx([0.1, -0.2, 0.3])
    assert got["accel_body"] == pytest.approx([0.0, 0.5, -9.81])
    assert got["position"] == pytest.approx([3.0, -1.5, -2.0]) and got["quaternion"] == pytest.approx([0.99, 0.01, -0.02, 0.1])


def test_frame_map_is_continuous_and_the_bridge_inverts_it() -> None:
    rng = np.random.default_rng(0)
    m = FrameMap()
    for _ in range(20):
        mine = tuple(rng.uniform(-10, 10, 3)) + (rng.uniform(-3, 3),)
        last = tuple(rng.uniform(-30, 30, 3)) + (rng.uniform(-3, 3),)
        m.place(mine, last)
        px, py, pz = m.pos(*mine[:3])
        assert (px, py, pz) == pytest.approx(last[:3], abs=1e-9)    # the firmware sees no jump
        yaw = mine[3]
        qm = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        qr = m.quat(*qm)
        rep_yaw = math.atan2(2 * (qr[0] * qr[3] + qr[1] * qr[2]), 1 - 2 * (qr[2] ** 2 + qr[3] ** 2))
        assert math.remainder(rep_yaw - last[3], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        # the bridge maps reported telemetry back into the mine's frame
        x, y, z = rng.uniform(-10, 10, 3)
        vx, vy, vz = rng.uniform(-2, 2, 3)
        rx, ry, rz = m.pos(x, y, z)
        rvx, rvy, rvz = m.vec(vx, vy, vz)
        off = (m.ox, m.oy, m.oz, m.yaw)
        back = _to_mine(LocalPositionNED(rx, ry, rz, rvx, rvy, rvz, 5), off)
        assert (back.x, back.y, back.z, back.vx, back.vy, back.vz) == pytest.approx((x, y, z, vx, vy, vz), abs=1e-9)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        qb = _to_mine(AttitudeQuaternion(*m.quat(*q), 0, 0, 0, 5), off)
        assert np.allclose([qb.w, qb.x, qb.y, qb.z], q, atol=1e-9) or np.allclose([qb.w, qb.x, qb.y, qb.z], -q, atol=1e-9)


def test_tilt_guard_keeps_the_training_cone() -> None:
    from deploy.envelope import TiltGuard
    from minesar.mavlink.commands import RateThrustCommand
    g = TiltGuard(25.0, margin_deg=3.0, tau_s=0.1)

    def roll_q(deg: float) -> tuple[float, float, float, float]:
        a = math.radians(deg) / 2
        return (math.cos(a), math.sin(a), 0.0, 0.0)
    c = RateThrustCommand(1.0, 0.5, 0.3, 0.6)
    assert g.apply(c, roll_q(10.0)) is c                      # inside the cone: untouched
    out = g.apply(RateThrustCommand(1.0, 0.0, 0.0, 0.6), roll_q(25.0))
    assert abs(out.roll_rate) < 1e-9 and out.thrust == 0.6    # at the limit: no more rolling outwards
    back = g.apply(RateThrustCommand(-1.0, 0.0, 0.0, 0.6), roll_q(25.0))
    assert back.roll_rate == pytest.approx(-1.0)              # rolling back in is free
    past = g.apply(RateThrustCommand(0.0, 0.0, 0.0, 0.6), roll_q(30.0))
    assert past.roll_rate == pytest.approx(-math.radians(5.0) / 0.1, rel=1e-6)  # pulled back to the cone
    half = g.apply(RateThrustCommand(1.0, 0.0, 0.0, 0.6), roll_q(23.5))
    assert half.roll_rate == pytest.approx(0.5, abs=1e-6)     # faded over the margin
    pitch_only = g.apply(RateThrustCommand(0.0, 1.0, 0.0, 0.6), roll_q(25.0))
    assert pitch_only.pitch_rate == pytest.approx(1.0, abs=1e-9)  # at the roll limit, pitching does not tilt more (to first order)


def test_righting_turns_back_to_level_with_the_gyro_reading_it() -> None:
    q = MotorQuad()
    a = math.radians(150) / 2
    q.qw, q.qx, q.qy, q.qz = math.cos(a), math.sin(a), 0.0, 0.0  # crashed upside down-ish
    dt, turned = 1 / 400, 0.0
    for _ in range(800):
        q.right(dt)
        turned += abs(q.wx) * dt
        assert math.sqrt(q.wx ** 2 + q.wy ** 2 + q.wz ** 2) <= 1.5 + 1e-9
    assert abs(q.qx) < 1e-6 and abs(q.qy) < 1e-6 and turned == pytest.approx(math.radians(150), rel=1e-3)


def _world_accel(q: MotorQuad) -> tuple[float, float, float]:
    """What an EKF integrates: R accel_body + g (NED)."""
    w, x, y, z = q.qw, q.qx, q.qy, q.qz
    fx, fy, fz = q.accel_body
    return ((1 - 2 * (y * y + z * z)) * fx + 2 * (x * y - w * z) * fy + 2 * (x * z + w * y) * fz,
            2 * (x * y + w * z) * fx + (1 - 2 * (x * x + z * z)) * fy + 2 * (y * z - w * x) * fz,
            2 * (x * z - w * y) * fx + 2 * (y * z + w * x) * fy + (1 - 2 * (x * x + y * y)) * fz + q.p.gravity)


def test_the_stand_brakes_a_moving_body_with_the_imu_feeling_it() -> None:
    """The end of an episode stops a UAV flying at 4 m/s. What the accelerometer reads while it
    stops must add up to the velocity it lost, and the position must move on continuously: a stop
    within one frame is a velocity step the IMU never felt, which ArduCopter's EKF took for a GPS
    glitch (position errors of 1-50 m at the next episode's start, before this)."""
    q = MotorQuad()
    a = math.radians(20) / 2
    q.qw, q.qx, q.qy, q.qz = math.cos(a), 0.0, -math.sin(a), 0.0  # pitched forward
    q.vx, q.vy, q.vz = 4.0, -1.0, 0.3
    dt, felt, frames = 1 / 400, [0.0, 0.0, 0.0], 0
    x0, last_x = q.x, q.x
    while not q.catch(dt, max_decel_m_s2=10.0):
        frames += 1
        felt = [f + a_ * dt for f, a_ in zip(felt, _world_accel(q))]
        assert abs(q.x - last_x) <= 4.0 * dt + 1e-12  # no jump
        last_x = q.x
        assert math.sqrt(sum(c * c for c in (_world_accel(q)))) <= 10.0 + 1e-9
    assert felt == pytest.approx([-4.0, 1.0, -0.3], abs=1e-9)
    assert (q.vx, q.vy, q.vz) == (0.0, 0.0, 0.0)
    assert frames == pytest.approx(math.sqrt(4 ** 2 + 1 + 0.3 ** 2) / 10.0 / dt, abs=1)
    assert q.x - x0 == pytest.approx(17.09 / (2 * 10.0) * 4.0 / math.sqrt(17.09), rel=0.01)  # v^2 / 2a, along v
    assert q.catch(dt) and _world_accel(q) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)  # at rest: gravity's reaction


@pytest.mark.parametrize("disarm_on_crash, disarms", [(False, 0), (True, 1)])
def test_a_crash_leaves_arducopter_armed_unless_asked(disarm_on_crash, disarms) -> None:
    """Each episode after a crash started from a fresh arming when the world disarmed the crashed
    UAV, and on original those starts failed in runs (P(fail | previous failed) 0.73 against 0.12
    after an arrival). By default the stand catches the UAV armed, as after an arrival."""
    from deploy.link import free_udp_ports
    from deploy.mine_json import MineJSONWorld
    p_ap, p_sensors, p_json = free_udp_ports(3)
    world = MineJSONWorld("original", 0, f"udpin:127.0.0.1:{p_ap}", f"udpout:127.0.0.1:{p_sensors}", port=p_json,
                          quiet=True, disarm_on_crash=disarm_on_crash)
    sent = []
    world._disarm_autopilot = lambda: sent.append("disarm")
    try:
        world._reset()
        world.state = "running"
        q = world.quad
        q.x, q.y = 10.0, 10.0  # inside the tunnel wall
        world._tick()
        assert world.env.outcome["uav"]["collided"] and world.uav_crashed
        assert sent.count("disarm") == disarms
        assert world.state == "ended"
    finally:
        world.close()
