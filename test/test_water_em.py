"""The EM's products over the cells' quadratic table against the textbook formulas, and its
one-call blur against OpenCV's blur of each plane."""

import cv2
import numpy as np
import pytest

from watercraft_vision.core.water.em import quadratic_table
from watercraft_vision.core.water.em import smooth_fields
from watercraft_vision.core.water.em import table_log_densities
from watercraft_vision.core.water.em import table_moments


def random_gaussians(rng, k, d):
    means = rng.uniform(0, 1, (k, d))
    a = rng.normal(0, 0.2, (k, d, d))
    return means, a @ a.transpose(0, 2, 1) + 0.01 * np.eye(d)[None]


def textbook_log_density(x, mean, cov):
    diff = x - mean
    maha = np.einsum('nd,de,ne->n', diff, np.linalg.inv(cov), diff)
    return -0.5 * (maha + np.log(np.linalg.det(cov)) + len(mean) * np.log(2 * np.pi))


def test_log_densities_from_the_table_are_the_gaussians_and_their_marginals():
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 1, (500, 6))
    means, covs = random_gaussians(rng, 3, 6)
    table = quadratic_table(x)
    got = table_log_densities(table, 6, means, covs)
    for k in range(3):
        np.testing.assert_allclose(got[k], textbook_log_density(x, means[k], covs[k]),
                                   rtol=1e-9, atol=1e-8)
    dims = [0, 1]
    marginal = table_log_densities(table, 6, means, covs, dims)
    for k in range(3):
        np.testing.assert_allclose(
            marginal[k], textbook_log_density(x[:, dims], means[k, dims],
                                              covs[k][np.ix_(dims, dims)]),
            rtol=1e-9, atol=1e-8)
    conditional = table_log_densities(table, 6, means, covs, given=dims)
    for k in range(3):
        np.testing.assert_allclose(
            conditional[k], textbook_log_density(x, means[k], covs[k]) - textbook_log_density(
                x[:, dims], means[k, dims], covs[k][np.ix_(dims, dims)]),
            rtol=1e-9, atol=1e-8)


def test_moments_from_the_table_are_the_weighted_mean_and_covariance():
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 1, (400, 5))
    weights = rng.uniform(0, 1, (2, 400))
    means, covs = table_moments(quadratic_table(x), weights, 5)
    for k in range(2):
        np.testing.assert_allclose(means[k], np.average(x, axis=0, weights=weights[k]))
        expected = np.cov(x.T, aweights=weights[k], bias=True) + 1e-4 * np.eye(5)
        np.testing.assert_allclose(covs[k], expected, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize('sigma', [0.6, 1.0, 1.7])
def test_fields_blurred_together_are_each_plane_blurred_alone(sigma):
    rng = np.random.default_rng(2)
    fields = (rng.uniform(0, 1, (4, 48, 64)).astype(np.float32),
              rng.uniform(0, 1, (4, 48, 64)).astype(np.float32))
    together = smooth_fields(fields, sigma)
    for field, got in zip(fields, together):
        for plane, plane_got in zip(field, got):
            alone = cv2.GaussianBlur(plane, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
            assert np.array_equal(plane_got, alone)
