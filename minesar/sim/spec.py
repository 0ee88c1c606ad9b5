"""The observation and action layout of each agent, defined once.

Training, evaluation, export and the MAVLink flight bridge all read these
constants, so an observation means the same thing everywhere. Field order is
part of the exported policy's contract: append, never reorder.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

AGENTS: tuple[str, str] = ("uav", "ugv")


def stage_agents(stage: int) -> tuple[str, ...]:
    """The agents that act and learn in a training stage: the UAV alone in stage 1, both in
    stage 2 (the paper's two stages). The learner, the actors' collectors and pacing, and the
    SITL all ask this one rule."""
    if stage not in (1, 2):
        raise ValueError(f"stage: must be 1 or 2, got {stage!r}")
    return AGENTS if stage == 2 else ("uav",)

# --- UAV -------------------------------------------------------------------
# Forward beams: horizontal, in the body's heading frame, at flight altitude.
UAV_FORWARD_BEAM_ANGLES_DEG: tuple[float, ...] = (-60.0, -45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0, 60.0)
# Down beams: same azimuths relative to heading, tilted down by the layout's
# ``down_beam_tilt_deg``; each reports (normalised distance, victim flag).
UAV_DOWN_BEAM_ANGLES_DEG: tuple[float, ...] = (-60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0)
UAV_ACTION_NAMES: tuple[str, ...] = ("roll_rate", "pitch_rate", "yaw_rate", "thrust")
UAV_ACTION_DIM = len(UAV_ACTION_NAMES)

# --- UGV -------------------------------------------------------------------
UGV_BEAM_ANGLES_DEG: tuple[float, ...] = tuple(float(a) for a in range(-90, 91, 10))  # 19 beams
# The paper's Table I: (speed m/s, turn direction; -1 = left).
UGV_ACTIONS: tuple[tuple[float, int], ...] = (
    (1.5, -1), (1.5, 0), (1.5, 1),
    (3.0, -1), (3.0, 0), (3.0, 1),
    (0.75, -1), (0.75, 1),
)
UGV_NUM_ACTIONS = len(UGV_ACTIONS)


@dataclass(frozen=True)
class ObsField:
    name: str
    size: int


def _layout(fields: list[ObsField]) -> dict[str, slice]:
    out: dict[str, slice] = {}
    start = 0
    for f in fields:
        out[f.name] = slice(start, start + f.size)
        start += f.size
    return out


UAV_OBS_FIELDS: list[ObsField] = [
    ObsField("forward_ranges", len(UAV_FORWARD_BEAM_ANGLES_DEG)),  # distance / range, 1 = nothing hit
    ObsField("down_ranges", len(UAV_DOWN_BEAM_ANGLES_DEG)),        # 3-D distance / range
    ObsField("down_victim", len(UAV_DOWN_BEAM_ANGLES_DEG)),        # 1 if the beam hit the victim
    ObsField("position", 3),                                      # x, y (m, world), altitude (m, up)
    ObsField("quaternion", 4),                                    # w, x, y, z body->world (z down, NED-like)
    ObsField("prev_action", UAV_ACTION_DIM),                      # last action in [-1, 1]
]
UGV_OBS_FIELDS: list[ObsField] = [
    ObsField("ranges", len(UGV_BEAM_ANGLES_DEG)),  # distance / range, distance only
    ObsField("uav_rel", 2),                        # UAV position minus UGV position in the UGV body frame (m)
    ObsField("uav_bearing", 1),                    # angle to the UAV from the UGV heading / pi, in [-1, 1]
    ObsField("position", 2),                       # x, y (m, world)
    ObsField("heading", 2),                        # cos, sin of yaw
    ObsField("prev_action", UGV_NUM_ACTIONS),      # one-hot of the last action (all zero at reset)
]
UAV_OBS_SLICES = _layout(UAV_OBS_FIELDS)
UGV_OBS_SLICES = _layout(UGV_OBS_FIELDS)
UAV_OBS_DIM = sum(f.size for f in UAV_OBS_FIELDS)
UGV_OBS_DIM = sum(f.size for f in UGV_OBS_FIELDS)

OBS_DIM: dict[str, int] = {"uav": UAV_OBS_DIM, "ugv": UGV_OBS_DIM}
OBS_SLICES: dict[str, dict[str, slice]] = {"uav": UAV_OBS_SLICES, "ugv": UGV_OBS_SLICES}


@dataclass(frozen=True)
class ActionSpec:
    """What a policy must output for an agent."""

    kind: str  # "continuous" (Box [-1, 1]^dim) or "discrete" (n choices)
    dim: int   # continuous: vector length; discrete: number of choices

    @property
    def is_continuous(self) -> bool:
        return self.kind == "continuous"


ACTION_SPECS: dict[str, ActionSpec] = {
    "uav": ActionSpec("continuous", UAV_ACTION_DIM),
    "ugv": ActionSpec("discrete", UGV_NUM_ACTIONS),
}


def split_obs(agent: str, obs: np.ndarray) -> dict[str, np.ndarray]:
    """Name the fields of one observation (for debugging, telemetry, the bridge)."""
    return {name: obs[..., s] for name, s in OBS_SLICES[agent].items()}


# --- the observation builders: the env and the MAVLink flight bridge both call these ---------
def uav_observation(forward: list[float], down: list[float], victim: list[float], position: tuple[float, float, float],
                    quaternion: tuple[float, float, float, float], prev_action: np.ndarray) -> np.ndarray:
    """The UAV vector in ``UAV_OBS_FIELDS`` order. ``forward``/``down`` are distances as a fraction
    of the beam's range (1 = nothing within range), ``victim`` 0/1 per down beam, ``position``
    (x, y, altitude) in metres, ``quaternion`` (w, x, y, z) body FRD -> world NED."""
    vals = [*forward, *down, *victim, *position, *quaternion]
    out = np.empty(UAV_OBS_DIM, np.float32)
    n = len(vals)
    if n != UAV_OBS_DIM - UAV_ACTION_DIM:
        raise ValueError(f"uav observation: {n} sensor values, want {UAV_OBS_DIM - UAV_ACTION_DIM}")
    out[:n] = vals
    out[n:] = prev_action
    return out


def ugv_observation(ranges: list[float], position: tuple[float, float], yaw: float, uav_position: tuple[float, float],
                    prev_action: int) -> np.ndarray:
    """The UGV vector in ``UGV_OBS_FIELDS`` order from its lidar (fractions of range), its own
    planar pose (m, rad, NED yaw) and the UAV's planar position; ``prev_action`` is the Table I
    index sent last (-1: none yet, all-zero one-hot)."""
    dx, dy = uav_position[0] - position[0], uav_position[1] - position[1]
    c, s = math.cos(yaw), math.sin(yaw)
    rx, ry = c * dx + s * dy, -s * dx + c * dy
    vals = [*ranges, rx, ry, math.atan2(ry, rx) / math.pi, position[0], position[1], c, s]
    n = len(vals)
    if n != UGV_OBS_DIM - UGV_NUM_ACTIONS:
        raise ValueError(f"ugv observation: {n} sensor values, want {UGV_OBS_DIM - UGV_NUM_ACTIONS}")
    out = np.zeros(UGV_OBS_DIM, np.float32)
    out[:n] = vals
    if prev_action >= 0:
        out[n + prev_action] = 1.0
    return out

