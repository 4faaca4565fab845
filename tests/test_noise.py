"""The counter-based normals: independent of the batch, standard normal, uncorrelated."""

from __future__ import annotations

import numpy as np
from scipy import stats

from nasfm.noise import normal_field


def _keys(n: int) -> np.ndarray:
    return (np.arange(n, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)) ^ np.uint64(12345)


def test_a_row_depends_on_its_own_key_and_counter_only():
    keys, counters = _keys(9), np.arange(9, dtype=np.int64) * 3 + 1
    batch = normal_field(keys, counters, 96, 20)
    assert batch.shape == (9, 96, 20, 3)
    for b in (0, 4, 8):
        alone = normal_field(keys[b : b + 1], counters[b : b + 1], 96, 20)
        np.testing.assert_array_equal(alone[0], batch[b])
    # the same key at another counter draws other numbers
    later = normal_field(keys, counters + 1, 96, 20)
    assert not np.any(later == batch)


def test_the_numbers_are_standard_normal_and_uncorrelated():
    field = normal_field(_keys(32), np.arange(32, dtype=np.int64), 96, 20)
    x = field.reshape(-1, 3)  # 61,440 draws of three numbers
    n = x.shape[0]
    assert np.all(np.abs(x.mean(axis=0)) < 5.0 / np.sqrt(n))
    assert np.all(np.abs(x.std(axis=0) - 1.0) < 5.0 * np.sqrt(0.5 / n))
    corr = np.corrcoef(x.T)[np.triu_indices(3, 1)]
    assert np.all(np.abs(corr) < 5.0 / np.sqrt(n))
    for d in range(3):  # the whole distribution, tails included
        assert stats.kstest(x[:, d], "norm").pvalue > 1e-4
    # neighbouring samples and knots are not correlated either
    lag = np.corrcoef(field[:, :, 1:, 0].ravel(), field[:, :, :-1, 0].ravel())[0, 1]
    assert abs(lag) < 5.0 / np.sqrt(field[:, :, 1:, 0].size)
