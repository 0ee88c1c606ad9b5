"""Generalised advantage estimation over segments, with a value for every step's successor.

Segments carry ``next_obs`` per step (envs auto-reset), so the bootstrap value of step t
is ``V(next_obs_t)`` and no step needs the next row of another episode:

    delta_t = r_t + gamma * V(next_obs_t) * (1 - terminated_t) - V(obs_t)
    A_t     = delta_t + gamma * lambda * (1 - (terminated_t or truncated_t)) * A_{t+1}

A truncated step (time limit) still bootstraps through ``delta``; the last step of a
segment bootstraps only through ``delta`` (``A_{T} = 0``). Returns = A + V(obs).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np


def gae(
    rewards: np.ndarray,
    values: np.ndarray,
    next_values: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    gamma: float,
    lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """GAE over ``[N, T]`` arrays (N segments of equal length T) or ``[T]``.

    Returns ``(advantages, returns)`` of the input's shape, float32.
    """
    r = np.atleast_2d(np.asarray(rewards, np.float64))
    v = np.atleast_2d(np.asarray(values, np.float64))
    nv = np.atleast_2d(np.asarray(next_values, np.float64))
    term = np.atleast_2d(np.asarray(terminated, bool))
    cont = ~(term | np.atleast_2d(np.asarray(truncated, bool)))
    delta = r + gamma * nv * (~term) - v
    adv = np.zeros_like(delta)
    last = np.zeros(delta.shape[0])
    for t in range(delta.shape[1] - 1, -1, -1):
        last = delta[:, t] + gamma * lam * cont[:, t] * last
        adv[:, t] = last
    shape = np.shape(rewards)
    return adv.reshape(shape).astype(np.float32), (adv + v).reshape(shape).astype(np.float32)


def gae_flat(
    rewards: np.ndarray,
    values: np.ndarray,
    next_values: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    lengths: Sequence[int],
    gamma: float,
    lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """GAE over segments concatenated along one axis (``lengths`` sum to the total).

    Segments are padded to the longest into ``[N, T_max]`` and done together; a padded
    tail never leaks into a real step because the last real step stops the recursion.
    """
    lengths = [int(n) for n in lengths]
    total = sum(lengths)
    if total != len(rewards):
        raise ValueError(f"gae_flat: lengths sum to {total}, arrays have {len(rewards)}")
    n, t_max = len(lengths), max(lengths)
    mask = np.arange(t_max)[None, :] < np.asarray(lengths)[:, None]

    def pad(x: np.ndarray, fill: float | bool) -> np.ndarray:
        out = np.full((n, t_max), fill, dtype=np.asarray(x).dtype)
        out[mask] = x
        return out

    # Padding: zero rewards and values, so every padded A is 0 and the last real step of
    # each segment gets A = delta (the segment-end rule) whatever its flags.
    adv, ret = gae(pad(rewards, 0.0), pad(values, 0.0), pad(next_values, 0.0),
                   pad(terminated, False), pad(truncated, True), gamma, lam)
    return adv[mask], ret[mask]
