"""Euler angles from a unit quaternion, written once.

Every quaternion here is (w, x, y, z), body to world, in the NED-like frame of ``minesar.sim``
(z down), which is also MAVLink's ATTITUDE_QUATERNION convention; angles follow ZYX (yaw,
then pitch, then roll), as MAVLink's ATTITUDE message reports them. The world, the PX4-style
SITL quad and the flight bridge all read headings through this module, so a policy's
observed heading cannot differ between training and flight by a sign or an axis.
"""
from __future__ import annotations

import math


def yaw_rad(w: float, x: float, y: float, z: float) -> float:
    """Heading in (-pi, pi]: rotation about the down axis."""
    return math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


def roll_pitch_yaw_rad(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians; pitch is clipped to +-pi/2 where rounding leaves
    ``2 (w y - z x)`` a hair outside [-1, 1]."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    return roll, pitch, yaw_rad(w, x, y, z)


def same_hemisphere(q: tuple[float, float, float, float], ref: tuple[float, float, float, float]
                    ) -> tuple[float, float, float, float]:
    """``q`` (itself, not a copy) or ``-q``, whichever has a non-negative dot product with ``ref``. Both are one
    attitude, but a policy that reads the quaternion's four numbers sees two observations:
    this picks the sign the reference has (``ref`` = (1, 0, 0, 0): w >= 0)."""
    if q[0] * ref[0] + q[1] * ref[1] + q[2] * ref[2] + q[3] * ref[3] < 0.0:
        return (-q[0], -q[1], -q[2], -q[3])
    return q
