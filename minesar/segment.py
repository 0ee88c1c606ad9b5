"""A trajectory segment: the unit of experience every path hands to the learner.

The in-process driver and the Zenoh actors both build `Segment`s and the PPO-ICM
update consumes them through one interface. `next_obs` is stored per step (not
as obs shifted by one) because envs auto-reset: after a terminal step the next
row of `obs` is a fresh episode, while ICM and value bootstrapping need the true
successor. Observations are raw (un-normalised); the learner normalises.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from minesar.sim.spec import ACTION_SPECS, OBS_DIM


@dataclass
class EpisodeStat:
    """A finished episode of one agent, reported alongside the segment that ended it."""

    agent: str
    ret: float          # undiscounted extrinsic return (unscaled, paper units)
    length: int         # env steps
    arrived: bool
    collided: bool
    timeout: bool
    success: bool       # the task: UGV reached the victim (stage 2) / UAV arrived (stage 1)


@dataclass
class Segment:
    agent: str
    obs: np.ndarray          # [T, obs_dim] float32
    actions: np.ndarray      # [T, act_dim] float32 (continuous) or [T] int64 (discrete)
    logp: np.ndarray         # [T] float32, behaviour policy log-prob of the action
    rewards: np.ndarray      # [T] float32, extrinsic reward (unscaled, paper units)
    terminated: np.ndarray   # [T] bool, episode ended by arrival/collision (no bootstrap)
    truncated: np.ndarray    # [T] bool, episode cut by the time limit (bootstrap from next_obs)
    next_obs: np.ndarray     # [T, obs_dim] float32, the true successor of obs[t]
    policy_version: int = 0
    stage: int = 1
    episodes: list[EpisodeStat] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    def validate(self, obs_dim: int | None = None) -> None:
        """Raise ValueError naming the first field that breaks the segment contract (``obs_dim``:
        the observation width the run uses, default one frame)."""
        if self.agent not in ACTION_SPECS:
            raise ValueError(f"segment: unknown agent {self.agent!r}")
        t = len(self)
        if t == 0:
            raise ValueError(f"segment[{self.agent}]: empty")
        problem = check_arrays(self.agent, {n: getattr(self, n) for n in SEGMENT_ARRAYS}, t, obs_dim)
        if problem is not None:
            raise ValueError(f"segment[{self.agent}].{problem[1]}: {problem[2]}")


SEGMENT_ARRAYS = ("obs", "actions", "logp", "rewards", "terminated", "truncated", "next_obs")


def array_spec(agent: str, t: int, obs_dim: int | None = None) -> dict[str, tuple[tuple[int, ...], type]]:
    """(shape, dtype) of each array of a T-step segment of ``agent``: the one definition the
    in-process path and the wire both check against. ``obs_dim``: the run's observation width
    (frames stacked, `minesar.sim.history.stacked_obs_dim`); default one frame."""
    d = OBS_DIM[agent] if obs_dim is None else int(obs_dim)
    spec = ACTION_SPECS[agent]
    return {
        "obs": ((t, d), np.float32),
        "next_obs": ((t, d), np.float32),
        "logp": ((t,), np.float32),
        "rewards": ((t,), np.float32),
        "terminated": ((t,), np.bool_),
        "truncated": ((t,), np.bool_),
        "actions": (((t, spec.dim), np.float32) if spec.is_continuous else ((t,), np.int64)),
    }


def check_arrays(agent: str, arrays: dict, t: int, obs_dim: int | None = None) -> tuple[str, str, str] | None:
    """The first problem as (reason, array name, detail), or None. Reasons: type, dtype,
    shape, nonfinite, value (the wire's drop counters use them)."""
    for name, (shape, dtype) in array_spec(agent, t, obs_dim).items():
        a = arrays[name]
        if not isinstance(a, np.ndarray):
            return ("type", name, "not an array")
        if a.dtype != dtype:
            return ("dtype", name, f"dtype {a.dtype}, want {np.dtype(dtype)}")
        if a.shape != shape:
            return ("shape", name, f"shape {a.shape}, want {shape}")
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            return ("nonfinite", name, "non-finite values")
    spec = ACTION_SPECS[agent]
    acts = arrays["actions"]
    if not spec.is_continuous and t and (acts.min() < 0 or acts.max() >= spec.dim):
        return ("value", "actions", f"outside 0..{spec.dim - 1}")
    return None
