"""Can the UAV tell the victim's branch from the fork centre? The property that makes a world
exploration-hard, measured with the env's own sensors.

Why: the `hard` builtins claim that from the fork centre at the start altitude the victim's
branch cannot be told, so the UAV has to climb or fly into a branch to find it (where, in
our `original`, the outer down beams reach both victim places and hand it a vantage point,
docs/results/stage1/README.md). A claim like that belongs to the observation, not to a sketch of
beam geometry: here the UAV is placed at the fork centre, rotated through every yaw, and the
whole observation vector (``MineEnv._observe``, the same code that feeds training) is compared
between the two victim branches. Identical vectors at every yaw = the branch cannot be told.

    python -m minesar.sim.visibility [--layout hard ...]   # a table for the builtins

numpy + pymunk only (through ``minesar.sim.env``), like the rest of ``minesar.sim``.
"""
from __future__ import annotations

import argparse
import sys
from typing import Iterable

import numpy as np

from minesar.sim.layout import BUILTIN_LAYOUTS, Layout, load_layout

DEFAULT_YAWS_DEG: tuple[float, ...] = tuple(float(a) for a in range(0, 360, 2))


class ForkViewer:
    """Two stage-1 envs of one layout, victim in branch 0 and in branch 1, whose UAV can be put
    anywhere and observed (built once: an env costs far more than an observation)."""

    def __init__(self, layout: Layout | str) -> None:
        from minesar.sim.env import make_env
        self.layout = load_layout(layout) if not isinstance(layout, Layout) else layout
        self.envs = []
        for branch in (0, 1):
            env = make_env(self.layout, stage=1)
            env.reset(seed=0, options={"victim_branch": branch})
            self.envs.append(env)

    def view(self, altitude: float, yaw_deg: float, branch: int) -> np.ndarray:
        """The UAV's observation hovering level at the fork centre, ``altitude`` m up, heading
        ``yaw_deg`` (0 = along the tunnel), with the victim in ``branch`` (0 left, 1 right)."""
        from minesar.sim.uav import UAVState
        env = self.envs[branch]
        cx, cy = self.layout.fork_center
        env.uav = UAVState(cx, cy, altitude, yaw=float(np.radians(yaw_deg)))
        return np.asarray(env._observe("uav"), dtype=np.float64)

    def telling_yaws(self, altitude: float, yaws_deg: Iterable[float] = DEFAULT_YAWS_DEG) -> list[float]:
        """The yaws at which the two branches give different observations at ``altitude``."""
        return [y for y in yaws_deg if not np.array_equal(self.view(altitude, y, 0), self.view(altitude, y, 1))]


def branch_visible(layout: Layout | str, altitude: float | None = None,
                   yaws_deg: Iterable[float] = DEFAULT_YAWS_DEG) -> list[float]:
    """The yaws (degrees) at which the two branches give different observations from the fork
    centre at ``altitude`` (default: the layout's start altitude). Empty = cannot be told."""
    fv = ForkViewer(layout)
    return fv.telling_yaws(fv.layout.uav_start[2] if altitude is None else altitude, yaws_deg)


def lowest_seeing_altitude(layout: Layout | str, step: float = 0.01,
                           yaws_deg: Iterable[float] = DEFAULT_YAWS_DEG) -> float | None:
    """The lowest altitude (to ``step``) from which some yaw at the fork centre tells the branches
    apart, scanning up from 0.3 m to the ceiling margin; None if none does. The yaw grid (2
    degrees) is finer than the victim's width seen from the fork (~10 degrees at 6.5 m)."""
    fv = ForkViewer(layout)
    yaws = list(yaws_deg)
    alt = 0.3
    while alt <= fv.layout.tunnel_height - 0.3 + 1e-9:
        if fv.telling_yaws(alt, yaws):
            return round(alt, 3)
        alt += step
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m minesar.sim.visibility", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--layout", action="append", default=None,
                    help=f"builtin or YAML file (repeatable; default: {', '.join(BUILTIN_LAYOUTS)})")
    args = ap.parse_args(argv)
    from minesar.sim.layout import LayoutError
    print(f"{'layout':<14} {'start alt':>9}  {'branch told apart at start alt':<34} lowest altitude that tells")
    for name in args.layout or BUILTIN_LAYOUTS:
        try:
            lay = load_layout(name)
        except LayoutError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        seen = branch_visible(lay)
        told = f"yes, at {len(seen)} of {len(DEFAULT_YAWS_DEG)} yaws" if seen else "no, at no yaw"
        low = lowest_seeing_altitude(lay)
        print(f"{name:<14} {lay.uav_start[2]:>8.2f}m  {told:<34} {'never' if low is None else f'{low:.2f} m'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
