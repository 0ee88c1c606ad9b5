"""What a real vehicle varies that the nominal simulator does not: sensor noise and dropouts,
mass (so the thrust that hovers), the rate loop's lag and control latency, and where the local
frame's origin lies.

`VehicleRandomization` holds the ranges; `draw` picks one vehicle per episode. The env applies
it (``MineEnv(vehicle_randomization=...)``): ranges get Gaussian noise and beams drop out
(no return: the beam reads nothing within range, a down beam then sees no victim); the UAV's true
mass is the nominal one times the drawn factor while its commands still assume the nominal
mass (hover thrust off by the same factor, as with a battery or payload the autopilot does
not know about); its rate loop lags by the drawn time constant; its commands take effect the
drawn number of control steps late; with ``position_offset_m`` set, both vehicles' position
estimates read the world shifted by one drawn (x, y) offset (a real vehicle's LOCAL_POSITION_NED
origin is wherever its estimator was told the frame starts, not the simulator's mine entrance;
positions relative to each other, such as the UGV's vector to the UAV, do not move). ``scaled(k)`` widens every range by k, for the fall-off
curves of ``experiments.dr_falloff`` (k > 1 is outside what training saw).

Pure numpy: ``minesar.sim`` knows nothing of torch or zenoh.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np


# the optional pair fields: absent from a record when None, so older runs' records stay as they were
_OPTIONAL_PAIRS = ("rate_delay_s", "yaw_rate_tau_s", "position_offset_m")


@dataclass(frozen=True)
class VehicleRandomization:
    lidar_noise_m: float = 0.05      # std of the range noise is drawn in [0, this] per episode (m)
    lidar_dropout: float = 0.03      # per-beam, per-step probability of no return, drawn in [0, this]
    mass_jitter: float = 0.15        # true mass = nominal x U(1 - j, 1 + j)
    rate_tau_s: tuple[float, float] = (0.03, 0.10)   # rate-loop time constant drawn in this range (s)
    latency_steps: int = 2           # commands act 0..this many control steps late (uniform)
    # the autopilot's dead time within a step (s), drawn in this range; None = none (the range
    # was added after runs whose records lack it: drawn only when set, so their draws stay)
    rate_delay_s: tuple[float, float] | None = None
    # the yaw rate's own lag (s), drawn in this range; None = the yaw axis lags as roll and pitch
    # (rate_tau_s). Drawn last and only when set, as rate_delay_s
    yaw_rate_tau_s: tuple[float, float] | None = None
    # half-widths (m) of the local frame's origin offset along the tunnel (x) and across it (y),
    # one offset per episode shared by both vehicles; None = the world's origin (drawn last and only
    # when set, as rate_delay_s)
    position_offset_m: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for f in ("lidar_noise_m", "lidar_dropout", "mass_jitter"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"VehicleRandomization.{f}: must be a finite number >= 0, got {v!r}")
        if self.lidar_dropout >= 1 or self.mass_jitter >= 1:
            raise ValueError("VehicleRandomization: lidar_dropout and mass_jitter must be < 1")
        self._range("rate_tau_s", lambda lo, hi: 0 <= lo <= hi and math.isfinite(hi), "0 <= low <= high",
                    optional=False)
        if isinstance(self.latency_steps, bool) or not isinstance(self.latency_steps, int) or self.latency_steps < 0:
            raise ValueError(f"VehicleRandomization.latency_steps: must be an int >= 0, got {self.latency_steps!r}")
        self._range("rate_delay_s", lambda lo, hi: 0.0 <= lo <= hi < 0.1,
                    "0 <= low <= high < 0.1 s (a control step; longer is latency_steps)")
        self._range("yaw_rate_tau_s", lambda lo, hi: 0.0 <= lo <= hi <= 2.0, "0 <= low <= high <= 2 s")
        self._range("position_offset_m", lambda x, y: 0.0 <= x <= 50.0 and 0.0 <= y <= 50.0,
                    "[x, y] half-widths in 0..50 m")

    def _range(self, name: str, ok, want: str, optional: bool = True) -> None:
        """A [low, high] (or [x, y]) field made a float pair, or ValueError naming it and what it wants; an
        optional one may be None (not drawn)."""
        value = getattr(self, name)
        if value is None and optional:
            return
        try:
            lo, hi = (float(x) for x in value)
        except (TypeError, ValueError):
            raise ValueError(f"VehicleRandomization.{name}: want [low, high], got {value!r}") from None
        if not ok(lo, hi):
            raise ValueError(f"VehicleRandomization.{name}: want {want}, got {value!r}")
        object.__setattr__(self, name, (lo, hi))

    @classmethod
    def none(cls) -> "VehicleRandomization":
        """The nominal vehicle (every range collapsed onto the simulator's own values)."""
        return cls(0.0, 0.0, 0.0, (0.05, 0.05), 0)

    def scaled(self, k: float, nominal_tau: float = 0.05) -> "VehicleRandomization":
        """Every range k times as wide around the nominal vehicle (k = 1: this; k > 1: beyond it)."""
        if not (k >= 0 and math.isfinite(k)):
            raise ValueError(f"scale must be a finite number >= 0, got {k!r}")
        lo, hi = self.rate_tau_s
        return VehicleRandomization(
            lidar_noise_m=self.lidar_noise_m * k, lidar_dropout=min(self.lidar_dropout * k, 0.95),
            mass_jitter=min(self.mass_jitter * k, 0.9),
            rate_tau_s=(max(0.0, nominal_tau - (nominal_tau - lo) * k), nominal_tau + (hi - nominal_tau) * k),
            latency_steps=int(round(self.latency_steps * k)), rate_delay_s=self.rate_delay_s,
            yaw_rate_tau_s=self.yaw_rate_tau_s,
            position_offset_m=None if self.position_offset_m is None
            else (self.position_offset_m[0] * k, self.position_offset_m[1] * k))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["rate_tau_s"] = list(self.rate_tau_s)
        for f in _OPTIONAL_PAIRS:
            if d[f] is None:
                del d[f]                # the records of runs before it stay as they were
            else:
                d[f] = list(d[f])
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "VehicleRandomization":
        known = {f.name for f in fields(cls)}
        extra = set(d) - known
        if extra:
            raise ValueError(f"VehicleRandomization: unknown fields {sorted(extra)}")
        return cls(**{k: (tuple(v) if k in ("rate_tau_s", *_OPTIONAL_PAIRS) and v is not None else v)
                      for k, v in d.items()})

    def draw(self, rng: np.random.Generator) -> "EpisodeVehicle":
        lo, hi = self.rate_tau_s
        return EpisodeVehicle(
            lidar_sigma=float(rng.uniform(0.0, self.lidar_noise_m)) if self.lidar_noise_m else 0.0,
            dropout=float(rng.uniform(0.0, self.lidar_dropout)) if self.lidar_dropout else 0.0,
            mass_factor=float(rng.uniform(1 - self.mass_jitter, 1 + self.mass_jitter)) if self.mass_jitter else 1.0,
            rate_tau=float(rng.uniform(lo, hi)) if hi > lo else lo,
            latency=int(rng.integers(0, self.latency_steps + 1)) if self.latency_steps else 0,
            # drawn last, and only when set, so the draws of earlier configs do not move
            rate_delay=0.0 if self.rate_delay_s is None else float(rng.uniform(*self.rate_delay_s)),
            yaw_rate_tau=None if self.yaw_rate_tau_s is None else float(rng.uniform(*self.yaw_rate_tau_s)),
            position_offset=(0.0, 0.0) if self.position_offset_m is None
            else (float(rng.uniform(-self.position_offset_m[0], self.position_offset_m[0])),
                  float(rng.uniform(-self.position_offset_m[1], self.position_offset_m[1]))))


@dataclass(frozen=True)
class EpisodeVehicle:
    """The vehicle of one episode."""

    lidar_sigma: float
    dropout: float
    mass_factor: float
    rate_tau: float
    latency: int
    rate_delay: float = 0.0   # s, dead time within a step
    yaw_rate_tau: float | None = None   # s, the yaw rate's own lag; None = rate_tau
    position_offset: tuple[float, float] = (0.0, 0.0)   # m, added to both vehicles' x, y estimates

    def corrupt(self, ranges, max_range: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Normalised ranges (1 = nothing within ``max_range`` metres) as this vehicle's sensor
        reads them: noise of ``lidar_sigma`` metres, clipped to [0, 1], dropouts read 1; and which
        beams dropped out."""
        r = np.asarray(ranges, dtype=np.float64)
        if self.lidar_sigma > 0:
            r = np.clip(r + rng.normal(0.0, self.lidar_sigma / max_range, r.shape), 0.0, 1.0)
        dropped = rng.random(r.shape) < self.dropout if self.dropout > 0 else np.zeros(r.shape, bool)
        if dropped.any():
            r = np.where(dropped, 1.0, r)
        return r, dropped
