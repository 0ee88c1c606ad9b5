"""Quadrotor dynamics: the paper's equations driven by body rates and collective thrust.

    dp/dt = v
    dv/dt = R [0, 0, -T/m]^T + [0, 0, g]^T - k_drag v      (world frame, z down)
    dR/dt = R [w]x                                          (w = body roll, pitch, yaw rate)

Three additions, each a parameter, make the vehicle realistic and learnable:
- ``rate_tau``: the autopilot's rate loop is a first-order lag on the commanded rates
  (a real vehicle cannot change its body rate instantly);
- ``max_tilt_deg``: the autopilot refuses tilts beyond this angle (PX4 MPC_TILTMAX_AIR,
  ArduPilot ANGLE_MAX); rates that would exceed it are cancelled;
- ``drag``: linear drag, so velocity settles in about 1/drag seconds and is mostly
  determined by attitude, which the policy observes (the paper lists no velocity).
A fourth is off by default:
- ``rate_delay_s``: the autopilot's dead time within a control step. For its first
  ``rate_delay_s`` seconds the previous command is still flown, then the new one (ArduCopter's
  inner loop answers a rate step after ~64 ms, then lags ~18 ms: docs/deploy.md, "ArduPilot").
  Whole steps of delay are the env's ``latency`` (minesar.sim.vehicle_noise).
- ``yaw_rate_tau``: the yaw axis's own lag (None: ``rate_tau``). A multirotor turns about z by
  the motors' drag torque, far weaker than the thrust differences that roll and pitch it, so its
  yaw loop is slower (ArduCopter's default answers a yaw step with a 148 ms dead time and a
  382 ms lag, roll with 64 + 18 ms: docs/deploy.md, "ArduPilot").
The state is plain floats: this runs 4 substeps per env step and numpy's per-call
overhead on 3-vectors would dominate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from minesar.mavlink.commands import CommandScales, RateThrustCommand
from minesar.rotation import yaw_rad


@dataclass(frozen=True)
class UAVParams:
    mass: float = 1.0             # kg
    gravity: float = 9.81         # m/s^2
    rate_tau: float = 0.05        # s, rate-loop lag
    max_tilt_deg: float = 25.0    # degrees from level
    drag: float = 1.0             # 1/s, linear drag on all axes
    substeps: int = 4             # integration substeps per control step
    rate_delay_s: float = 0.0     # s, dead time within a control step (< the step); 0 = none
    yaw_rate_tau: float | None = None  # s, the yaw rate's own lag; None = rate_tau
    radius: float = 0.3           # m, planar body radius for collisions
    half_height: float = 0.1      # m, vertical half-extent for floor/ceiling/rock contact


class UAVState:
    """Position (x, y, z-down), velocity, attitude quaternion body->world (w, x, y, z), body rates."""

    __slots__ = ("x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "p", "q", "r", "flown")

    def __init__(self, x: float, y: float, altitude: float, yaw: float = 0.0) -> None:
        self.x, self.y, self.z = x, y, -altitude
        self.vx = self.vy = self.vz = 0.0
        self.qw, self.qx, self.qy, self.qz = math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)
        self.p = self.q = self.r = 0.0
        self.flown: RateThrustCommand | None = None  # the command being flown (rate_delay_s)

    @property
    def altitude(self) -> float:
        return -self.z

    @property
    def yaw(self) -> float:
        return yaw_rad(self.qw, self.qx, self.qy, self.qz)

    @property
    def tilt(self) -> float:
        """Angle between the body z axis and the world z axis (rad)."""
        x, y = self.qx, self.qy
        return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))

    def quaternion(self) -> tuple[float, float, float, float]:
        return (self.qw, self.qx, self.qy, self.qz)


class UAVDynamics:
    def __init__(self, params: UAVParams, scales: CommandScales) -> None:
        self.params = params
        self.scales = scales
        self.max_thrust = params.mass * params.gravity / scales.hover_thrust
        self._cos_tilt_max = math.cos(math.radians(params.max_tilt_deg))

    def step(self, s: UAVState, cmd: RateThrustCommand, dt: float) -> None:
        """Advance ``s`` by ``dt`` seconds under ``cmd`` (rates rad/s, thrust 0..1)."""
        P = self.params
        d = P.rate_delay_s
        if d > 0.0:
            if not d < dt:
                raise ValueError(f"UAVParams.rate_delay_s must be below the control step ({dt} s), got {d}: "
                                 "whole steps of delay are the env's latency")
            prev = s.flown if s.flown is not None else cmd
            s.flown = cmd
            n1 = max(1, min(P.substeps - 2, round(P.substeps * d / dt)))
            self._integrate(s, prev, d, n1)
            self._integrate(s, cmd, dt - d, max(2, P.substeps - n1))
        else:
            self._integrate(s, cmd, dt, P.substeps)

    def _integrate(self, s: UAVState, cmd: RateThrustCommand, dt: float, n: int) -> None:
        P = self.params
        h = dt / n
        k = min(1.0, h / P.rate_tau) if P.rate_tau > 0 else 1.0
        tau_y = P.rate_tau if P.yaw_rate_tau is None else P.yaw_rate_tau
        k_yaw = min(1.0, h / tau_y) if tau_y > 0 else 1.0
        acc_t = cmd.thrust * self.max_thrust / P.mass
        g, drag = P.gravity, P.drag
        for _ in range(n):
            # rate loop lag
            s.p += (cmd.roll_rate - s.p) * k
            s.q += (cmd.pitch_rate - s.q) * k
            s.r += (cmd.yaw_rate - s.r) * k_yaw
            # attitude: q <- q * exp(0.5 * w * h)
            wx, wy, wz = s.p, s.q, s.r
            wn = math.sqrt(wx * wx + wy * wy + wz * wz)
            if wn > 1e-12:
                half = 0.5 * wn * h
                sh = math.sin(half) / wn
                dw, dx, dy, dz = math.cos(half), wx * sh, wy * sh, wz * sh
                qw, qx, qy, qz = s.qw, s.qx, s.qy, s.qz
                s.qw = qw * dw - qx * dx - qy * dy - qz * dz
                s.qx = qw * dx + qx * dw + qy * dz - qz * dy
                s.qy = qw * dy - qx * dz + qy * dw + qz * dx
                s.qz = qw * dz + qx * dy - qy * dx + qz * dw
                nq = 1.0 / math.sqrt(s.qw * s.qw + s.qx * s.qx + s.qy * s.qy + s.qz * s.qz)
                s.qw *= nq
                s.qx *= nq
                s.qy *= nq
                s.qz *= nq
            self._limit_tilt(s)
            # body z axis in the world (third column of R)
            qw, qx, qy, qz = s.qw, s.qx, s.qy, s.qz
            r13 = 2.0 * (qx * qz + qw * qy)
            r23 = 2.0 * (qy * qz - qw * qx)
            r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
            ax = -acc_t * r13 - drag * s.vx
            ay = -acc_t * r23 - drag * s.vy
            az = -acc_t * r33 + g - drag * s.vz
            # semi-implicit Euler
            s.vx += ax * h
            s.vy += ay * h
            s.vz += az * h
            s.x += s.vx * h
            s.y += s.vy * h
            s.z += s.vz * h

    def _limit_tilt(self, s: UAVState) -> None:
        """Rotate the attitude back onto the tilt cone about the horizontal axis b3 x e3."""
        qw, qx, qy, qz = s.qw, s.qx, s.qy, s.qz
        r33 = 1.0 - 2.0 * (qx * qx + qy * qy)
        if r33 >= self._cos_tilt_max:
            return
        r13 = 2.0 * (qx * qz + qw * qy)
        r23 = 2.0 * (qy * qz - qw * qx)
        # axis = b3 x e3 = (r23, -r13, 0)
        ax, ay = r23, -r13
        an = math.hypot(ax, ay)
        if an < 1e-12:
            return
        ax, ay = ax / an, ay / an
        tilt = math.acos(max(-1.0, min(1.0, r33)))
        excess = tilt - math.radians(self.params.max_tilt_deg)
        c, sn = math.cos(excess / 2), math.sin(excess / 2)
        cw, cx, cy = c, ax * sn, ay * sn  # world-frame correction, premultiplied
        s.qw = cw * qw - cx * qx - cy * qy
        s.qx = cw * qx + cx * qw + cy * qz
        s.qy = cw * qy - cx * qz + cy * qw
        s.qz = cw * qz + cx * qy - cy * qx
        # the rates that pushed past the limit are cancelled (the autopilot saturates them)
        s.p *= 0.5
        s.q *= 0.5
