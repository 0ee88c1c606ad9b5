"""Gated trunk and actor-critic heads."""
import math

import torch

from minesar.nn.networks import VALUE_HEADS, ActorCritic, GatedMLP
from minesar.sim.spec import ACTION_SPECS, OBS_DIM

torch.set_num_threads(1)


def test_gate_is_x_times_sigmoid_of_affine_x():
    torch.manual_seed(0)
    net = GatedMLP(5, hidden=8, layers=2)
    x = torch.randn(3, 5)
    gated = x * torch.sigmoid(x @ net.gate.weight.T + net.gate.bias)
    h = gated
    for layer in net.body:
        h = layer(h)
    assert torch.allclose(net(x), h)
    assert net(x).shape == (3, 8)
    assert sum(isinstance(m, torch.nn.Linear) for m in net.body) == 2


def test_paper_trunk_shape():
    ac = ActorCritic(OBS_DIM["uav"], ACTION_SPECS["uav"])
    linears = [m for m in ac.trunk.body if isinstance(m, torch.nn.Linear)]
    assert [l.out_features for l in linears] == [256, 256]
    assert ac.value_head.out_features == len(VALUE_HEADS) == 2


def test_continuous_act_and_evaluate_agree():
    torch.manual_seed(0)
    ac = ActorCritic(OBS_DIM["uav"], ACTION_SPECS["uav"])
    obs = torch.randn(6, OBS_DIM["uav"])
    a, logp, v = ac.act(obs)
    assert a.shape == (6, 4) and logp.shape == (6,) and v.shape == (6, 2)
    logp2, ent, v2 = ac.evaluate(obs, a)
    assert torch.allclose(logp, logp2) and torch.allclose(v, v2)
    # state-independent std (init 1): entropy = mean over dims of 0.5 log(2 pi e)
    assert torch.allclose(ent, torch.full((6,), 0.5 * math.log(2 * math.pi * math.e)))
    d = ac.dist(obs)
    assert torch.allclose(logp, d.log_prob(a).sum(-1))
    mode, _, _ = ac.act(obs, deterministic=True)
    assert torch.allclose(mode, d.mean)


def test_discrete_act_and_evaluate_agree():
    torch.manual_seed(0)
    ac = ActorCritic(OBS_DIM["ugv"], ACTION_SPECS["ugv"])
    obs = torch.randn(6, OBS_DIM["ugv"])
    a, logp, _ = ac.act(obs)
    assert a.dtype == torch.int64 and a.shape == (6,)
    logp2, ent, _ = ac.evaluate(obs, a)
    assert torch.allclose(logp, logp2)
    assert torch.all(ent <= math.log(8) + 1e-6) and torch.all(ent > 0.9 * math.log(8))  # near-uniform at init
    mode, _, _ = ac.act(obs, deterministic=True)
    assert torch.equal(mode, ac.dist(obs).logits.argmax(-1))


def test_from_kwargs_rebuilds_same_shapes():
    ac = ActorCritic(OBS_DIM["ugv"], ACTION_SPECS["ugv"], hidden=32, layers=3)
    ac2 = ActorCritic.from_kwargs(ac.net_kwargs)
    ac2.load_state_dict(ac.state_dict())
    assert ac2.net_kwargs == ac.net_kwargs
