"""Observation history: the UAV's frames at fixed ages, stacked newest first.

A run's env may give the UAV, besides the present frame, the frames it saw some control steps
ago (``env.uav_history_steps``, `minesar.sim.env_config`). The env, the learner, the wire, the
export and the flight bridge all read the widths and the stacking from here, so a policy trained
on stacked frames is checked, evaluated and flown on the same stack. The UGV observes one frame.

numpy only: the flight bridge imports it.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from minesar.sim.spec import OBS_DIM

ONE_FRAME: tuple[int, ...] = (0,)   # the paper's observation: the present only
MAX_HISTORY_FRAMES = 8              # frames one stacked observation may hold
MAX_HISTORY_AGE_STEPS = 300         # the oldest frame's age in control steps (30 s at 10 Hz)
HISTORY_AGENTS: tuple[str, ...] = ("uav",)


class HistoryError(ValueError):
    """Frame ages that are not a valid history; the message names them."""


def check_history_steps(steps: Any, what: str = "uav_history_steps") -> tuple[int, ...]:
    """The ages, in control steps, of the frames a stacked observation holds, newest first: ``[0]``
    is one frame (the default), ``[0, 10, 20, 40]`` the present and the views 1, 2 and 4 s ago.
    Frames spaced over seconds, not consecutive ones: one look down a branch lasts seconds, and
    the UAV is to remember it (docs/learning.md, "Observation history")."""
    if not isinstance(steps, (list, tuple)) or not steps:
        raise HistoryError(f"{what}: expected a list of frame ages in control steps, e.g. [0, 10, 20], got {steps!r}")
    if any(isinstance(k, bool) or not isinstance(k, (int, np.integer)) for k in steps):
        raise HistoryError(f"{what}: every age must be a whole number of control steps, got {list(steps)!r}")
    if steps[0] != 0:
        raise HistoryError(f"{what}: the first frame must be the present (age 0), got {list(steps)!r}")
    if any(b <= a for a, b in zip(steps, steps[1:])):
        raise HistoryError(f"{what}: ages must increase, got {list(steps)!r}")
    if len(steps) > MAX_HISTORY_FRAMES or steps[-1] > MAX_HISTORY_AGE_STEPS:
        raise HistoryError(f"{what}: at most {MAX_HISTORY_FRAMES} frames up to {MAX_HISTORY_AGE_STEPS} steps old, "
                           f"got {list(steps)!r}")
    return tuple(int(k) for k in steps)


def stacked_obs_dim(agent: str, history_steps: tuple[int, ...] = ONE_FRAME) -> int:
    """The width of ``agent``'s observation holding ``len(history_steps)`` frames."""
    if agent not in HISTORY_AGENTS and len(history_steps) != 1:
        raise HistoryError(f"stacked_obs_dim: {agent!r} observes one frame, got ages {history_steps!r}")
    return OBS_DIM[agent] * len(history_steps)


def allowed_obs_dims(agent: str) -> tuple[int, ...]:
    """Every observation width a run may give ``agent`` (one frame up to the most frames a stack
    may hold): what the wire and the policy loader accept before the run's own width is compared."""
    frames = MAX_HISTORY_FRAMES if agent in HISTORY_AGENTS else 1
    return tuple(OBS_DIM[agent] * k for k in range(1, frames + 1))


class FrameHistory:
    """Stacks one agent's frames at fixed ages (control steps, newest first). Until an episode
    has lasted as long as a frame's age, that frame is the episode's first: what a vehicle that
    has just started has seen.

    ``blank_past``: every frame but the present is zeros (the stack's width kept). A run whose
    history starts at promotion (``env.uav_history_from_stage``) observes so until then, and its
    policy's weights on the blank frames stay at zero (learner.ppo), so stage 1 learns what a
    one-frame policy learns."""

    def __init__(self, agent: str, history_steps: tuple[int, ...], blank_past: bool = False) -> None:
        self.agent, self.history_steps = agent, check_history_steps(history_steps, "FrameHistory")
        self.blank_past = bool(blank_past)
        self.frame_dim = OBS_DIM[agent]
        self.width = stacked_obs_dim(agent, self.history_steps)
        self._ring = np.zeros((self.history_steps[-1] + 1, self.frame_dim), np.float32)
        self._newest = -1   # index of the newest frame in the ring; -1: no episode yet

    def reset(self, frame: np.ndarray) -> np.ndarray:
        """A new episode: every remembered frame is its first one. Returns the stacked observation."""
        self._ring[:] = self._check(frame)
        self._newest = 0
        return self._stack()

    def push(self, frame: np.ndarray) -> np.ndarray:
        """One control step later: ``frame`` is the present. Returns the stacked observation."""
        if self._newest < 0:
            raise HistoryError("FrameHistory.push: call reset() with the episode's first frame first")
        self._newest = (self._newest + 1) % len(self._ring)
        self._ring[self._newest] = self._check(frame)
        return self._stack()

    def _check(self, frame: np.ndarray) -> np.ndarray:
        f = np.asarray(frame, np.float32)
        if f.shape != (self.frame_dim,):
            raise HistoryError(f"FrameHistory[{self.agent}]: frame shape {f.shape}, want ({self.frame_dim},)")
        return f

    def _stack(self) -> np.ndarray:
        if self.blank_past:
            out = np.zeros(self.width, np.float32)
            out[: self.frame_dim] = self._ring[self._newest]
            return out
        idx = [(self._newest - k) % len(self._ring) for k in self.history_steps]
        return self._ring[idx].reshape(-1).copy()


def past_frame_columns(agent: str, history_steps: tuple[int, ...]) -> range:
    """The columns of a stacked observation that hold the past frames (all but the present)."""
    return range(OBS_DIM[agent], stacked_obs_dim(agent, history_steps))
