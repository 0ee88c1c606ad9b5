"""GAE against a hand computation: terminated vs truncated vs segment end."""
import numpy as np
import pytest
import torch

from learner.gae import gae, gae_flat

torch.set_num_threads(1)

G, L = 0.9, 0.8


def test_gae_by_hand_terminated_truncated_segment_end():
    r = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    v = np.array([0.5, 0.6, 0.7, 0.8, 0.9])
    nv = np.array([0.6, 9.0, 0.8, 0.2, 1.0])    # nv[1] must be ignored (terminated)
    term = np.array([False, True, False, False, False])
    trunc = np.array([False, False, False, True, False])
    adv, ret = gae(r, v, nv, term, trunc, G, L)

    d0 = 1.0 + 0.9 * 0.6 - 0.5   # 1.04
    d1 = 2.0 + 0.0 - 0.6         # 1.4   terminated: no bootstrap
    d2 = 3.0 + 0.9 * 0.8 - 0.7   # 3.02
    d3 = 4.0 + 0.9 * 0.2 - 0.8   # 3.38  truncated: bootstraps through delta
    d4 = 5.0 + 0.9 * 1.0 - 0.9   # 5.0   segment end: bootstraps through delta only
    a4 = d4
    a3 = d3                      # truncated cuts the recursion
    a2 = d2 + 0.72 * a3          # 3.02 + 0.72 * 3.38 = 5.4536
    a1 = d1                      # terminated cuts the recursion
    a0 = d0 + 0.72 * a1          # 1.04 + 1.008 = 2.048
    want = np.array([a0, a1, a2, a3, a4])
    np.testing.assert_allclose(adv, [2.048, 1.4, 5.4536, 3.38, 5.0], rtol=1e-6)
    np.testing.assert_allclose(adv, want, rtol=1e-6)
    np.testing.assert_allclose(ret, want + v, rtol=1e-6)
    assert adv.dtype == np.float32 and adv.shape == (5,)


def test_gae_lambda_one_no_dones_is_discounted_return_minus_value():
    r = np.array([1.0, 1.0, 1.0])
    v = np.zeros(3)
    nv = np.array([0.0, 0.0, 10.0])
    f = np.zeros(3, bool)
    adv, _ = gae(r, v, nv, f, f, 0.5, 1.0)
    # A_0 = 1 + .5 + .25 + .125 * 10
    np.testing.assert_allclose(adv, [1 + 0.5 + 0.25 + 1.25, 1 + 0.5 + 2.5, 1 + 5.0])


def test_batched_rows_match_single_rows():
    rng = np.random.default_rng(0)
    shape = (6, 11)
    r, v, nv = rng.normal(size=shape), rng.normal(size=shape), rng.normal(size=shape)
    term, trunc = rng.random(shape) < 0.2, rng.random(shape) < 0.2
    adv, ret = gae(r, v, nv, term, trunc, 0.99, 0.95)
    for i in range(shape[0]):
        a, rt = gae(r[i], v[i], nv[i], term[i], trunc[i], 0.99, 0.95)
        np.testing.assert_allclose(adv[i], a, rtol=1e-6)
        np.testing.assert_allclose(ret[i], rt, rtol=1e-6)


def test_flat_segments_of_different_lengths_do_not_leak():
    rng = np.random.default_rng(1)
    lengths = [3, 7, 1, 5]
    n = sum(lengths)
    r, v, nv = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
    term, trunc = rng.random(n) < 0.2, rng.random(n) < 0.1
    adv, ret = gae_flat(r, v, nv, term, trunc, lengths, 0.99, 0.95)
    start = 0
    for k in lengths:
        s = slice(start, start + k)
        a, rt = gae(r[s], v[s], nv[s], term[s], trunc[s], 0.99, 0.95)
        np.testing.assert_allclose(adv[s], a, rtol=1e-6)
        np.testing.assert_allclose(ret[s], rt, rtol=1e-6)
        start += k
    with pytest.raises(ValueError, match="lengths"):
        gae_flat(r, v, nv, term, trunc, [1, 2], 0.99, 0.95)


def _reference(r, v, nv, term, trunc, gamma, lam):
    """Plain python, float64, one segment."""
    a, out = 0.0, [0.0] * len(r)
    for t in range(len(r) - 1, -1, -1):
        d = float(r[t]) + gamma * float(nv[t]) * (0.0 if term[t] else 1.0) - float(v[t])
        a = d + gamma * lam * (0.0 if (term[t] or trunc[t]) else 1.0) * a
        out[t] = a
    return np.array(out)


def test_gae_accepts_integer_flags_and_computes_in_float64():
    """0/1 integer flags mean what booleans mean (``~`` on an int array would not), and
    float32 inputs are accumulated in float64 (a float32 recursion drifts over long T)."""
    rng = np.random.default_rng(0)
    t = 400
    r = (rng.normal(size=t) * 1e3).astype(np.float32)
    v = (rng.normal(size=t) * 1e3).astype(np.float32)
    nv = (rng.normal(size=t) * 1e3).astype(np.float32)
    term = (rng.random(t) < 0.02).astype(np.int64)
    trunc = (rng.random(t) < 0.02).astype(np.int64)
    adv, ret = gae(r, v, nv, term, trunc, 0.999, 0.99)
    want = _reference(r, v, nv, term.astype(bool), trunc.astype(bool), 0.999, 0.99)
    assert adv.dtype == np.float32 and ret.dtype == np.float32
    assert np.array_equal(adv, want.astype(np.float32))
    assert np.array_equal(ret, (want + v.astype(np.float64)).astype(np.float32))


def test_gae_flat_keeps_each_segments_flags():
    rng = np.random.default_rng(1)
    lengths = [5, 3, 7]
    n = sum(lengths)
    r, v, nv = (rng.normal(size=n) for _ in range(3))
    term = np.zeros(n, bool)
    trunc = np.zeros(n, bool)
    term[2], trunc[9], trunc[11] = True, True, True
    adv, ret = gae_flat(r, v, nv, term, trunc, lengths, 0.9, 0.8)
    want, i = [], 0
    for n_i in lengths:
        want.append(_reference(r[i:i + n_i], v[i:i + n_i], nv[i:i + n_i], term[i:i + n_i], trunc[i:i + n_i],
                               0.9, 0.8))
        i += n_i
    assert np.allclose(adv, np.concatenate(want), atol=1e-5)
    assert np.allclose(ret, np.concatenate(want) + v, atol=1e-5)
    with pytest.raises(ValueError, match="lengths sum to 14, arrays have 15"):
        gae_flat(r, v, nv, term, trunc, [5, 3, 6], 0.9, 0.8)
