"""Both reward equations of the paper, term by term.

The paper pays alpha (UAV) and c_r1, c_r2 (UGV) *every step* a condition holds. Read
literally, a UAV hovering next to the victim earns up to alpha=5000 a step, far more
than r_arrive=7000 once, so the optimal policy never arrives (docs/design.md section 5).
The default ``shaping="potential"`` pays the *change* of the same expressions
(Ng, Harada & Russell 1999): the totals keep the paper's magnitudes (5000 for
approaching the victim from the fork, 4000 + 8000 for the UGV's progress) and the
optimal policy is unchanged. ``shaping="literal"`` reproduces the paper's text.

The paper writes the terms as cases; they are not exclusive (every step pays
r_time, a step past the fork may also arrive), so the reward is the sum of the
terms whose condition holds.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

SHAPING_MODES = ("potential", "literal")


@dataclass(frozen=True)
class RewardParams:
    # UAV (paper's table)
    uav_arrive: float = 7000.0
    uav_collision: float = -7000.0
    uav_forward: float = 0.5
    alpha: float = 5000.0
    uav_time: float = -0.1
    # UGV (paper's table; the second "c_r1 = 8000" there is c_r2)
    ugv_collision: float = -15000.0
    ugv_distance: float = 5.0
    ugv_follow: float = -20.0
    c_r1: float = 4000.0
    c_r2: float = 8000.0
    ugv_arrive: float = 3000.0
    ugv_time: float = -0.1
    shaping: str = "potential"

    def __post_init__(self) -> None:
        if self.shaping not in SHAPING_MODES:
            raise ValueError(f"rewards.shaping: {self.shaping!r} is not one of {SHAPING_MODES}")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "RewardParams":
        names = {f.name for f in fields(cls)}
        bad = sorted(set(d) - names)
        if bad:
            raise ValueError(f"rewards: unknown key(s) {bad}")
        return cls(**d)


def uav_potential(x: float, d_t: float, x_cross: float, d_cross: float) -> float:
    """(d_cross - d_t) / d_cross past the fork, 0 before it."""
    return (d_cross - d_t) / d_cross if x > x_cross else 0.0


def ugv_potential(x: float, d_t: float, x_cross: float, d_cross: float, p: RewardParams) -> float:
    """c_r1 x / x_cross before the fork; c_r1 + c_r2 (d_cross - d_t) / d_cross past it."""
    if x < x_cross:
        return p.c_r1 * x / x_cross
    return p.c_r1 + p.c_r2 * (d_cross - d_t) / d_cross


def uav_terms(p: RewardParams, *, x_prev: float, x: float, d_prev: float, d_t: float, x_cross: float,
              d_cross: float, arrived: bool, collided: bool) -> dict[str, float]:
    t = {
        "arrive": p.uav_arrive if arrived else 0.0,
        "collision": p.uav_collision if collided else 0.0,
        "forward": p.uav_forward if (x_prev < x and x < x_cross) else 0.0,
        "time": p.uav_time,
    }
    if p.shaping == "potential":
        t["approach"] = p.alpha * (uav_potential(x, d_t, x_cross, d_cross) - uav_potential(x_prev, d_prev, x_cross, d_cross))
    else:
        t["approach"] = p.alpha * (d_cross - d_t) / d_cross if x > x_cross else 0.0
    return t


def ugv_terms(p: RewardParams, *, x_prev: float, x: float, d_prev: float, d_t: float, x_cross: float,
              d_cross: float, d_to_uav: float, theta_2: float, x_uav: float, arrived: bool,
              collided: bool) -> dict[str, float]:
    t = {
        "arrive": p.ugv_arrive if arrived else 0.0,
        "collision": p.ugv_collision if collided else 0.0,
        "distance": p.ugv_distance if d_to_uav < theta_2 else 0.0,
        "follow": p.ugv_follow if x > x_uav else 0.0,
        "time": p.ugv_time,
    }
    if p.shaping == "potential":
        t["progress"] = ugv_potential(x, d_t, x_cross, d_cross, p) - ugv_potential(x_prev, d_prev, x_cross, d_cross, p)
    else:
        t["progress"] = ugv_potential(x, d_t, x_cross, d_cross, p)
    return t
