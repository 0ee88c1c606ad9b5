"""The single-agent Gymnasium wrapper of the stage-1 UAV task."""
from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from minesar.sim import make_env
from minesar.sim.gym_uav import ENV_ID, UAVSearchEnv


def test_passes_gymnasium_env_checker() -> None:
    check_env(UAVSearchEnv("original", seed=0), skip_render_check=True)


def test_registered_id_and_overrides() -> None:
    env = gymnasium.make(ENV_ID, layout="complex", seed=1, tunnel_width=12.0, time_limit_s=5.0)
    assert env.unwrapped.layout.tunnel_width == 12.0
    obs, info = env.reset()
    assert obs.shape == env.observation_space.shape and info["is_success"] is False
    with pytest.raises(ValueError):
        UAVSearchEnv("original", not_a_field=1)


def test_same_transitions_as_the_stage1_mine_env() -> None:
    """The wrapper is the env MineSAR trains on: identical observations, rewards and ends."""
    wrapped, ref = UAVSearchEnv("original", seed=5), make_env("original", stage=1, seed=5)
    o1, _ = wrapped.reset(seed=5)
    o2, _ = ref.reset(seed=5)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(400):
        np.testing.assert_array_equal(o1, o2["uav"])
        a = rng.uniform(-0.5, 0.5, 4).astype(np.float32)
        o1, r1, t1, tr1, info = wrapped.step(a)
        o2d, r2, t2, tr2, _ = ref.step({"uav": a})
        o2 = o2d
        assert (r1, t1, tr1) == (r2["uav"], t2["uav"], tr2["uav"])
        if t1 or tr1:
            ends += 1
            assert info["is_success"] == info["arrived"]
            o1, _ = wrapped.reset()
            o2, _ = ref.reset()
    assert ends >= 1


def test_seeded_resets_are_reproducible() -> None:
    a, b = UAVSearchEnv("original", seed=9), UAVSearchEnv("original", seed=9)
    np.testing.assert_array_equal(a.reset()[0], b.reset()[0])
    np.testing.assert_array_equal(a.reset(seed=3)[0], b.reset(seed=3)[0])
