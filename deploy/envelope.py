"""The training vehicle's tilt limit, kept by the companion when the autopilot does not keep it.

The training vehicle (minesar/sim/uav.py) cannot tilt past ``max_tilt_deg`` (25 deg): its
attitude is projected back onto that cone, so a policy may keep commanding a rate that would
tilt further and the vehicle simply stays at the limit. PX4 and deploy.sitl keep a tilt limit in
their own loops; ArduCopter's body-rate input in GUIDED_NOGPS does not (input_rate_bf_roll_pitch_yaw
applies no ANGLE_MAX), so the same policy tilts on until it flips. ``TiltGuard`` reshapes the
commanded body rates the way the cone acts: near the limit the part of the rate that would
tilt further is faded out (over ``margin_deg``), past it a rate back towards the cone is added
(time constant ``tau_s``). Rates that keep or reduce the tilt, and the yaw about the world
vertical, pass unchanged. The firmware's rate loop answers in ~0.1 s (deploy.rate_step), so the
guard acts on the tilt predicted ``lookahead_s`` ahead from the measured body rates: a vehicle
still rotating outwards fast is stopped before the cone, not after it.
"""
from __future__ import annotations

import math

from minesar.mavlink.commands import RateThrustCommand

__all__ = ["TiltGuard"]


class TiltGuard:
    def __init__(self, max_tilt_deg: float, margin_deg: float = 3.0, tau_s: float = 0.1,
                 lookahead_s: float = 0.0) -> None:
        if not 0 < max_tilt_deg < 90 or margin_deg < 0 or tau_s <= 0:
            raise ValueError(f"TiltGuard: max_tilt_deg in (0, 90), margin >= 0, tau > 0; got {max_tilt_deg}, "
                             f"{margin_deg}, {tau_s}")
        self.max_tilt = math.radians(max_tilt_deg)
        self.margin = math.radians(margin_deg)
        self.tau = tau_s
        self.lookahead = lookahead_s
        self.limited = 0  # commands changed

    def apply(self, cmd: RateThrustCommand, q: tuple[float, float, float, float],
              rates: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> RateThrustCommand:
        """``cmd`` with its tilting part limited, for attitude ``q`` (w, x, y, z, body FRD -> NED)
        and measured body ``rates`` (rad/s, for the look-ahead)."""
        w, x, y, z = q
        # body z axis in the world: R's third column
        b1, b2, b3 = 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)
        tilt = math.acos(max(-1.0, min(1.0, b3)))
        if self.lookahead > 0:
            mp, mq, mr = rates
            mwx = (1 - 2 * (y * y + z * z)) * mp + 2 * (x * y - w * z) * mq + 2 * (x * z + w * y) * mr
            mwy = 2 * (x * y + w * z) * mp + (1 - 2 * (x * x + z * z)) * mq + 2 * (y * z - w * x) * mr
            sn = math.hypot(b2, b1)
            if sn > 1e-9:
                tilt += -(mwx * b2 - mwy * b1) / sn * self.lookahead  # d(tilt)/dt = -omega . u
        if tilt < self.max_tilt - self.margin:
            return cmd
        ux, uy = b2, -b1  # b3 x e3 (horizontal), |.| = sin(tilt); d(tilt)/dt = -omega_world . u / |u|
        n = math.hypot(ux, uy)
        if n < 1e-9:
            return cmd
        ux, uy = ux / n, uy / n
        # body rates -> world rates: R omega
        p, qr, r = cmd.roll_rate, cmd.pitch_rate, cmd.yaw_rate
        R = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
             (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
             (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
        wx = R[0][0] * p + R[0][1] * qr + R[0][2] * r
        wy = R[1][0] * p + R[1][1] * qr + R[1][2] * r
        wz = R[2][0] * p + R[2][1] * qr + R[2][2] * r
        along = wx * ux + wy * uy  # < 0: tilting further
        fade = max(0.0, min(1.0, (self.max_tilt - tilt) / self.margin)) if self.margin > 0 else 0.0
        new_along = along if along >= 0 else along * fade
        if tilt > self.max_tilt:
            new_along = max(new_along, (tilt - self.max_tilt) / self.tau)
        if new_along == along:
            return cmd
        self.limited += 1
        d = new_along - along
        wx, wy = wx + d * ux, wy + d * uy
        # back to body rates: R^T omega
        return RateThrustCommand(R[0][0] * wx + R[1][0] * wy + R[2][0] * wz, R[0][1] * wx + R[1][1] * wy + R[2][1] * wz,
                                 R[0][2] * wx + R[1][2] * wy + R[2][2] * wz, cmd.thrust)
