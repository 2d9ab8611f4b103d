"""Otsu's threshold: one function for images and histograms, against the definition."""

import numpy as np
import pytest

from watercraft_vision.core.otsu import otsu_split
from watercraft_vision.core.otsu import otsu_split_rows
from watercraft_vision.core.otsu import threshold_otsu


def between_class_variance(hist, k):
    """sigma_B^2 of the split after bin k, straight from its definition."""
    h = np.asarray(hist, float)
    i = np.arange(h.size)
    w0, w1 = h[:k + 1].sum(), h[k + 1:].sum()
    if w0 == 0 or w1 == 0:
        return -1.0
    mu0 = (h[:k + 1] * i[:k + 1]).sum() / w0
    mu1 = (h[k + 1:] * i[k + 1:]).sum() / w1
    return w0 * w1 * (mu0 - mu1) ** 2


def test_threshold_splits_two_modes():
    values = np.concatenate([np.full(900, 10.0), np.full(100, 50.0)])
    t = threshold_otsu(values)
    assert 10.0 <= t < 50.0
    assert np.all(values[values > t] == 50.0)


@pytest.mark.parametrize('seed', range(5))
def test_split_maximises_the_between_class_variance(seed):
    rng = np.random.default_rng(seed)
    hist = rng.integers(0, 50, 32) * (rng.random(32) < 0.7)
    hist[[3, 20]] += 1                       # at least two occupied bins
    k = otsu_split(hist)
    scores = [between_class_variance(hist, j) for j in range(hist.size - 1)]
    assert scores[k] == pytest.approx(max(scores), rel=1e-9)
    assert otsu_split_rows(np.stack([hist, hist]))[0] == k


def test_image_and_histogram_in_give_one_threshold():
    rng = np.random.default_rng(1)
    values = np.concatenate([rng.normal(20, 3, 5000), rng.normal(60, 5, 500)])
    lo, hi = float(values.min()), float(values.max())
    counts, edges = np.histogram(values, bins=100, range=(lo, hi))
    from_image = threshold_otsu(values, 100)
    assert threshold_otsu(hist=counts, value_range=(lo, hi)) == pytest.approx(from_image)
    assert threshold_otsu(hist=(counts, edges)) == pytest.approx(from_image)
    # Without a range the bins are one unit wide from 0: the threshold is a bin edge.
    assert threshold_otsu(hist=counts) == otsu_split(counts) + 1
    assert 30.0 < from_image < 50.0
    # The range option places the histogram; values outside it are ignored.
    assert threshold_otsu(values, 100, value_range=(0.0, 100.0)) == pytest.approx(
        threshold_otsu(hist=np.histogram(values, 100, (0.0, 100.0))[0],
                       value_range=(0.0, 100.0)))


def test_no_threshold_without_two_occupied_bins():
    assert threshold_otsu(np.full(50, 3.0)) is None
    assert threshold_otsu(np.array([np.nan, np.inf])) is None
    assert threshold_otsu(hist=[0, 7, 0]) is None
    assert otsu_split([0, 0, 0]) is None
    assert list(otsu_split_rows(np.array([[0, 5, 0], [1, 0, 1]]))) == [-1, 0]


def test_bad_arguments_raise():
    with pytest.raises(ValueError):
        threshold_otsu()
    with pytest.raises(ValueError):
        threshold_otsu(np.arange(5.0), hist=[1, 2])
    with pytest.raises(ValueError):
        threshold_otsu(hist=([1, 2, 3], [0.0, 1.0]))
