"""Quantile normalisation (docs/method.md section 3) and its checkpoint arrays."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from policy_server.normalization import QuantileNormalizer, Stats


def test_percentiles_map_to_minus_one_and_one_and_round_trip():
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(0, 0.01, (2000, 1)), rng.uniform(3, 5, (2000, 1))], 1)
    n = QuantileNormalizer.fit(x)
    y = n.normalize(x)
    assert np.allclose(np.percentile(y, 1, axis=0), -1.0, atol=1e-9)
    assert np.allclose(np.percentile(y, 99, axis=0), 1.0, atol=1e-9)
    assert np.allclose(n.denormalize(y), x, atol=1e-12)


def test_gripper_channel_uses_the_fixed_range_not_quantiles():
    g = np.zeros((100, 1))
    g[:3] = 1.0  # mostly open: the 1st/99th percentiles would both be 0
    n = QuantileNormalizer.fit(g, fixed={0: (0.0, 1.0)})
    assert n.normalize(np.array([[0.0], [1.0]])).ravel().tolist() == [-1.0, 1.0]


def test_constant_channel_gets_a_finite_tiny_range():
    n = QuantileNormalizer.fit(np.zeros((50, 2)) + [0.0, 2.0])
    assert np.all(n.hi > n.lo) and np.all(n.hi - n.lo < 1e-5)
    assert np.allclose(n.normalize(np.array([[0.0, 2.0]])), 0.0)


def test_torch_and_numpy_agree():
    n = QuantileNormalizer(np.array([-1.0, 0.0]), np.array([1.0, 4.0]))
    x = np.array([[0.5, 3.0], [-2.0, 1.0]])
    assert np.allclose(n.normalize(torch.as_tensor(x)).numpy(), n.normalize(x))


def test_bad_inputs_are_named():
    n = QuantileNormalizer(np.zeros(3), np.ones(3))
    with pytest.raises(ValueError, match="3 channels"):
        n.normalize(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="lo < hi"):
        QuantileNormalizer(np.ones(2), np.ones(2))
    with pytest.raises(ValueError, match="NaN"):
        QuantileNormalizer.fit(np.array([[np.nan]]))
    with pytest.raises(ValueError, match="lack 'action.hi'"):
        Stats.from_arrays({"action.lo": np.zeros(2), "theta.lo": np.zeros(1),
                           "theta.hi": np.ones(1)})


def test_stats_arrays_round_trip_exactly():
    rng = np.random.default_rng(3)
    s = Stats(QuantileNormalizer.fit(rng.normal(size=(20, 7))),
              QuantileNormalizer.fit(rng.normal(size=(20, 8))),
              rng.normal(size=(8, 6)), rng.normal(size=(8, 6)) + 10)
    back = Stats.from_arrays(s.to_arrays())
    for k, v in s.to_arrays().items():
        assert np.array_equal(back.to_arrays()[k], v)
