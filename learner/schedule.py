"""Hyperparameter schedules over env steps, as ML-Agents' ``DecayedValue``.

``linear``: ``(initial - floor) * (1 - min(step, max_steps) / max_steps) + floor``;
``constant``: ``initial``. Floors are ML-Agents': learning rate 1e-10, beta 1e-5,
epsilon 0.1 (a floor above ``initial`` is lowered to ``initial``).
"""
from __future__ import annotations

LR_FLOOR = 1e-10
BETA_FLOOR = 1e-5
EPSILON_FLOOR = 0.1
SCHEDULES = ("linear", "constant")


def decayed(schedule: str, initial: float, floor: float, step: int, max_steps: int) -> float:
    if schedule == "constant":
        return float(initial)
    if schedule != "linear":
        raise ValueError(f"schedule {schedule!r}: allowed {SCHEDULES}")
    floor = min(floor, initial)
    frac = min(max(step, 0), max_steps) / max_steps
    return float((initial - floor) * (1.0 - frac) + floor)
