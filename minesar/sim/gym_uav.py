"""The stage-1 task (the UAV searches for the victim and flies to it; the UGV stands still)
as a single-agent Gymnasium env.

Why: baselines from other libraries (Stable-Baselines3 PPO in ``experiments.bench_vs_sb3``,
SAC later) consume ``gymnasium.Env``. This wrapper is the same ``MineEnv`` in stage 1 that
MineSAR's collectors step, so both sides train on one task: same observation vector
(``minesar.sim.spec.UAV_OBS_FIELDS``), same action box [-1, 1]^4 (clipped by the env,
sent through the MAVLink command path), same reward in paper units, same episode ends.

    import gymnasium as gym
    import minesar.sim.gym_uav  # registers the id
    env = gym.make("MineSAR/UAVSearch-v0", layout="complex", seed=3, tunnel_width=12.0)

``layout``: a builtin name, a YAML file or a ``Layout``; ``overrides``: anything
``minesar.sim.make_env`` accepts (Layout fields, ``shaping``, ``rewards``,
``uav_params``, ``command_scales``, ``mavlink``, ``randomize_layout``). ``info`` carries
``is_success`` (SB3's name) besides the env's arrived / collided / timeout flags.
numpy + pymunk only, like the rest of ``minesar.sim``.
"""
from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from minesar.sim.env import MineEnv, make_env
from minesar.sim.layout import Layout

ENV_ID = "MineSAR/UAVSearch-v0"


class UAVSearchEnv(gymnasium.Env):
    """Single-agent view of ``MineEnv(stage=1)``: the UAV is the agent."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, layout: str | Layout = "original", seed: int | None = None,
                 render_mode: str | None = None, **overrides: Any) -> None:
        self.env: MineEnv = make_env(layout, stage=1, seed=seed, render_mode=render_mode, **overrides)
        self.render_mode = render_mode
        self.observation_space = self.env.observation_space("uav")
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self._seed = seed
        self._first_reset = True

    @property
    def layout(self) -> Layout:
        return self.env.layout

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is None and self._first_reset:
            seed = self._seed  # the constructor's seed makes the first episode reproducible
        self._first_reset = False
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs["uav"], self._info(infos["uav"])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self.env.agents:
            raise RuntimeError("step() after the episode ended: call reset() first")
        obs, rew, term, trunc, infos = self.env.step({"uav": action})
        return obs["uav"], float(rew["uav"]), bool(term["uav"]), bool(trunc["uav"]), self._info(infos["uav"])

    @staticmethod
    def _info(info: dict[str, Any]) -> dict[str, Any]:
        out = dict(info)
        out["is_success"] = bool(info["arrived"])
        return out

    def render(self):
        return self.env.render()

    def close(self) -> None:
        self.env.close()


if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point="minesar.sim.gym_uav:UAVSearchEnv")
