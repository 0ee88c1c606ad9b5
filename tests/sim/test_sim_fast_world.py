"""The fast world queries (direct Chipmunk calls, merged queries) give the same observations,
rewards and episode ends as the reference path (pymunk's public API, separate queries)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from minesar.sim import make_env
from minesar.sim.world import MineWorld


def _rollout(layout: str, stage: int, fast: bool, steps: int, seed: int) -> list:
    env = make_env(layout, stage=stage, seed=seed)
    env.world = MineWorld(env.layout, fast=fast)
    rng = np.random.default_rng(seed)
    out = []
    obs, _ = env.reset(seed=seed)
    out.append(obs)
    for _ in range(steps):
        acts = {}
        if "uav" in env.agents:
            a = rng.uniform(-0.6, 0.6, 4)
            a[3] = rng.uniform(-0.4, 0.5)  # climbs and sinks: beams over and into rocks, floor crashes
            acts["uav"] = a
        if "ugv" in env.agents:
            acts["ugv"] = int(rng.integers(8))
        obs, rew, term, trunc, _ = env.step(acts)
        out.append((obs, rew, term, trunc))
        if not env.agents:
            obs, _ = env.reset()
            out.append(obs)
    return out


def _equal(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


@pytest.mark.parametrize("layout,stage", [("original", 1), ("original", 2), ("complex", 2)])
def test_fast_world_rollouts_are_identical(layout: str, stage: int) -> None:
    ref = _rollout(layout, stage, fast=False, steps=600, seed=11)
    fast = _rollout(layout, stage, fast=True, steps=600, seed=11)
    assert _equal(ref, fast)


def test_fast_queries_equal_reference_on_random_rays() -> None:
    """first_hit, down_beam and body_collides at heights below, between and above the rocks."""
    env = make_env("original", stage=2, seed=0)
    env.reset(seed=0)
    f, r = MineWorld(env.layout, fast=True), MineWorld(env.layout, fast=False)
    for w in (f, r):
        w.place_victim(1)
    rng = np.random.default_rng(0)
    L = env.layout
    hits = 0
    for _ in range(3000):
        x, y = rng.uniform(0, L.tunnel_length + 8), rng.uniform(-L.tunnel_width / 2, L.tunnel_width / 2)
        th = rng.uniform(-math.pi, math.pi)
        h = float(rng.choice([0.0, 0.3, 0.55, 0.75, 1.5, 3.0]))
        end = (x + 10 * math.cos(th), y + 10 * math.sin(th))
        a = f.first_hit((x, y), end, h)
        assert a == r.first_hit((x, y), end, h)
        hits += a < 1.0
        assert f.down_beam(x, y, h + 0.2, th, 0.26, 12.0) == r.down_beam(x, y, h + 0.2, th, 0.26, 12.0)
        b = (x + rng.normal(0, 1), y + rng.normal(0, 1))
        assert f.body_collides((x, y), b, 0.3, h) == r.body_collides((x, y), b, 0.3, h)
    assert hits > 500  # the rays do hit things


def test_fast_world_issues_fewer_queries_in_stage_2() -> None:
    counts = {}
    for fast in (False, True):
        env = make_env("original", stage=2, seed=3)
        env.world = MineWorld(env.layout, fast=fast)
        env.reset(seed=3)
        for _ in range(50):
            if not env.agents:
                env.reset()
            env.step({a: (np.array([0.0, 0.1, 0.0, 0.05]) if a == "uav" else 1) for a in env.agents})
        counts[fast] = env.world.counters.segment_queries
    assert counts[True] < 0.8 * counts[False]
