"""Order statistics (a 1-D median, row medians, percentiles), the same numbers as numpy's, for
less overhead."""

import math

import numpy as np


def median(values: np.ndarray) -> float:
    """``np.median`` of a 1-D float array, the same number: the middle order statistic, or
    the mean of the two middle ones, NaN when there is a NaN (or no value).

    numpy's median is a partition plus a mean and a NaN check behind several layers of
    generic dispatch that cost more than the partition of the few hundred values the
    vision core takes medians of (line-fit residuals, rows of a line per column); the
    partition and the (0 + a + b) / 2 of its mean are the same here.
    """
    n = len(values)
    if n == 0:
        return np.nan
    half = n // 2
    part = np.partition(values, [half - 1, half, n - 1] if n % 2 == 0 else [half, n - 1])
    if np.isnan(part[-1]):
        return np.nan
    # numpy's mean sums from +0 (so a median of -0.0 is +0.0), then divides by the count.
    return 0.0 + part[half] if n % 2 else (0.0 + part[half - 1] + part[half]) / 2.0


def row_median(values):
    """``np.median(values, axis=1, keepdims=True)`` of a 2-D float array without NaN.

    One partition at the upper middle: the lower middle of an even row is the largest
    value before it, and the two are averaged as ``np.median`` does (their sum halved, in
    the array's type).  The same values at about half the cost on the band's short rows,
    where ``np.median``'s own checks (NaN, its general reduction) outweigh the partition.
    """
    n = values.shape[1]
    half = n // 2
    part = np.partition(values, half, axis=1)
    upper = part[:, half:half + 1]
    if n % 2:
        return upper
    return (part[:, :half].max(axis=1, keepdims=True) + upper) / 2


def percentiles(values: np.ndarray, qs) -> tuple:
    """``np.percentile(values, qs)`` of a 1-D float array, the same numbers.

    numpy's default ('linear', Hyndman and Fan's 7th method): the order statistics at
    floor(v) and floor(v) + 1 of the virtual index v = (n - 1) q / 100, interpolated as
    numpy's ``_lerp`` does (a + (b - a) g, or b - (b - a) (1 - g) from g = 0.5 on, the
    difference taken in the array's own type); NaN when the array holds a NaN.  Written
    out for the PSI's two stretch percentiles of a frame: numpy's general path (a copy of the
    sample, index arrays, a partition at the first element too) costs more than the
    partition itself.  ``values`` is partitioned in place.
    """
    n = len(values)
    places = []
    for q in qs:
        virtual = (n - 1) * (q / 100)
        previous = -1 if virtual >= n - 1 else math.floor(virtual)
        places.append((virtual, previous, previous if previous == -1 else previous + 1))
    kth = sorted({i % n for _, a, b in places for i in (a, b)} | {n - 1})
    values.partition(kth)
    if np.isnan(values[-1]):
        return tuple(np.nan for _ in places)
    out = []
    for virtual, previous, following in places:
        a, b = values[previous], values[following]
        gamma = virtual - previous
        difference = float(b - a)
        out.append(float(b) - difference * (1 - gamma) if gamma >= 0.5
                   else float(a) + difference * gamma)
    return tuple(out)
