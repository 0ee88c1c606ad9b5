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


@dataclass(frozen=True)
class UGVVelocity:
    """A body-frame velocity setpoint: forward speed (m/s) and yaw rate (rad/s, NED: positive
    turns right). What a rover autopilot takes over MAVLink (SET_POSITION_TARGET_LOCAL_NED);
    Table I action ``i`` is ``action_velocity(i, params)``."""

    speed: float
    yaw_rate: float


def action_velocity(action: int, params: UGVParams) -> UGVVelocity:
    """The velocity setpoint of Table I action ``action`` (turn -1 = left = negative yaw rate)."""
    speed, turn = UGV_ACTIONS[action]
    return UGVVelocity(speed * params.speed_scale, turn * params.turn_rate)


def ugv_step(s: UGVState, action: int, params: UGVParams, dt: float) -> None:
    """Exact unicycle integration over ``dt`` (arc, not Euler). Turn -1 is left (yaw decreases:
    y points right, so a left turn is a negative yaw rate)."""
    speed, turn = UGV_ACTIONS[action]
    ugv_move(s, speed * params.speed_scale, turn * params.turn_rate, dt)


def ugv_move(s: UGVState, v: float, w: float, dt: float) -> None:
    """Drive at speed ``v`` (m/s) and yaw rate ``w`` (rad/s) for ``dt``: the arc, exactly."""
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
