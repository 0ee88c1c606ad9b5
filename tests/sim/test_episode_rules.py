"""The stage-2 episode rules of minesar.sim.env, each forced and checked on its own."""
from __future__ import annotations

import numpy as np

from minesar.mavlink.commands import RateThrustCommand
from minesar.sim import make_env
from minesar.sim.env import HOLD

DIVE = RateThrustCommand(0.0, 0.0, 0.0, 0.0)   # no thrust: the UAV falls to the floor


def stage2(seed: int = 0):
    env = make_env("original", stage=2)
    env.reset(seed=seed)
    return env


def test_uav_collision_truncates_the_ugv_episode():
    env = stage2()
    for _ in range(200):
        obs, rew, term, trunc, info = env.step_commands({"uav": DIVE, "ugv": HOLD})
        if term["uav"]:
            break
    assert env.outcome["uav"]["collided"] and term["uav"]
    # the UGV's episode ends with it, as a truncation (bootstrapped), not a termination
    assert trunc["ugv"] and not term["ugv"]
    assert not env.outcome["ugv"]["collided"] and not env.outcome["ugv"]["timeout"]
    assert env.agents == [] and not env.task_success


def test_ugv_arriving_ends_its_episode_while_the_uav_flies_on():
    env = stage2()
    vx, vy = env.victim
    env.ugv.x, env.ugv.y = vx - 0.2 * env.layout.theta_1, vy   # within theta_1 of the victim
    env._ugv_d = env._dist(env.ugv.x, env.ugv.y)
    obs, rew, term, trunc, info = env.step_commands({"uav": HOLD, "ugv": HOLD})
    assert term["ugv"] and not trunc["ugv"] and env.outcome["ugv"]["arrived"]
    assert not term["uav"] and not trunc["uav"]
    assert env.agents == ["uav"] and env.task_success
    assert rew["ugv"] > env.rewards.ugv_arrive - 50         # the arrival reward was paid
    # the UAV goes on alone: only its action is needed now
    obs, rew, term, trunc, info = env.step_commands({"uav": HOLD})
    assert set(rew) == {"uav"} and env.agents == ["uav"]


def test_stage2_timeout_truncates_both():
    env = stage2()
    env.max_steps = 5
    for i in range(5):
        assert env.agents == ["uav", "ugv"], i
        obs, rew, term, trunc, info = env.step_commands({"uav": HOLD, "ugv": HOLD})
    assert trunc == {"uav": True, "ugv": True} and term == {"uav": False, "ugv": False}
    assert env.outcome["uav"]["timeout"] and env.outcome["ugv"]["timeout"]
    assert env.agents == [] and env.t == 5
