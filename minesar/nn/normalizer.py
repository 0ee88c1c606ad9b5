"""Running mean / variance of observations, merged batch by batch (Chan et al. 1979).

Statistics are float64 (count included) so long runs do not drift; normalised values
are clipped to +-``clip`` (5, as ML-Agents). The stats ship with every checkpoint,
policy file and weights message: ``state_dict()`` is plain numpy / python.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np

EPS = 1e-8


class RunningMeanStd:
    def __init__(self, shape: int | tuple[int, ...], clip: float = 5.0) -> None:
        self.shape: tuple[int, ...] = (shape,) if isinstance(shape, int) else tuple(shape)
        self.clip = float(clip)
        self.mean = np.zeros(self.shape, np.float64)
        self.var = np.ones(self.shape, np.float64)
        self.count = 0.0

    def update(self, x: np.ndarray, mirror: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        """Merge a batch ``[N, *shape]`` into the running statistics. ``mirror``: a
        ``minesar.sim.mirror.MirrorMap``; the batch is merged with its mirror image, so the
        statistics stay mirror-symmetric and normalising commutes with mirroring (what a
        mirror-equivariant ``ActorCritic`` reads)."""
        x = np.asarray(x, np.float64).reshape((-1, *self.shape))
        if mirror is not None:
            x = np.concatenate([x, mirror(x)], axis=0)
        n = float(x.shape[0])
        if n == 0:
            return
        b_mean, b_var = x.mean(0), x.var(0)
        total = self.count + n
        delta = b_mean - self.mean
        m2 = self.var * self.count + b_var * n + delta**2 * self.count * n / total
        self.mean = self.mean + delta * n / total
        self.var = m2 / total
        self.count = total

    def normalize(self, x: np.ndarray) -> np.ndarray:
        """``clip((x - mean) / sqrt(var + 1e-8), -clip, clip)`` as float32."""
        z = (np.asarray(x, np.float64) - self.mean) / np.sqrt(self.var + EPS)
        return np.clip(z, -self.clip, self.clip).astype(np.float32)

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": float(self.count), "clip": self.clip}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        mean = np.asarray(state["mean"], np.float64)
        var = np.asarray(state["var"], np.float64)
        if mean.shape != self.shape or var.shape != self.shape:
            raise ValueError(f"normalizer: stats of shape {mean.shape}/{var.shape}, want {self.shape}")
        self.mean, self.var = mean.copy(), var.copy()
        self.count = float(state["count"])
        self.clip = float(state.get("clip", self.clip))

    @classmethod
    def from_state(cls, state: Mapping[str, Any]) -> "RunningMeanStd":
        rms = cls(tuple(np.asarray(state["mean"]).shape), float(state.get("clip", 5.0)))
        rms.load_state_dict(state)
        return rms
