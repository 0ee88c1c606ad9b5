"""The fast PPO2-ICM update (fused ICM encoder pass, each distinct observation encoded once,
fused Adam) against the reference computation: the same numbers to float tolerance."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from learner.config import default_config
from learner.ppo import AgentTrainer
from minesar.collector import Collector
from minesar.nn.icm import ICM, successor_index
from minesar.sim.spec import ACTION_SPECS, OBS_DIM

torch.set_num_threads(1)


def test_successor_index_rebuilds_next_obs() -> None:
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(10, 3, generator=g)
    next_obs = torch.cat([obs[1:], torch.randn(1, 3, generator=g)])
    next_obs[4] = torch.randn(3, generator=g)  # an episode end: s'_4 is not s_5
    extra, idx = successor_index(obs, next_obs)
    assert extra.tolist() == [4, 9]
    assert torch.equal(torch.cat([obs, next_obs[extra]])[idx], next_obs)


@pytest.mark.parametrize("agent", ["uav", "ugv"])
def test_fused_icm_losses_and_reward_equal_unfused(agent: str) -> None:
    torch.manual_seed(1)
    spec = ACTION_SPECS[agent]
    icm = ICM(OBS_DIM[agent], spec)
    obs = torch.randn(64, OBS_DIM[agent])
    next_obs = torch.cat([obs[1:], torch.randn(1, OBS_DIM[agent])])
    next_obs[20] += 1.0
    acts = torch.randn(64, spec.dim) if spec.is_continuous else torch.randint(0, spec.dim, (64,))
    # reward: the formula written out, against the deduplicated fast path
    with torch.no_grad():
        phi, phi_n = icm.encoder(obs), icm.encoder(next_obs)
        phi_hat = icm.forward_model(torch.cat([phi, icm.action_input(acts)], -1))
        want = icm.strength * 0.5 * (phi_hat - phi_n).pow(2).sum(-1)
    extra, idx = successor_index(obs, next_obs)
    got = icm.intrinsic_reward(obs, next_obs[extra], acts, idx)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(icm.intrinsic_reward(obs, next_obs, acts), want, rtol=1e-5, atol=1e-6)
    # losses and their gradients: fused encoder pass vs one pass per input
    grads = {}
    for fused in (True, False):
        icm.zero_grad()
        total, fwd, inv = icm.losses(obs, next_obs, acts, fused=fused)
        total.backward()
        grads[fused] = (total.detach(), fwd.detach(), inv.detach(),
                        [p.grad.clone() for p in icm.parameters()])
    for a, b in zip(grads[True][:3], grads[False][:3]):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    for a, b in zip(grads[True][3], grads[False][3]):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


@pytest.fixture(scope="module")
def stage2_segments():
    cfg = default_config()
    trainers = {a: AgentTrainer(a, cfg.agents[a], cfg) for a in ("uav", "ugv")}
    col = Collector("original", num_envs=4, stage=2, seed=0)
    col.set_weights({a: t.policy_state(stage=2) for a, t in trainers.items()}, version=0, stage=2)
    segs, _ = col.collect(128)  # 512 steps per agent, with episode ends (crashes of fresh policies)
    return cfg, segs


@pytest.mark.parametrize("agent", ["uav", "ugv"])
def test_fast_update_equals_reference_update(stage2_segments, agent: str) -> None:
    import dataclasses
    cfg, segs = stage2_segments
    ac = dataclasses.replace(cfg.agents[agent], batch_size=128, num_epoch=2)
    mine = [s for s in segs if s.agent == agent]
    assert sum(s.terminated.any() or s.truncated.any() for s in mine) >= 1  # the dedup has ends to handle
    fast, ref = AgentTrainer(agent, ac, cfg, fast=True), AgentTrainer(agent, ac, cfg, fast=False)
    sf, sr = fast.update(mine, 0), ref.update(mine, 0)
    for k in ("policy_loss", "value_loss", "entropy", "icm_forward_loss", "icm_inverse_loss",
              "intrinsic_reward_mean"):
        assert sf[k] == pytest.approx(sr[k], rel=1e-4, abs=1e-6), k
    for (name, pf), pr in zip(fast.model.named_parameters(), ref.model.parameters()):
        torch.testing.assert_close(pf, pr, rtol=1e-4, atol=1e-5, msg=name)
    for pf, pr in zip(fast.icm.parameters(), ref.icm.parameters()):
        torch.testing.assert_close(pf, pr, rtol=1e-4, atol=1e-5)
