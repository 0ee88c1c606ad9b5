"""random_mine: every geometric field a mine varies, each draw a consistent layout."""
from __future__ import annotations

import numpy as np
import pytest

from minesar.sim.env import make_env
from minesar.sim.layout import load_layout, random_mine, validate


def test_draws_cover_the_ranges_and_are_valid():
    lays = [random_mine(s) for s in range(120)]
    for lay in lays:
        validate(lay)
        assert lay.uav_start[2] <= lay.tunnel_height - 0.8
        assert abs(lay.uav_start[1]) <= lay.tunnel_width / 2 - 1.0
    for field, lo, hi in (("tunnel_length", 22, 40), ("tunnel_width", 7, 15), ("tunnel_height", 3.2, 5.0),
                          ("branch_width", 4.5, 8.0), ("fork_angle_deg", 35, 70)):
        vals = np.array([getattr(lay, field) for lay in lays])
        assert vals.min() >= lo and vals.max() <= hi, field
        assert vals.max() - vals.min() > 0.6 * (hi - lo), f"{field} barely varies"
    alts = np.array([lay.uav_start[2] for lay in lays])
    assert alts.max() - alts.min() > 0.5
    assert len({len(lay.obstacles) for lay in lays}) > 3
    assert random_mine(7) == random_mine(7)


def test_env_trains_on_a_new_mine_each_episode():
    env = make_env("original", stage=2, seed=3, randomize_mine=True)
    seen = set()
    rng = np.random.default_rng(0)
    for _ in range(4):
        env.reset()
        seen.add((env.layout.tunnel_length, env.layout.tunnel_width))
        for _ in range(30):
            if not env.agents:
                break
            env.step({a: (rng.uniform(-1, 1, 4).astype(np.float32) if a == "uav" else int(rng.integers(7)))
                      for a in env.agents})
    assert len(seen) == 4
    assert env.base_layout == load_layout("original")


def test_randomisations_are_exclusive():
    with pytest.raises(ValueError, match="choose one"):
        make_env("original", randomize_mine=True, randomize_obstacles=True)


def test_range_overrides_move_one_field_outside_training():
    from experiments.dr_falloff import mine_ranges_for
    assert mine_ranges_for("width", 0) == {}
    assert mine_ranges_for("width", 2) == {"width": (17.0, 19.0)}       # (7, 15): d = 2
    env = make_env("original", stage=1, randomize_mine=mine_ranges_for("width", 2))
    widths = []
    for s in range(5):
        env.reset(seed=s)
        widths.append(env.layout.tunnel_width)
    assert all(17.0 <= w <= 19.0 for w in widths)
    with pytest.raises(ValueError, match="unknown ranges"):
        make_env("original", randomize_mine={"wind": (0, 1)})
