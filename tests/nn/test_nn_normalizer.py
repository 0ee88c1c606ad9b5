"""RunningMeanStd: parallel merge equals one pass; clipping; plain-numpy state."""
import numpy as np

from minesar.nn.normalizer import RunningMeanStd


def test_merge_matches_full_batch():
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, size=(1000, 5))
    rms = RunningMeanStd(5)
    for chunk in np.array_split(data, [1, 7, 300, 301, 640]):
        rms.update(chunk)
    np.testing.assert_allclose(rms.mean, data.mean(0), rtol=1e-12)
    np.testing.assert_allclose(rms.var, data.var(0), rtol=1e-10)
    assert rms.count == 1000.0 and rms.mean.dtype == np.float64
    rms.update(np.zeros((0, 5)))
    assert rms.count == 1000.0


def test_normalize_clips_and_is_float32():
    rms = RunningMeanStd(2)
    rms.update(np.array([[0.0, 0.0], [2.0, 2.0]]))  # mean 1, var 1
    z = rms.normalize(np.array([[1.0, 100.0], [0.0, -100.0]]))
    assert z.dtype == np.float32
    np.testing.assert_allclose(z, [[0.0, 5.0], [-1.0, -5.0]], atol=1e-6)


def test_state_round_trip_is_plain_numpy():
    rms = RunningMeanStd(3)
    rms.update(np.random.default_rng(1).normal(size=(10, 3)))
    st = rms.state_dict()
    assert isinstance(st["mean"], np.ndarray) and isinstance(st["count"], float)
    other = RunningMeanStd.from_state(st)
    assert np.array_equal(other.mean, rms.mean) and np.array_equal(other.var, rms.var) and other.count == rms.count
    st["mean"][0] = 99.0  # a copy: changing it does not change the normaliser
    assert rms.mean[0] != 99.0
