"""A motor-level quadrotor for ArduPilot's JSON physics backend: four PWM values in, rigid body out.

Why motor level: the training vehicle (minesar/sim/uav.py) follows a body-rate command through a
first-order lag; the firmware instead closes its own rate loop on gyro readings and mixes the
result into four motor outputs. To let the firmware's loop be what it is, the physics must
take what it outputs (PWM per motor) and return what its IMU would read.

- Frame: ArduPilot's QUAD X (AP_MotorsMatrix::setup_quad_matrix): motor 1 at 45 deg (front right,
  CCW), 2 at -135 (back left, CCW), 3 at -45 (front left, CW), 4 at 135 (back right, CW); angles
  clockwise from the nose. A CCW propeller's reaction torque yaws the body clockwise seen from
  above (positive yaw in NED), as ArduPilot's YAW_FACTOR_CCW = +1 assumes.
- Thrust from PWM, inverting ArduPilot's own linearisation (AP_Motors_Thrust_Linearization):
  actuator = (pwm - MOT_PWM_MIN) / (MOT_PWM_MAX - MOT_PWM_MIN); throttle = (actuator - MOT_SPIN_MIN)
  / (MOT_SPIN_MAX - MOT_SPIN_MIN) in 0..1; thrust fraction = (1 - expo) throttle + expo throttle^2
  with expo = MOT_THST_EXPO. So the firmware's thrust demand is the thrust it gets, and a
  SET_ATTITUDE_TARGET thrust of ``hover_thrust`` (0.5, the policy's contract) hovers.
- Each motor follows its demand through a first-order lag (``motor_tau``); the body has a
  diagonal inertia, linear drag ``drag`` on the velocity (as uav.py) and a small rotational drag.
- IMU: gyro = body rates; accelerometer = specific force in the body frame (thrust and drag,
  not gravity): (0, 0, -g) when level and still.
``firmware_params()`` is what ArduCopter must be told so that its conventions match this body.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from minesar.rotation import yaw_rad

__all__ = ["QuadParams", "MotorQuad", "MOTORS_X"]

# (angle deg clockwise from nose, yaw factor): ArduPilot QUAD X motors 1..4
MOTORS_X = ((45.0, 1.0), (-135.0, 1.0), (-45.0, -1.0), (135.0, -1.0))


@dataclass(frozen=True)
class QuadParams:
    mass: float = 1.0            # kg, as the training vehicle (UAVParams.mass)
    gravity: float = 9.81
    hover_thrust: float = 0.5    # thrust fraction that hovers: max thrust = m g / hover_thrust
    arm: float = 0.17            # m, motor distance from the centre
    ixx: float = 0.012           # kg m^2
    iyy: float = 0.012
    izz: float = 0.022
    yaw_coeff: float = 0.016     # N m of reaction torque per N of thrust
    motor_tau: float = 0.03      # s
    drag: float = 1.0            # 1/s on velocity (UAVParams.drag)
    rot_drag: float = 0.02       # N m s on body rates
    pwm_min: float = 1000.0
    pwm_max: float = 2000.0
    spin_min: float = 0.15
    spin_max: float = 0.95
    expo: float = 0.65

    def firmware_params(self) -> dict[str, float]:
        """ArduCopter parameters that make its motor conventions this body's."""
        return {"FRAME_CLASS": 1, "FRAME_TYPE": 1, "MOT_PWM_MIN": self.pwm_min, "MOT_PWM_MAX": self.pwm_max,
                "MOT_SPIN_MIN": self.spin_min, "MOT_SPIN_MAX": self.spin_max, "MOT_SPIN_ARM": self.spin_min * 0.7,
                "MOT_THST_EXPO": self.expo, "MOT_THST_HOVER": self.hover_thrust, "MOT_HOVER_LEARN": 0,
                "MOT_BAT_VOLT_MAX": 0}

    def thrust_fraction(self, pwm: float) -> float:
        """One motor's thrust (fraction of its maximum) for a PWM value, ArduPilot's curve inverted."""
        a = (pwm - self.pwm_min) / (self.pwm_max - self.pwm_min)
        t = (a - self.spin_min) / (self.spin_max - self.spin_min)
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        return (1.0 - self.expo) * t + self.expo * t * t

    def pwm_for(self, fraction: float) -> float:
        """The PWM ArduPilot outputs for a thrust fraction (its linearisation), for tests and checks."""
        e = self.expo
        t = ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * fraction)) / (2.0 * e)
        return self.pwm_min + (self.pwm_max - self.pwm_min) * (self.spin_min + (self.spin_max - self.spin_min) * t)


class MotorQuad:
    """State: position / velocity NED (m, m/s), attitude quaternion body FRD -> NED (w, x, y, z), body rates."""

    def __init__(self, params: QuadParams | None = None) -> None:
        self.p = params or QuadParams()
        P = self.p
        self.motor_max = P.mass * P.gravity / P.hover_thrust / 4.0  # N per motor
        self.geometry = [(P.arm * math.cos(math.radians(a)), P.arm * math.sin(math.radians(a)), k) for a, k in MOTORS_X]
        self.place(0.0, 0.0, 0.0, 0.0)

    def place(self, x: float, y: float, z: float, yaw: float) -> None:
        """Put the body at rest at a pose (level), motors stopped."""
        self.x, self.y, self.z = x, y, z
        self.vx = self.vy = self.vz = 0.0
        self.qw, self.qx, self.qy, self.qz = math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)
        self.wx = self.wy = self.wz = 0.0
        self.thrust = [0.0, 0.0, 0.0, 0.0]
        self.accel_body = (0.0, 0.0, -self.p.gravity)

    def hold(self) -> None:
        """On the stand: no motion, the accelerometer reads gravity's reaction."""
        self.vx = self.vy = self.vz = 0.0
        self.wx = self.wy = self.wz = 0.0
        self._feel(0.0, 0.0, 0.0)

    def _feel(self, ax: float, ay: float, az: float) -> None:
        """The accelerometer for a world (NED) acceleration: the specific force R^T (a - g), body frame."""
        w, x, y, z = self.qw, self.qx, self.qy, self.qz
        sx, sy, sz = ax, ay, az - self.p.gravity
        self.accel_body = (
            (1 - 2 * (y * y + z * z)) * sx + 2 * (x * y + w * z) * sy + 2 * (x * z - w * y) * sz,
            2 * (x * y - w * z) * sx + (1 - 2 * (x * x + z * z)) * sy + 2 * (y * z + w * x) * sz,
            2 * (x * z + w * y) * sx + 2 * (y * z - w * x) * sy + (1 - 2 * (x * x + y * y)) * sz,
        )

    def catch(self, dt: float, max_decel_m_s2: float = 10.0) -> bool:
        """Braked to rest by the stand at up to ``max_decel_m_s2``, the accelerometer reading the
        braking; True once at rest. Stopping a moving body within one frame would put a velocity
        step that its IMU never felt into the firmware's GPS: ArduPilot's EKF reads that as a GPS
        glitch, dead-reckons on its old velocity and starts the next episode metres off."""
        speed = math.sqrt(self.vx * self.vx + self.vy * self.vy + self.vz * self.vz)
        self.wx = self.wy = self.wz = 0.0
        if speed < 1e-9:
            self.hold()
            return True
        k = min(1.0, max_decel_m_s2 * dt / speed)
        dvx, dvy, dvz = -self.vx * k, -self.vy * k, -self.vz * k
        self.x += (self.vx + 0.5 * dvx) * dt
        self.y += (self.vy + 0.5 * dvy) * dt
        self.z += (self.vz + 0.5 * dvz) * dt
        self.vx, self.vy, self.vz = self.vx + dvx, self.vy + dvy, self.vz + dvz
        if k >= 1.0:
            self.vx = self.vy = self.vz = 0.0
        self._feel(dvx / dt, dvy / dt, dvz / dt)
        return False

    def right(self, dt: float, max_rate: float = 1.5) -> None:
        """Held, turned back to level at its heading at up to ``max_rate`` rad/s; the gyro reads the turn."""
        w, x, y, z = self.qw, self.qx, self.qy, self.qz
        yaw = self.yaw
        tw, tz = math.cos(yaw / 2), math.sin(yaw / 2)  # level at this heading
        # error rotation e = q^-1 (x) target, as a body-frame rotation vector
        ew = w * tw + z * tz
        ex = -x * tw + y * tz
        ey = -y * tw - x * tz
        ez = -z * tw + w * tz
        if ew < 0:
            ew, ex, ey, ez = -ew, -ex, -ey, -ez
        s = math.sqrt(ex * ex + ey * ey + ez * ez)
        angle = 2 * math.atan2(s, ew)
        self.vx = self.vy = self.vz = 0.0
        if angle < 1e-6:
            self.wx = self.wy = self.wz = 0.0
            self.hold()
            return
        rate = min(max_rate, angle / dt)
        self.wx, self.wy, self.wz = ex / s * rate, ey / s * rate, ez / s * rate
        wx, wy, wz, h = self.wx, self.wy, self.wz, 0.5 * dt
        w, x, y, z = (w - h * (x * wx + y * wy + z * wz), x + h * (w * wx + y * wz - z * wy),
                      y + h * (w * wy - x * wz + z * wx), z + h * (w * wz + x * wy - y * wx))
        n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        self.qw, self.qx, self.qy, self.qz = w * n, x * n, y * n, z * n
        wx, wy, wz = self.wx, self.wy, self.wz
        self.hold()
        self.wx, self.wy, self.wz = wx, wy, wz

    def step(self, pwm: list[int] | tuple[int, ...], dt: float) -> None:
        """Advance ``dt`` seconds with motor PWMs ``pwm[0..3]`` (semi-implicit Euler)."""
        P = self.p
        a = dt / (P.motor_tau + dt)
        T = self.thrust
        tx = ty = tz = total = 0.0
        for i, (mx, my, k) in enumerate(self.geometry):
            T[i] += a * (P.thrust_fraction(pwm[i]) * self.motor_max - T[i])
            total += T[i]
            tx -= my * T[i]
            ty += mx * T[i]
            tz += k * P.yaw_coeff * T[i]
        wx, wy, wz = self.wx, self.wy, self.wz
        # Euler's equations, diagonal inertia
        dwx = (tx - P.rot_drag * wx - (P.izz - P.iyy) * wy * wz) / P.ixx
        dwy = (ty - P.rot_drag * wy - (P.ixx - P.izz) * wz * wx) / P.iyy
        dwz = (tz - P.rot_drag * wz - (P.iyy - P.ixx) * wx * wy) / P.izz
        wx += dwx * dt
        wy += dwy * dt
        wz += dwz * dt
        self.wx, self.wy, self.wz = wx, wy, wz
        w, x, y, z = self.qw, self.qx, self.qy, self.qz
        h = 0.5 * dt
        w, x, y, z = (w - h * (x * wx + y * wy + z * wz), x + h * (w * wx + y * wz - z * wy),
                      y + h * (w * wy - x * wz + z * wx), z + h * (w * wz + x * wy - y * wx))
        n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w * n, x * n, y * n, z * n
        self.qw, self.qx, self.qy, self.qz = w, x, y, z
        # thrust along body -z, rotated to NED: -total/m times R's third column
        f = total / P.mass
        ax = -f * 2 * (x * z + w * y) - P.drag * self.vx
        ay = -f * 2 * (y * z - w * x) - P.drag * self.vy
        az = -f * (1 - 2 * (x * x + y * y)) - P.drag * self.vz + P.gravity
        self.vx += ax * dt
        self.vy += ay * dt
        self.vz += az * dt
        self.x += self.vx * dt
        self.y += self.vy * dt
        self.z += self.vz * dt
        self._feel(ax, ay, az)

    @property
    def yaw(self) -> float:
        return yaw_rad(self.qw, self.qx, self.qy, self.qz)
