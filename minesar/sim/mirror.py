"""The mine's mirror symmetry, as maps on observations and actions.

Every mine the training draws is as likely as its mirror image in the tunnel's axis (world
y -> -y): the two branches turn by the same angle each way, the victim sits in either with the
same chance at mirrored places, and the protocol draws obstacles and start poses from boxes
centred on the axis. So an optimal policy can be taken mirror-equivariant: in the mirrored world
it does the mirrored thing. A policy built so (``minesar.nn.networks.ActorCritic(mirror=...)``)
cannot prefer one side or one branch for no reason it observes, which is how runs fail on the
wide tunnel of ``complex``: the UAV flies to one side of it whichever branch holds the victim,
and stage 1's one-branch mode (docs/learning.md).

A map is ``(perm, sign)``: the mirrored vector is ``x[..., perm] * sign``. Each map is its own
inverse. The observation maps follow ``minesar.sim.spec``'s field order frame by frame:

- beams: every beam set is symmetric about the heading, so beam i trades places with beam n-1-i;
- positions: y flips (x, altitude stay); the UGV's bearing to the UAV and the UAV's position in
  its body frame flip the same way; heading (cos, sin) flips sin;
- the UAV's quaternion (w, x, y, z): a reflection in the x-z plane maps rotation R to M R M with
  M = diag(1, -1, 1), whose quaternion is (w, -x, y, -z);
- body rates are a pseudovector: roll and yaw rates flip, pitch rate and thrust stay;
- the UGV's actions (the paper's Table I): each left turn trades places with the same speed's
  right turn, and straight ahead stays.

``tests/sim/test_sim_mirror.py`` checks these against the simulator: the mirrored world, driven
by the mirrored actions, gives the mirrored observations.

numpy only.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from minesar.sim.spec import ACTION_SPECS, OBS_DIM, OBS_SLICES, UGV_ACTIONS, ActionSpec


@dataclass(frozen=True)
class MirrorMap:
    """``x -> x[..., perm] * sign`` on the last axis."""

    perm: tuple[int, ...]
    sign: tuple[float, ...]

    def __post_init__(self) -> None:
        n = len(self.perm)
        if sorted(self.perm) != list(range(n)) or len(self.sign) != n:
            raise ValueError(f"MirrorMap: perm must be a permutation of 0..{n - 1} with one sign each")
        if any(s not in (-1.0, 1.0) for s in self.sign):
            raise ValueError(f"MirrorMap: signs must be +-1, got {self.sign}")
        p, s = np.asarray(self.perm), np.asarray(self.sign)
        if not (np.array_equal(p[p], np.arange(n)) and np.array_equal(s * s[p], np.ones(n))):
            raise ValueError("MirrorMap: a mirror must be its own inverse")

        # index and sign arrays built once: actors mirror every observation batch they act on
        object.__setattr__(self, "_index", p)
        object.__setattr__(self, "_sign", s.astype(np.float32))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x)[..., self._index] * self._sign

    @property
    def dim(self) -> int:
        return len(self.perm)


def _reversed(s: slice) -> list[int]:
    return list(range(s.start, s.stop))[::-1]


def _frame_map(agent: str) -> tuple[list[int], list[float]]:
    n = OBS_DIM[agent]
    perm, sign = list(range(n)), [1.0] * n
    sl = OBS_SLICES[agent]

    def flip(i: int) -> None:
        sign[i] = -1.0

    if agent == "uav":
        for name in ("forward_ranges", "down_ranges", "down_victim"):
            perm[sl[name]] = _reversed(sl[name])
        flip(sl["position"].start + 1)                       # y
        q = sl["quaternion"].start
        flip(q + 1), flip(q + 3)                             # (w, x, y, z) -> (w, -x, y, -z)
    elif agent == "ugv":
        perm[sl["ranges"]] = _reversed(sl["ranges"])
        flip(sl["uav_rel"].start + 1)                        # the UAV's y in the UGV's body frame
        flip(sl["uav_bearing"].start)
        flip(sl["position"].start + 1)
        flip(sl["heading"].start + 1)                        # sin(yaw)
    # the previous action (the UAV's vector, the UGV's one-hot) mirrors as an action does
    act, a = action_mirror(agent), sl["prev_action"].start
    for k in range(act.dim):
        perm[a + k], sign[a + k] = a + act.perm[k], act.sign[k]
    return perm, sign


# roll_rate and yaw_rate (minesar.sim.spec.UAV_ACTION_NAMES) change sign in the mirror
UAV_ACTION_SIGN_FLIPS: tuple[int, ...] = (0, 2)
# each UGV action's mirror image: the same speed, the turn reversed
UGV_ACTION_MIRROR: tuple[int, ...] = tuple(UGV_ACTIONS.index((v, -t)) for v, t in UGV_ACTIONS)


def observation_mirror(agent: str, obs_dim: int) -> MirrorMap:
    """The mirror of ``agent``'s observation of width ``obs_dim`` (one frame, or stacked frames
    of ``minesar.sim.history``, each mirrored alike)."""
    if agent not in OBS_DIM:
        raise ValueError(f"mirror: unknown agent {agent!r}")
    frame = OBS_DIM[agent]
    if obs_dim <= 0 or obs_dim % frame:
        raise ValueError(f"observation_mirror: {agent!r} observes {frame} per frame, got width {obs_dim}")
    perm0, sign0 = _frame_map(agent)
    perm: list[int] = []
    for k in range(obs_dim // frame):
        perm += [k * frame + p for p in perm0]
    return MirrorMap(tuple(perm), tuple(sign0 * (obs_dim // frame)))


def action_mirror(agent: str) -> MirrorMap:
    """The mirror of ``agent``'s action: the UAV's continuous vector, or the UGV's logits/one-hot
    over Table I."""
    if agent not in ACTION_SPECS:
        raise ValueError(f"mirror: unknown agent {agent!r}")
    spec = ACTION_SPECS[agent]
    if agent == "uav":
        sign = [1.0] * spec.dim
        for k in UAV_ACTION_SIGN_FLIPS:
            sign[k] = -1.0
        return MirrorMap(tuple(range(spec.dim)), tuple(sign))
    return MirrorMap(UGV_ACTION_MIRROR, (1.0,) * spec.dim)


def mirror_maps(agent: str, obs_dim: int) -> tuple[MirrorMap, MirrorMap]:
    """``(observation map, action map)`` of ``agent``: what a mirror-equivariant network averages over."""
    return observation_mirror(agent, obs_dim), action_mirror(agent)


def mirror_maps_of(net_kwargs: Mapping[str, Any]) -> tuple[MirrorMap, MirrorMap] | None:
    """The maps a network's ``net_kwargs`` declare (``mirror: true``), else None. The agent is the
    one whose action spec the kwargs name: the UAV's is continuous, the UGV's discrete."""
    if not net_kwargs.get("mirror"):
        return None
    spec = ActionSpec(str(net_kwargs["action_kind"]), int(net_kwargs["action_dim"]))
    agents = [a for a, s in ACTION_SPECS.items() if s == spec]
    if not agents:
        raise ValueError(f"net_kwargs: no agent has the action spec {spec}")
    return mirror_maps(agents[0], int(net_kwargs["obs_dim"]))
