"""The UGV: a unicycle driven by the paper's eight discrete (speed, turn) actions."""
from __future__ import annotations

import math
from dataclasses import dataclass

from minesar.sim.spec import UGV_ACTIONS


@dataclass(frozen=True)
class UGVParams:
    turn_rate: float = 1.0     # rad/s for turn direction +-1 (the paper gives only the direction)
    radius: float = 0.5        # m, planar body radius for collisions
    speed_scale: float = 1.0   # multiplies the Table I speeds (m/s)


class UGVState:
    __slots__ = ("x", "y", "yaw", "speed")

    def __init__(self, x: float, y: float, yaw: float = 0.0) -> None:
        self.x, self.y, self.yaw, self.speed = x, y, yaw, 0.0


def ugv_step(s: UGVState, action: int, params: UGVParams, dt: float) -> None:
    """Exact unicycle integration over ``dt`` (arc, not Euler). Turn -1 is left (yaw decreases:
    y points right, so a left turn is a negative yaw rate)."""
    speed, turn = UGV_ACTIONS[action]
    v = speed * params.speed_scale
    w = turn * params.turn_rate
    if abs(w) < 1e-12:
        s.x += v * math.cos(s.yaw) * dt
        s.y += v * math.sin(s.yaw) * dt
    else:
        y0 = s.yaw
        y1 = y0 + w * dt
        s.x += v / w * (math.sin(y1) - math.sin(y0))
        s.y += v / w * (math.cos(y0) - math.cos(y1))
        s.yaw = math.atan2(math.sin(y1), math.cos(y1))
    s.speed = v
