"""Order statistics of small 1-D arrays, the same numbers as numpy's, for less overhead."""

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
