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
import functools
import math

import cv2
import numpy as np

SKY, SHORE, WATER, OUTLIER = 0, 1, 2, 3
PARTS = 4
COVARIANCE_FLOOR = 1e-4    # variance floor per feature (features scaled to about [0, 1])
PRIOR_FLOOR = 1e-4
LOG_SHARE_FLOOR = -60.0     # e^-60 times the smallest prior stays a normal float32
LOG_2PI = np.log(2.0 * np.pi)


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
    """Divide by the sum over the last axis (the parts are kept positive by floors).

    The sum is a product with ones: numpy's own sum along a short last axis is many times
    slower.
    """
    total = parts @ np.ones(parts.shape[-1], parts.dtype)
    return parts / np.maximum(total, 1e-30)[..., None]


def normalise_planes(planes, out=None):
    """Divide (K, ...) planes by their sum over the parts (the first axis).

    A sum over a leading axis is an addition of whole planes, far cheaper in numpy than a
    sum along a short last axis: EM keeps its fields as planes for that reason.  ``out``:
    where to write (``planes`` itself for in place).
    """
    return np.divide(planes, np.maximum(planes.sum(axis=0), 1e-30), out=out)


def smooth_fields(fields, sigma):
    """Gaussian smoothing of every (rows, cols) plane of several (K, rows, cols) fields of
    one size (replicated borders), in one blur.

    The planes are blurred as one tall image, each padded above and below with copies of
    its first and last rows (more than the kernel's radius): every plane then sees its own
    replicated border, exactly as if blurred alone, but OpenCV is called once instead of
    once a plane (its per-call cost is most of the work on a 64 x 48 grid).
    """
    if sigma <= 0:
        return list(fields)
    counts = [len(f) for f in fields]
    _, rows, cols = fields[0].shape
    # OpenCV's kernel for float images spans cvRound(8 sigma + 1) | 1 rows.
    pad = int(math.ceil(4.0 * sigma)) + 1
    tall = np.empty((sum(counts), rows + 2 * pad, cols), fields[0].dtype)
    start = 0
    for field, count in zip(fields, counts):
        tall[start:start + count, pad:pad + rows] = field
        tall[start:start + count, :pad] = field[:, :1]
        tall[start:start + count, pad + rows:] = field[:, -1:]
        start += count
    blurred = cv2.GaussianBlur(tall.reshape(-1, cols), (0, 0), sigma,
                               borderType=cv2.BORDER_REPLICATE)
    blurred = blurred.reshape(tall.shape)[:, pad:pad + rows]
    # Views into the one blurred image: callers read them or copy what they reshape.
    out = []
    start = 0
    for count in counts:
        out.append(blurred[start:start + count])
        start += count
    return out


def band_priors(grid_shape, boundaries, sharpness_cells=1.5, outlier=0.05):
    """Priors from horizontal (or tilted) bands: sky above, shore between, water below.

    Parameters
    ----------
    grid_shape : (int, int)
        (rows, cols).
    boundaries : (2, cols) float64 ndarray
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
    # Written into one array and floored in place (stacking, then appending the outlier,
    # would copy it twice).  Each band is scaled by 1 - outlier on its own contiguous
    # plane as it is written (the same products as scaling the interleaved parts in
    # place afterwards, for a fraction of the cost of that strided update).
    keep = 1.0 - outlier
    parts = np.empty((rows, cols, PARTS))
    np.multiply(np.subtract(1.0, below_1), keep, out=parts[:, :, SKY])
    np.multiply(np.clip(below_1 - below_2, 0.0, 1.0), keep, out=parts[:, :, SHORE])
    np.multiply(below_2, keep, out=parts[:, :, WATER])
    parts[:, :, OUTLIER] = outlier
    np.maximum(parts, PRIOR_FLOOR, out=parts)
    return normalise(parts).astype(np.float32)


def log_densities(values_t, means, covariances):
    """(K, N) log densities of N cells, given as (D, N) columns, under K Gaussians.

    Computed in the dtype of ``values_t`` (float32 for the full-resolution pixels).

    log N(x; mu, Sigma) = -(|L^-1 (x - mu)|^2 + log det Sigma + D log 2 pi) / 2 with
    Sigma = L L^T; the K whitenings are one (K D, D) x (D, N) product.
    """
    d, n = values_t.shape
    k = len(means)
    chol = np.linalg.cholesky(covariances)
    whiten = np.linalg.inv(chol)                                  # (K, D, D): L^-1
    offset = (whiten @ means[:, :, None]).reshape(-1, 1)
    z = whiten.reshape(k * d, d).astype(values_t.dtype) @ values_t
    z -= offset.astype(values_t.dtype)
    z *= z
    maha = z.reshape(k, d, n).sum(axis=1)
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    maha += (log_det + d * np.log(2.0 * np.pi)).astype(values_t.dtype)[:, None]
    maha *= -0.5
    return maha


@functools.lru_cache(maxsize=8)
def _pairs(d):
    """Row and column of the upper triangle (d <= e) and each pair's place in that list."""
    rows, cols = np.triu_indices(d)
    position = np.full((d, d), -1)
    position[rows, cols] = np.arange(len(rows))
    return rows, cols, position


def quadratic_table(values):
    """(P, N) table of every cell's products x_d x_e (d <= e), features x_d and a 1.

    Fixed during a fit, so computed once: the M-step's sums (counts, first and second
    moments of every part) are then one (K, N) x (N, P) product, and the E-step's log
    densities one (K, P) x (P, N) product (``table_log_densities``).
    """
    n, d = values.shape
    rows, cols, _ = _pairs(d)
    # Gathered from contiguous feature rows (from the transposed view, twice as slow).
    columns = np.ascontiguousarray(values.T)
    # Written in place: stacking the parts would copy the whole table once more.
    table = np.empty((len(rows) + d + 1, n))
    np.multiply(columns[rows], columns[cols], out=table[:len(rows)])
    table[len(rows):-1] = columns
    table[-1] = 1.0
    return table


@functools.lru_cache(maxsize=8)
def _second_moment_layout(d):
    """For every entry (d, e) of a D x D matrix, its pair's place in the upper triangle
    (``_pairs``), flattened, and the variance floor as a matrix: the same every call."""
    rows, cols, position = _pairs(d)
    symmetric = position.copy()
    symmetric[cols, rows] = position[rows, cols]
    return symmetric.ravel(), COVARIANCE_FLOOR * np.eye(d)


def table_moments(table, weights_t, d):
    """Means (K, D) and covariances (K, D, D) of the cells under (K, N) weights.

    From the sums S = W T^T over the ``quadratic_table`` T: the count, the weighted means
    and Sigma = E[x x^T] - mu mu^T, plus the variance floor.
    """
    sums = weights_t @ table.T
    q = d * (d + 1) // 2
    counts = np.maximum(sums[:, -1], 1e-6)
    means = sums[:, q:q + d] / counts[:, None]
    entries, floor = _second_moment_layout(d)
    # Both triangles in one gather from the pairs' moments.
    second = (sums[:, :q] / counts[:, None])[:, entries].reshape(len(sums), d, d)
    covs = second - means[:, :, None] * means[:, None, :]
    covs += floor
    return means, covs


@functools.lru_cache(maxsize=16)
def _coefficient_layout(d, dims):
    """Where the terms of the densities of features ``dims`` (a tuple, None: all ``d``) go
    among the coefficients of a ``quadratic_table``: the same at every iteration and
    frame, so worked out once.

    Returns the features (array), the table rows of their products, the upper-triangle
    entries of the precision that fill them (as places in the flattened precision) and
    their weights (-1/2 on the diagonal, -1 off it: each product appears once), the table
    rows of the features and the table's length.
    """
    dims = np.arange(d) if dims is None else np.asarray(dims)
    rows, _, position = _pairs(d)
    pr, pc, _ = _pairs(len(dims))
    return (dims, position[dims[pr], dims[pc]], pr * len(dims) + pc,
            np.where(pr == pc, -0.5, -1.0), len(rows) + dims, len(rows) + d + 1)


def density_coefficients(d, means, covariances, dims=None):
    """(K, P) coefficients of the log densities on the rows of a ``quadratic_table``.

    log N(x; mu, Sigma) = -(x^T P x - 2 mu^T P x + mu^T P mu + log det Sigma
    + D log 2 pi) / 2 with P = Sigma^-1 is linear in the table's columns; these are the
    weights.  ``dims``: the densities of those features only (the marginal), default all
    ``d``.
    """
    key = dims if dims is None or isinstance(dims, tuple) else \
        tuple(int(i) for i in np.atleast_1d(dims))
    dims, products, entries, weight, linear_rows, length = _coefficient_layout(d, key)
    m = len(dims)
    if key is None:
        # All features: the arrays as they are (a gather of every index would copy them).
        means, covariances = np.ascontiguousarray(means), np.ascontiguousarray(covariances)
    elif m and key == tuple(range(key[0], key[0] + m)):
        # A run of features (the position, (0, 1)): the same numbers, contiguous, as the
        # gather below makes them, sliced for a third of its cost.
        run = slice(key[0], key[0] + m)
        means = np.ascontiguousarray(means[:, run])
        covariances = np.ascontiguousarray(covariances[:, run, run])
    else:
        means = means[:, dims]
        covariances = covariances[:, dims[:, None], dims[None, :]]
    precision = np.linalg.inv(covariances)
    _, log_det = np.linalg.slogdet(covariances)
    coef = np.zeros((len(means), length))
    coef[:, products] = precision.reshape(len(means), -1)[:, entries] * weight
    linear = (precision @ means[:, :, None])[:, :, 0]
    coef[:, linear_rows] = linear
    coef[:, -1] = -0.5 * ((linear * means).sum(axis=1) + log_det + m * LOG_2PI)
    return coef


def table_log_densities(table, d, means, covariances, dims=None, given=None, out=None):
    """(K, N) log densities of the cells of a ``quadratic_table`` under K Gaussians.

    ``dims``: the densities of those features only (the marginal), default all ``d``.
    ``given``: the densities conditional on these features, log p(x) - log p(x_given),
    in one product (both are linear in the table, so their coefficients subtract).
    ``out``: a C-contiguous (K, N) float64 array the product is written to (the same
    product, without a copy of it into the caller's array).
    """
    coef = density_coefficients(d, means, covariances, dims)
    if given is not None:
        coef -= density_coefficients(d, means, covariances, given)
    return np.matmul(coef, table, out=out)


def weighted_moments(values, weights, table=None):
    """Means (K, D) and covariances (K, D, D) of the cells under (N, K) weights.

    ``table``: the cells' ``quadratic_table``, when the caller has it already.
    """
    if table is None:
        table = quadratic_table(values)
    return table_moments(table, np.ascontiguousarray(weights.T), values.shape[1])


def pull_rows(means, counts, hyper_rows, strength):
    """The M-step's hyperprior on the rows of the means (feature 0 is the row)."""
    means = means.copy()
    means[:, 0] = (counts * means[:, 0] + strength * hyper_rows) / (counts + strength)
    return means


def model_values(features, params):
    """The (N, D) feature matrix the Gaussians see (without row and column if so chosen)."""
    values = features.values.astype(np.float64)
    return values if params.position_features else values[:, 2:]


def model_dims(features, params):
    """How many features ``model_values`` has (without converting them)."""
    return features.values.shape[1] - (0 if params.position_features else 2)


def model_table(features, params):
    """The ``quadratic_table`` of ``model_values``, computed once per frame (kept on it)."""
    key = bool(params.position_features)
    cached = features.tables.get(key)
    if cached is None:
        cached = features.tables[key] = quadratic_table(model_values(features, params))
    return cached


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
    d = model_dims(features, params)
    table = model_table(features, params)
    n_cells = rows * cols
    # Fields as (part, row, col) planes (``normalise_planes``).
    prior_planes = np.ascontiguousarray(np.moveaxis(priors, -1, 0), dtype=np.float32)
    structure_planes = None
    if structure is not None:
        structure_planes = np.ascontiguousarray(np.moveaxis(structure, -1, 0))
        prior_planes = normalise_planes(prior_planes * structure_planes)
    if start is None:
        means, covs = table_moments(table, prior_planes[:3].reshape(3, n_cells), d)
    else:
        means, covs = start
    hyper_rows = np.asarray(params.hyperprior_rows, float) * params.position_weight
    strength = params.hyperprior_strength * n_cells
    conditional = params.position_conditional and params.position_features
    log_like = np.full((PARTS, n_cells), np.log(params.outlier_density))
    shares = np.empty_like(log_like)
    posteriors = prior_planes
    iterations = iterations or params.iterations
    done = 0
    evidence = top = None
    for done in range(1, iterations + 1):
        table_log_densities(table, d, means, covs, given=(0, 1) if conditional else None,
                            out=log_like[:3])
        top = log_like.max(axis=0)
        # Parts more than e^-60 below the best are left at that share: it changes no
        # posterior that float32 can tell apart, and keeps denormal numbers (each costing
        # a hundred times a normal operation) out of the products and blurs after it.
        # (In place in one buffer: the same numbers without a temporary per step.)
        joint = np.subtract(log_like, top, out=shares)
        np.maximum(joint, LOG_SHARE_FLOOR, out=joint)
        np.exp(joint, out=joint)
        joint *= prior_planes.reshape(PARTS, n_cells)
        evidence = joint.sum(axis=0)
        new_post = np.divide(joint, np.maximum(evidence, 1e-30), out=joint).astype(np.float32)
        new_post = new_post.reshape(PARTS, rows, cols)
        # A normalised kernel with replicated edges keeps every cell's parts summing to one,
        # and a per-cell factor cancels in the normalisation after a product: so only the
        # product (with the structural prior) is normalised, then the floor applied.
        smoothed_post, smoothed_prior = smooth_fields((new_post, prior_planes),
                                                      params.smoothing_cells)
        # A fresh product, so normalised and floored in place.
        prior_planes = smoothed_post * smoothed_prior
        if structure_planes is not None:
            prior_planes *= structure_planes
        normalise_planes(prior_planes, out=prior_planes)
        np.maximum(prior_planes, PRIOR_FLOOR, out=prior_planes)
        normalise_planes(prior_planes, out=prior_planes)
        weights_t = smoothed_post[:3].reshape(3, n_cells)
        means, covs = table_moments(table, weights_t, d)
        if params.position_features:
            means = pull_rows(means, weights_t.sum(axis=1), hyper_rows, strength)
        difference = np.subtract(new_post, posteriors)
        change = float(np.abs(difference, out=difference).mean())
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
