"""minesar.eval's batched multi-env loop (which produced every headline figure) against a
plain one-episode-at-a-time rollout of the same policies and seeds."""
from __future__ import annotations

import dataclasses

import numpy as np
import torch

from learner.config import default_config
from learner.core import LearnerCore
from minesar.eval import load_agents, run_episodes, run_policy_episode
from minesar.sim.env_config import EnvConfig
from minesar.mavlink.commands import CommandScales, RateThrustCommand, command_to_action
from minesar.sim import make_env

torch.set_num_threads(1)


def hovering_checkpoint(tmp_path) -> str:
    """A UAV that sinks slowly at a rate that depends on what it sees, so its episodes end
    after varied numbers of steps, and an untrained UGV: the
    lockstep loop must refill and retire envs correctly."""
    base = default_config()
    agents = {a: dataclasses.replace(c, hidden_units=32) for a, c in base.agents.items()}
    core = LearnerCore(dataclasses.replace(base, agents=agents, seed=4), tmp_path / "run", tensorboard=False)
    scales = CommandScales()
    hover = command_to_action(RateThrustCommand(0.0, 0.0, 0.0, scales.hover_thrust), scales)
    head = core.trainers["uav"].model.policy_head
    with torch.no_grad():
        head.weight.zero_()
        head.weight[3].copy_(torch.linspace(-0.02, 0.02, head.weight.shape[1]))
        head.bias.copy_(torch.as_tensor(hover, dtype=torch.float32))
        head.bias[3] -= 0.03
    core.counters["env_steps"] = 1
    core.save_checkpoint()
    return str(tmp_path / "run" / "checkpoints" / "latest.pt")


def test_batched_eval_equals_one_episode_at_a_time(tmp_path):
    path = hovering_checkpoint(tmp_path)
    seeds = [11, 12, 13, 14, 15, 16, 17]
    policies, _ = load_agents(path)
    batched = run_episodes(policies, EnvConfig(), 2, seeds, lockstep=3)   # 3 envs in lockstep, refilled 4 times
    env = make_env("original", stage=2)
    single = {}
    for s in seeds:
        r = run_policy_episode(env, policies, s)
        single[s] = (r["returns"]["uav"], r["returns"]["ugv"], r["success"], env.t)
    got = sorted((r["uav_return"], r["ugv_return"], r["success"], round(r["time_s"] / env.dt)) for r in batched)
    want = sorted(single.values())
    assert len(got) == len(seeds)
    assert got == want
    lengths = {w[3] for w in want}
    assert len(lengths) > 1, lengths   # episodes of varied length, so envs retire and refill out of step


def test_a_baselines_act_function_goes_through_the_same_loop(tmp_path):
    """SB3's SAC and PPO are evaluated as `FunctionPolicy`: the same loop, the same episodes."""
    from experiments.bench_vs_sb3 import evaluate as sb3_evaluate
    from minesar.eval import FunctionPolicy, summarize
    path = hovering_checkpoint(tmp_path)
    policies, _ = load_agents(path)
    seeds = [3, 4, 5, 6, 7]
    own = run_episodes({"uav": policies["uav"]}, EnvConfig(), 1, seeds, lockstep=2)
    wrapped = run_episodes({"uav": FunctionPolicy(lambda o: policies["uav"].act(o, deterministic=True))},
                           EnvConfig(), 1, seeds, lockstep=2)
    assert sorted(map(str, own)) == sorted(map(str, wrapped))
    s = summarize(wrapped)
    got = sb3_evaluate(lambda o: policies["uav"].act(o, deterministic=True), "original", 5, 3, batch=2)
    assert got["arrival"] == s["uav_arrival_rate"] and got["episodes"] == 5


def test_a_policy_is_refused_by_an_env_that_observes_another_width():
    """A one-frame policy in an env that stacks the UAV's frames would read the wrong values:
    refused before any episode, naming both widths."""
    from pathlib import Path

    import pytest
    policies, _ = load_agents(Path(__file__).resolve().parents[1] / "models" / "mine-v1")
    env = EnvConfig.from_dict({"layout": "original", "uav_history_steps": [0, 5]})
    with pytest.raises(ValueError, match=r"policy\[uav\]: takes 34 observation values, this env .* observes 68: evaluate in the env"):
        run_episodes(policies, env, 2, [0])
