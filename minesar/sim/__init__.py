"""The mine world: layouts, pymunk physics, vehicles, sensors, rewards and the env.

numpy + pymunk only (no torch, no zenoh), so it can be used alone as a PettingZoo env.
"""
from minesar.sim.env import MineEnv, make_env
from minesar.sim.layout import Layout, LayoutError, load_layout, random_layout
from minesar.sim.rewards import RewardParams

__all__ = ["MineEnv", "make_env", "Layout", "LayoutError", "load_layout", "random_layout", "RewardParams"]
