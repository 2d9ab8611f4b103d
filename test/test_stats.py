"""core.stats gives numpy's own numbers: median, row medians, percentiles."""

import numpy as np
import pytest

from watercraft_vision.core.stats import median
from watercraft_vision.core.stats import percentiles


def same(a, b):
    return (np.isnan(a) and np.isnan(b)) or (a == b and np.signbit(a) == np.signbit(b))


@pytest.mark.parametrize('seed', range(40))
def test_median_is_numpys_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 60))
    values = rng.normal(0, 10, n) * rng.choice([1e-3, 1.0, 1e6])
    if seed % 5 == 0:
        values = np.round(values)                    # ties and zeros
    assert same(median(values.copy()), float(np.median(values)))


def test_median_edge_cases():
    assert same(median(np.array([-0.0])), float(np.median(np.array([-0.0]))))
    assert same(median(np.array([-0.0, -0.0])), float(np.median(np.array([-0.0, -0.0]))))
    assert np.isnan(median(np.array([1.0, np.nan, 2.0])))
    assert np.isnan(median(np.array([])))


@pytest.mark.parametrize('seed', range(40))
def test_percentiles_are_numpys_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 500))
    values = (rng.normal(100, 40, n)).astype(np.float32)
    qs = (0.5, 99.5) if seed % 2 else tuple(rng.uniform(0, 100, 3)) + (0.0, 100.0)
    want = np.percentile(values, qs)
    got = percentiles(values.copy(), qs)
    assert all(same(float(g), float(w)) for g, w in zip(got, want)), (got, want)


def test_percentiles_of_a_sample_with_nan_are_nan():
    assert all(np.isnan(percentiles(np.array([1.0, np.nan, 3.0], np.float32), (1.0, 99.0))))
