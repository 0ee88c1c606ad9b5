"""The numpy inference path (minesar.nn.fast) against the torch ActorCritic it mirrors."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from minesar.nn.fast import NumpyPolicyNet
from minesar.nn.networks import ActorCritic
from minesar.nn.normalizer import RunningMeanStd
from minesar.nn.policy import Policy, make_policy_state
from minesar.sim.spec import ACTION_SPECS, OBS_DIM

# numpy's BLAS and torch sum the same float32 products in different orders, and the orders move
# with library builds and thread counts (measured: up to 3.2e-5 on heads of magnitude ~40 here,
# numpy 2.4.6, torch 2.13). A wrong layer, bias or gate differs by O(0.1-1), far above this
ATOL = 1e-4


def _trained_like(agent: str, seed: int) -> ActorCritic:
    """A network with non-trivial weights (a fresh policy head is ~0 and hides errors)."""
    torch.manual_seed(seed)
    m = ActorCritic(OBS_DIM[agent], ACTION_SPECS[agent])
    with torch.no_grad():
        for p in m.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return m


@pytest.mark.parametrize("agent", ["uav", "ugv"])
@pytest.mark.parametrize("n", [1, 7, 64])
def test_numpy_head_and_logp_match_torch(agent: str, n: int) -> None:
    m = _trained_like(agent, 3)
    fast = NumpyPolicyNet({k: v.numpy() for k, v in m.state_dict().items()}, m.net_kwargs)
    x = np.random.default_rng(1).normal(0, 2, (n, OBS_DIM[agent])).astype(np.float32)
    xt = torch.from_numpy(x)
    with torch.no_grad():
        dist, _ = m(xt)
        ref_head = dist.mean if ACTION_SPECS[agent].is_continuous else dist.logits
        a, logp = fast.act(x, np.random.default_rng(0))
        ref_logp = m.log_prob(dist, torch.from_numpy(a)).numpy()
    head = fast.head(x)
    if ACTION_SPECS[agent].is_continuous:
        np.testing.assert_allclose(head, ref_head.numpy(), atol=ATOL, rtol=1e-5)
        assert a.dtype == np.float32 and a.shape == (n, 4)
    else:  # logits are defined up to a constant: compare log-softmax
        z = head - head.max(-1, keepdims=True)
        np.testing.assert_allclose(z - np.log(np.exp(z).sum(-1, keepdims=True)), ref_head.numpy(),
                                   atol=ATOL, rtol=1e-5)
        assert a.dtype == np.int64 and a.min() >= 0 and a.max() < 8
    np.testing.assert_allclose(logp, ref_logp, atol=ATOL, rtol=1e-5)
    # deterministic: the mode, as ActorCritic.act
    ad, _ = fast.act(x, np.random.default_rng(0), deterministic=True)
    with torch.no_grad():
        ref_a, _, _ = m.act(xt, deterministic=True)
    if ACTION_SPECS[agent].is_continuous:
        np.testing.assert_allclose(ad, ref_a.numpy(), atol=ATOL, rtol=1e-5)
    else:
        np.testing.assert_array_equal(ad, ref_a.numpy())


@pytest.mark.parametrize("agent", ["uav", "ugv"])
def test_numpy_samples_follow_the_torch_distribution(agent: str) -> None:
    """Same distribution, not the same stream: sample moments agree with the torch model's."""
    m = _trained_like(agent, 5)
    fast = NumpyPolicyNet({k: v.numpy() for k, v in m.state_dict().items()}, m.net_kwargs)
    x = np.repeat(np.random.default_rng(2).normal(0, 1, (1, OBS_DIM[agent])).astype(np.float32), 20000, 0)
    a, _ = fast.act(x, np.random.default_rng(3))
    with torch.no_grad():
        dist, _ = m(torch.from_numpy(x[:1]))
    if ACTION_SPECS[agent].is_continuous:
        np.testing.assert_allclose(a.mean(0), dist.mean[0].numpy(), atol=0.03)
        np.testing.assert_allclose(a.std(0), dist.stddev[0].numpy(), rtol=0.03)
    else:
        freq = np.bincount(a, minlength=8) / len(a)
        np.testing.assert_allclose(freq, dist.probs[0].numpy(), atol=0.015)


def test_policy_auto_backend_equals_torch_backend_deterministic() -> None:
    m = _trained_like("uav", 7)
    rms = RunningMeanStd(OBS_DIM["uav"])
    rms.update(np.random.default_rng(0).normal(3, 2, (100, OBS_DIM["uav"])))
    pol = Policy.from_state(make_policy_state("uav", m, rms), "uav")
    obs = np.random.default_rng(4).normal(3, 2, (8, OBS_DIM["uav"])).astype(np.float32)
    pol.backend = "numpy"
    a_np = pol.act(obs, deterministic=True)
    pol.backend = "torch"
    a_t = pol.act(obs, deterministic=True)
    np.testing.assert_allclose(a_np, a_t, atol=ATOL)
    # new weights reach the numpy path too (load_state rebuilds it)
    m2 = _trained_like("uav", 8)
    pol.load_state(make_policy_state("uav", m2, rms))
    pol.backend = "numpy"
    b_np = pol.act(obs, deterministic=True)
    pol.backend = "torch"
    np.testing.assert_allclose(b_np, pol.act(obs, deterministic=True), atol=ATOL)
    assert not np.allclose(a_np, b_np)
