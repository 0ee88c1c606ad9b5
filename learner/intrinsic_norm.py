"""Curiosity's reward on a fixed scale: divide it by the running std of its discounted return.

Why: the ICM's reward is a prediction error, and its size says nothing about the task's. Under
the paper's numbers it is 1e-7 of the extrinsic signal per step (rewards O(10^4), curiosity
0.02 x an error that falls below 1e-3 within 0.5 M steps), so it moves nothing; and however it
is scaled, it shrinks by orders of magnitude as the forward model learns. Burda et al. 2018
("Large-Scale Study of Curiosity-Driven Learning", sec. 2.2) and RND (Burda et al. 2019)
divide the intrinsic reward by a running estimate of the std of its discounted sum, so a
curiosity coefficient means the same thing all run long. The discounted sum here is the
forward filter R_t = gamma R_{t-1} + r_t run along each segment from 0 (an actor's segments of
one env are not kept in order across batches); with a 64-step horizon and gamma 0.99 it reaches
about half of the stationary R, which only rescales the coefficient.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from minesar.nn.normalizer import RunningMeanStd

__all__ = ["IntrinsicRewardNormalizer", "forward_filtered_returns"]

VAR_FLOOR = 1e-8  # added to the variance: far below a live ICM's (docs/learning.md), so the division is scale-free


def forward_filtered_returns(rewards: np.ndarray, lengths: Sequence[int], terminated: np.ndarray,
                             gamma: float) -> np.ndarray:
    """R_t = gamma * R_{t-1} + r_t along each segment (``lengths`` sum to ``len(rewards)``),
    starting from 0 at each segment and after each terminated step."""
    rewards = np.asarray(rewards, np.float64)
    if sum(int(n) for n in lengths) != len(rewards):
        raise ValueError(f"forward_filtered_returns: lengths sum to {sum(lengths)}, rewards have {len(rewards)}")
    out = np.empty_like(rewards)
    start = 0
    for n in lengths:
        acc = 0.0
        for t in range(start, start + int(n)):
            acc = gamma * acc + rewards[t]
            out[t] = acc
            if terminated[t]:
                acc = 0.0
        start += int(n)
    return out


class IntrinsicRewardNormalizer:
    """``normalize(r, ...)`` = r / std(R), the std merged over every batch seen so far."""

    def __init__(self, gamma: float) -> None:
        self.gamma = float(gamma)
        self.returns = RunningMeanStd(())

    def normalize(self, rewards: np.ndarray, lengths: Sequence[int], terminated: np.ndarray) -> np.ndarray:
        self.returns.update(forward_filtered_returns(rewards, lengths, terminated, self.gamma))
        return np.asarray(rewards, np.float64) / np.sqrt(self.returns.var + VAR_FLOOR)

    def state_dict(self) -> dict[str, Any]:
        return self.returns.state_dict()

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.returns.load_state_dict(state)
