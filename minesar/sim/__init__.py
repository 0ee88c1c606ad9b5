"""The mine world: layouts, pymunk physics, vehicles, sensors, rewards and the env.

numpy + pymunk only (no torch, no zenoh), so it can be used alone as a PettingZoo env.
Names are imported lazily, so ``minesar.sim.spec`` (the observation layout, numpy only)
loads without pymunk or PettingZoo: the flight bridge on a companion computer needs the
layout, not the world.
"""
from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "MineEnv": "minesar.sim.env", "make_env": "minesar.sim.env", "HOLD": "minesar.sim.env",
    "Layout": "minesar.sim.layout", "LayoutError": "minesar.sim.layout", "load_layout": "minesar.sim.layout",
    "random_layout": "minesar.sim.layout", "RewardParams": "minesar.sim.rewards",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'minesar.sim' has no attribute {name!r}")
