"""The PPO clipped losses on hand-made batches."""
import math

import pytest
import torch

from learner.ppo import clipped_surrogate_loss, clipped_value_loss

torch.set_num_threads(1)


def test_clipped_surrogate_by_hand():
    ratio = torch.tensor([1.5, 0.5, 1.1, 0.7])
    adv = torch.tensor([1.0, 1.0, -2.0, -1.0])
    logp = ratio.log().requires_grad_(True)
    old = torch.zeros(4)
    loss = clipped_surrogate_loss(logp, old, adv, 0.2)
    # unclipped r*A: 1.5, 0.5, -2.2, -0.7; clipped: 1.2*1, 0.8*1, 1.1*-2, 0.8*-1
    # min: 1.2, 0.5, -2.2, -0.8 -> mean -0.325 -> loss 0.325
    assert loss.item() == pytest.approx(0.325, abs=1e-6)
    loss.backward()
    # d loss / d logp_i = -r_i A_i / 4 where the unclipped term is the min, else 0
    want = [0.0, -0.5 / 4, 2.2 / 4, 0.0]
    assert logp.grad.tolist() == pytest.approx(want, abs=1e-6)


def test_clipped_surrogate_equals_plain_when_ratio_one():
    adv = torch.tensor([0.3, -1.2])
    assert clipped_surrogate_loss(torch.zeros(2), torch.zeros(2), adv, 0.2).item() == pytest.approx(-(-0.9 / 2))


def test_clipped_value_loss_by_hand():
    v = torch.tensor([1.0, 2.0])
    old = torch.tensor([0.5, 2.5])
    ret = torch.tensor([2.0, 2.0])
    # unclipped: 1, 0; clipped values 0.7, 2.3 -> 1.69, 0.09; max -> 1.69, 0.09
    assert clipped_value_loss(v, old, ret, 0.2).item() == pytest.approx((1.69 + 0.09) / 2)
    assert clipped_value_loss(v, old, ret, None).item() == pytest.approx(0.5)
    # two heads: mean over all entries = mean over heads
    v2 = torch.stack([v, v], 1)
    assert clipped_value_loss(v2, torch.stack([old, old], 1), torch.stack([ret, ret], 1), 0.2).item() == pytest.approx(0.89)
    assert math.isfinite(clipped_value_loss(v, v, ret, 0.2).item())


def test_clipped_surrogate_with_old_logp_and_large_advantages():
    """old_logp != 0 and |A| != 1, so ratio = exp(logp - old) and r * A (not r / A) matter."""
    old = torch.tensor([-1.0, -2.0, 0.5])
    ratio = torch.tensor([1.1, 0.6, 1.5])
    adv = torch.tensor([4.0, -3.0, 2.5])
    logp = old + ratio.log()
    loss = clipped_surrogate_loss(logp, old, adv, 0.2)
    # r*A: 4.4, -1.8, 3.75; clip(r)*A: 4.4, -2.4, 3.0; min: 4.4, -2.4, 3.0 -> mean 5/3
    assert loss.item() == pytest.approx(-(4.4 - 2.4 + 3.0) / 3, abs=1e-5)
