"""Expectation-maximisation of the sky/shore/water mixture on the feature grid.

The anchor (water.md; Kristan et al. 2016, after Diplaros and Vlassis's spatially coherent
mixture): cell i has the feature vector y_i and its own prior pi_i over four parts, three
Gaussians N(mu_k, Sigma_k) (sky, shore, water) and a uniform outlier of density u:

    p(y_i) = sum_k pi_ik N(y_i; mu_k, Sigma_k) + pi_i4 u

E-step: the posteriors p_ik = pi_ik N_ik / p(y_i).
Markov random field, approximated: the posteriors and the priors are smoothed with a small
Gaussian kernel G and multiplied, pi_i <- normalise((G * p)_i (G * pi)_i), and the
M-step uses the smoothed posteriors q_i = normalise((G * p)_i).
M-step: the weighted mean and covariance of each Gaussian, then the mean's row pulled
toward the hyperprior row m0_k with weight kappa (in cells):
mu_k,row <- (n_k mu_k,row + kappa m0_k) / (n_k + kappa), n_k = sum_i q_ik.

A structural prior (the horizon: no water above it, no sky below it) multiplies the priors
at every iteration; it is a fixed factor per cell, 1 where it says nothing.
"""

from dataclasses import dataclass

import cv2
import numpy as np

SKY, SHORE, WATER, OUTLIER = 0, 1, 2, 3
PARTS = 4
COVARIANCE_FLOOR = 1e-4    # variance floor per feature (features scaled to about [0, 1])
PRIOR_FLOOR = 1e-4


@dataclass
class MixtureState:
    """What one frame hands the next (the warm start) and what the result reads.

    Attributes
    ----------
    priors : (rows, cols, 4) float32 ndarray
        Per-cell priors of sky, shore, water, outlier.
    posteriors : (rows, cols, 4) float32 ndarray
        Posteriors of the last E-step.
    means : (3, D) float ndarray
    covariances : (3, D, D) float ndarray
    names : tuple of str
        Feature names (a warm start needs the same features).
    iterations : int
        EM iterations run on this frame.
    log_likelihood : float
        Mean log p(y_i) of the cells at the last E-step (to compare restarts).
    """

    priors: np.ndarray
    posteriors: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    names: tuple
    iterations: int = 0
    log_likelihood: float = float('-inf')


def normalise(parts):
    """Divide by the sum over the last axis (the parts are kept positive by floors)."""
    return parts / np.maximum(parts.sum(axis=-1, keepdims=True), 1e-30)


def normalise_planes(planes):
    """Divide (K, ...) planes by their sum over the parts (the first axis).

    A sum over a leading axis is an addition of whole planes, far cheaper in numpy than a
    sum along a short last axis: EM keeps its fields as planes for that reason.
    """
    return planes / np.maximum(planes.sum(axis=0), 1e-30)


def smooth_planes(planes, sigma):
    """Gaussian smoothing of every (rows, cols) plane of a (K, rows, cols) field."""
    if sigma <= 0:
        return planes
    out = np.empty_like(planes)
    for k in range(planes.shape[0]):
        cv2.GaussianBlur(planes[k], (0, 0), sigma, dst=out[k],
                         borderType=cv2.BORDER_REPLICATE)
    return out


def smooth(field, sigma):
    """Gaussian smoothing of each part of a (rows, cols, K) field (edges replicated)."""
    if sigma <= 0:
        return field
    planes = np.ascontiguousarray(np.moveaxis(field, -1, 0))
    return np.moveaxis(smooth_planes(planes, sigma), 0, -1)


def band_priors(grid_shape, boundaries, sharpness_cells=1.5, outlier=0.05):
    """Priors from horizontal (or tilted) bands: sky above, shore between, water below.

    Parameters
    ----------
    grid_shape : (int, int)
        (rows, cols).
    boundaries : (2, cols) float ndarray
        Per column, the sky/shore and shore/water boundary rows, in cells.
    sharpness_cells : float
        Width of the logistic step between two bands, cells.
    outlier : float
        Constant prior of the outlier part.
    """
    rows, cols = grid_shape
    r = np.arange(rows, dtype=np.float32)[:, None] + 0.5

    def step(b):
        return 1.0 / (1.0 + np.exp(-(r - b[None, :]) / sharpness_cells))

    below_1, below_2 = step(boundaries[0]), step(boundaries[1])
    sky = 1.0 - below_1
    water = below_2
    shore = np.clip(below_1 - below_2, 0.0, 1.0)
    parts = np.stack([sky, shore, water], axis=-1) * (1.0 - outlier)
    parts = np.concatenate([parts, np.full((rows, cols, 1), outlier)], axis=-1)
    return normalise(np.maximum(parts, PRIOR_FLOOR)).astype(np.float32)


def log_densities(values_t, means, covariances):
    """(K, N) log densities of N cells, given as (D, N) columns, under K Gaussians.

    log N(x; mu, Sigma) = -(|L^-1 (x - mu)|^2 + log det Sigma + D log 2 pi) / 2 with
    Sigma = L L^T; the K whitenings are one (K D, D) x (D, N) product.
    """
    d, n = values_t.shape
    k = len(means)
    chol = np.linalg.cholesky(covariances)
    whiten = np.linalg.inv(chol)                                  # (K, D, D): L^-1
    z = whiten.reshape(k * d, d) @ values_t
    z -= (whiten @ means[:, :, None]).reshape(-1, 1)
    z *= z
    maha = z.reshape(k, d, n).sum(axis=1)
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    return -0.5 * (maha + (log_det + d * np.log(2.0 * np.pi))[:, None])


def log_gaussians(values, means, covariances):
    """(N, K) log densities of every cell under each Gaussian (``log_densities``)."""
    return log_densities(np.ascontiguousarray(values.T), means, covariances).T


def outer_products(values):
    """(N, D * D) products x x^T of every cell (fixed during a fit: computed once)."""
    n, d = values.shape
    return (values[:, :, None] * values[:, None, :]).reshape(n, d * d)


def weighted_moments(values, weights, outer=None):
    """Means (K, D) and covariances (K, D, D) of the cells under (N, K) weights.

    ``outer``: ``outer_products(values)``, when the caller keeps it across iterations
    (the covariance is then E[x x^T] - mu mu^T, one product for all parts).
    """
    return part_moments(values, np.ascontiguousarray(weights.T), outer)


def part_moments(values, weights_t, outer=None):
    """``weighted_moments`` with the weights as (K, N) planes."""
    d = values.shape[1]
    counts = np.maximum(weights_t.sum(axis=1), 1e-6)
    means = (weights_t @ values) / counts[:, None]
    if outer is None:
        covs = np.empty((weights_t.shape[0], d, d))
        for k in range(weights_t.shape[0]):
            x = values - means[k]
            covs[k] = (x * weights_t[k][:, None]).T @ x / counts[k]
    else:
        second = (weights_t @ outer).reshape(-1, d, d) / counts[:, None, None]
        covs = second - means[:, :, None] * means[:, None, :]
    return means, covs + COVARIANCE_FLOOR * np.eye(d)[None]


def pull_rows(means, counts, hyper_rows, strength):
    """The M-step's hyperprior on the rows of the means (feature 0 is the row)."""
    means = means.copy()
    means[:, 0] = (counts * means[:, 0] + strength * hyper_rows) / (counts + strength)
    return means


def model_values(features, params):
    """The (N, D) feature matrix the Gaussians see (without row and column if so chosen)."""
    values = features.values.astype(np.float64)
    return values if params.position_features else values[:, 2:]


def fit(features, priors, params, structure=None, iterations=None, start=None):
    """Run EM on one frame's grid.

    Parameters
    ----------
    features : GridFeatures
    priors : (rows, cols, 4) float32 ndarray
        Starting priors.
    params : WaterParams
    structure : (rows, cols, 4) float32 ndarray, optional
        Fixed multiplicative prior (the horizon's), 1 where it says nothing.
    iterations : int, optional
        Default ``params.iterations``.
    start : (means, covariances), optional
        Starting components (a warm start); default the band statistics of ``priors``.

    Returns
    -------
    MixtureState
    """
    rows, cols = features.grid_shape
    values = model_values(features, params)
    values_t = np.ascontiguousarray(values.T)
    outer = outer_products(values)
    n_cells = rows * cols
    # Fields as (part, row, col) planes (``normalise_planes``).
    prior_planes = np.ascontiguousarray(np.moveaxis(priors, -1, 0), dtype=np.float32)
    structure_planes = None
    if structure is not None:
        structure_planes = np.ascontiguousarray(np.moveaxis(structure, -1, 0))
        prior_planes = normalise_planes(prior_planes * structure_planes)
    if start is None:
        means, covs = part_moments(values, prior_planes[:3].reshape(3, n_cells), outer)
    else:
        means, covs = start
    hyper_rows = np.asarray(params.hyperprior_rows, float) * params.position_weight
    strength = params.hyperprior_strength * n_cells
    conditional = params.position_conditional and params.position_features
    log_like = np.full((PARTS, n_cells), np.log(params.outlier_density))
    posteriors = prior_planes
    iterations = iterations or params.iterations
    done = 0
    evidence = top = None
    for done in range(1, iterations + 1):
        log_like[:3] = log_densities(values_t, means, covs)
        if conditional:
            log_like[:3] -= log_densities(values_t[:2], means[:, :2], covs[:, :2, :2])
        top = log_like.max(axis=0)
        joint = np.exp(log_like - top)
        joint *= prior_planes.reshape(PARTS, n_cells)
        evidence = joint.sum(axis=0)
        new_post = (joint / np.maximum(evidence, 1e-30)).astype(np.float32)
        new_post = new_post.reshape(PARTS, rows, cols)
        smoothed_post = normalise_planes(smooth_planes(new_post, params.smoothing_cells))
        prior_planes = normalise_planes(
            smoothed_post * normalise_planes(smooth_planes(prior_planes,
                                                           params.smoothing_cells)))
        if structure_planes is not None:
            prior_planes = normalise_planes(prior_planes * structure_planes)
        prior_planes = normalise_planes(np.maximum(prior_planes, PRIOR_FLOOR)
                                        ).astype(np.float32)
        weights_t = smoothed_post[:3].reshape(3, n_cells)
        means, covs = part_moments(values, weights_t, outer)
        if params.position_features:
            means = pull_rows(means, weights_t.sum(axis=1), hyper_rows, strength)
        change = float(np.abs(new_post - posteriors).mean())
        posteriors = new_post
        if change < params.tolerance:
            break
    log_evidence = float(np.mean(np.log(evidence + 1e-300) + top))
    return MixtureState(np.moveaxis(prior_planes, 0, -1), np.moveaxis(posteriors, 0, -1),
                        means, covs, features.names, done, log_evidence)


def bhattacharyya(mean_a, cov_a, mean_b, cov_b):
    """Bhattacharyya distance between two Gaussians (0 for identical ones)."""
    cov = 0.5 * (cov_a + cov_b)
    diff = mean_a - mean_b
    term = 0.125 * diff @ np.linalg.solve(cov, diff)
    _, logdet = np.linalg.slogdet(cov)
    _, logdet_a = np.linalg.slogdet(cov_a)
    _, logdet_b = np.linalg.slogdet(cov_b)
    return float(term + 0.5 * (logdet - 0.5 * (logdet_a + logdet_b)))


def shore_is_water(state, params):
    """Whether the fitted shore is the water's own far part (no shore in view).

    On the open sea the shore part has nothing of its own to take and settles on the far
    water under the horizon; its appearance (the features other than position) is then
    the water's.  Measured by the Bhattacharyya distance of the two parts' appearance.
    """
    start = 2 if params.position_features else 0
    index = np.arange(start, state.means.shape[1])
    a = state.means[SHORE, index], state.covariances[SHORE][np.ix_(index, index)]
    b = state.means[WATER, index], state.covariances[WATER][np.ix_(index, index)]
    return bhattacharyya(*a, *b) < params.merge_distance
