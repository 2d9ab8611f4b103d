"""Otsu's threshold: the split of a histogram that maximises the between-class variance.

N. Otsu, "A threshold selection method from gray-level histograms", IEEE Trans. SMC 9(1),
1979.  For a histogram with bin probabilities p_i (bin index i as the value), the split
after bin k maximises

    sigma_B^2(k) = (mu_T omega(k) - mu(k))^2 / (omega(k) (1 - omega(k)))

with omega(k) = sum_{i<=k} p_i, mu(k) = sum_{i<=k} i p_i and mu_T = mu(B - 1); the
between-class variance is invariant to an affine change of the values, so bin indices serve
for any bin width.  ``threshold_otsu`` takes an image or a histogram, as scikit-image's
function of that name does; ``otsu_split`` and ``otsu_split_rows`` give the split index of
one histogram or of many at once (the scale-space sweeps).

The threshold is the upper edge of the last bin of the lower class: values strictly above it
are the upper class.
"""

from __future__ import annotations

from typing import Optional
from typing import Tuple
from typing import Union

import cv2
import numpy as np
from numpy.typing import ArrayLike

Histogram = Union[ArrayLike, Tuple[ArrayLike, ArrayLike]]


def otsu_split(hist: ArrayLike) -> Optional[int]:
    """Index of Otsu's split of a histogram.

    Parameters
    ----------
    hist : (B,) array_like
        Counts (any non-negative weights).

    Returns
    -------
    int or None
        k such that class 0 = bins 0..k maximises the between-class variance (the first
        maximum on ties); None when fewer than two bins are occupied.
    """
    h = np.asarray(hist, dtype=np.float64).ravel()
    total = h.sum()
    if total <= 0 or np.count_nonzero(h) < 2:
        return None
    p = h / total
    centres = np.arange(h.size, dtype=np.float64)
    omega = np.cumsum(p)[:-1]
    mu = np.cumsum(p * centres)[:-1]
    mu_t = mu[-1] + p[-1] * centres[-1]
    with np.errstate(divide='ignore', invalid='ignore'):
        between = (mu_t * omega - mu) ** 2 / (omega * (1.0 - omega))
    between[~np.isfinite(between)] = -1.0
    return int(np.argmax(between))


def otsu_split_rows(hist: np.ndarray) -> np.ndarray:
    """Otsu's split index of every row of a histogram array, in float32.

    Parameters
    ----------
    hist : (T, B) ndarray
        One histogram (non-negative counts) per row.

    Returns
    -------
    (T,) int ndarray
        As ``otsu_split`` per row, -1 where fewer than two bins are occupied.

    Notes
    -----
    The tile sweep passes all its tiles at all its scales at once (about a thousand rows):
    the cost is in the two cumulative sums, which run bin by bin over a transposed copy
    (``cumulative_columns``) and only up to the last bin any row occupies (beyond a row's
    last occupied bin its sums, and so its between-class variances, stop changing, and the
    first maximum never lies there).  The counts are exact in float32 (the tile sweep
    hands them over as float32 already); a row holds fewer than two occupied bins exactly
    when its largest count is its total.
    """
    if hist.shape[0] == 0 or hist.shape[1] < 2:
        return np.full(hist.shape[0], -1, np.intp)
    hf = hist.astype(np.float32, copy=False)
    total = hf.sum(axis=1, keepdims=True)
    centres = np.arange(hf.shape[1], dtype=np.float32)
    used = np.flatnonzero(hf.max(axis=0) > 0)
    width = min(int(used[-1]) if used.size else 0, hf.shape[1] - 2) + 1
    with np.errstate(divide='ignore', invalid='ignore'):
        p = hf / total
        # Each row's mean from the rows themselves: numpy's pairwise sum along a row.
        mu_t = (p * centres).sum(axis=1)
        omega, mu = cumulative_columns(p[:, :width], centres[:width])
        between = between_variance(mu_t, omega, mu)
    # The 0 / 0 of the bins outside a histogram's occupied ones (about half of all) are
    # NaN: OpenCV patches them in one pass, where a boolean mask and its scatter cost
    # about three times as much; the few infinities (an empty upper class) then go too.
    cv2.patchNaNs(between, -1.0)
    between[np.isinf(between)] = -1.0
    k = np.argmax(cv2.transpose(between), axis=1)
    k[(hf.max(axis=1) >= total[:, 0]) | (total[:, 0] <= 0)] = -1
    return k


def between_variance(mu_t: np.ndarray, omega: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """(mu_t omega - mu)^2 / (omega (1 - omega)), float32, in two buffers (overwrites mu).

    The same operations, operand for operand, as the formula written out, without its
    temporaries (the arrays are the size of all tiles' histograms).
    """
    num = np.multiply(mu_t, omega)
    np.subtract(num, mu, out=num)
    np.square(num, out=num)
    den = np.subtract(1.0, omega, out=mu)
    np.multiply(omega, den, out=den)
    return np.divide(num, den, out=num)


def cumulative_columns(p: np.ndarray,
                       centres: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Cumulative sums of p and of p * centres along each row, transposed.

    The values of ``np.cumsum(p, axis=1).T`` and ``np.cumsum(p * centres, axis=1).T`` (the
    same float32 sums, bin after bin), as (B, T) arrays: one vector addition over all rows
    per bin, where numpy's accumulate along rows does not vectorise across them and costs
    several times more on the tile sweep's (thousand, hundred) arrays.  Both sums of a bin
    lie side by side in one contiguous row of a (B, 2 T) buffer, so that each bin is one
    addition of contiguous vectors, on views made once.
    """
    rows, bins = p.shape
    acc = np.empty((bins, 2, rows), np.float32)
    acc[:, 0] = cv2.transpose(np.ascontiguousarray(p))
    np.multiply(acc[:, 0], centres[:, None], out=acc[:, 1])
    per_bin = list(acc.reshape(bins, 2 * rows))
    add = np.add
    for before, here in zip(per_bin, per_bin[1:]):
        add(before, here, here)
    return acc[:, 0], acc[:, 1]


def threshold_otsu(image: Optional[ArrayLike] = None, nbins: int = 256, *,
                   hist: Optional[Histogram] = None,
                   value_range: Optional[Tuple[float, float]] = None) -> Optional[float]:
    """Otsu's threshold of an image's values, or of a histogram.

    Parameters
    ----------
    image : array_like, optional
        Values of any shape (non-finite ones are ignored).  Either this or ``hist``.
    nbins : int
        Bins of the histogram taken of ``image`` (256).
    hist : (B,) array_like or ((B,), (B + 1,)) tuple, optional
        A histogram instead of an image: counts, with ``value_range`` giving the range its
        B equal bins cover (without it the bins are 0 .. B, one unit wide), or a tuple
        (counts, bin edges) as ``np.histogram`` returns.
    value_range : (float, float), optional
        Histogram range of ``image``; default (min, max) of its finite values.

    Returns
    -------
    float or None
        The upper edge of the last bin of the lower class (values strictly above it are the
        upper class); None when the values do not occupy two bins (empty or constant).

    Raises
    ------
    ValueError
        Neither or both of ``image`` and ``hist``; bin edges that do not match the counts.
    """
    if (image is None) == (hist is None):
        raise ValueError('threshold_otsu needs exactly one of image and hist')
    if hist is not None:
        if isinstance(hist, tuple):
            counts, edges = (np.asarray(v, dtype=np.float64).ravel() for v in hist)
            if edges.size != counts.size + 1:
                raise ValueError(f'{counts.size} counts need {counts.size + 1} bin edges, got '
                                 f'{edges.size}')
            k = otsu_split(counts)
            return None if k is None else float(edges[k + 1])
        counts = np.asarray(hist, dtype=np.float64).ravel()
        lo, hi = value_range if value_range is not None else (0.0, float(counts.size))
        k = otsu_split(counts)
        return None if k is None else lo + (k + 1) * (hi - lo) / counts.size
    values = np.asarray(image, dtype=np.float64).ravel()
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None
    if value_range is None:
        value_range = (float(values.min()), float(values.max()))
    lo, hi = value_range
    if not hi > lo:
        return None
    counts, _ = np.histogram(values, bins=nbins, range=(lo, hi))
    k = otsu_split(counts)
    return None if k is None else lo + (k + 1) * (hi - lo) / nbins
