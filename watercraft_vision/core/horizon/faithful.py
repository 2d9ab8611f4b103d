"""The horizon by Algorithm 2 of the thesis (chapter 4), as written.

Gaussian blur (sigma 1), Sobel magnitude, Otsu's threshold, 8-connected components, the
moment ellipses of the 10 largest; the component that maximises the Horizon Measure
HM = pi b^2 (eqs. 4.16 to 4.21) is the horizon, and the line is that component's
least-squares line.

Pure numpy/OpenCV: no ROS, no clock.
"""

from __future__ import annotations

import math
from typing import List
from typing import Optional
from typing import Tuple

import cv2
import numpy as np
from numpy.typing import ArrayLike

from watercraft_vision.core.horizon.moments import component_moments
from watercraft_vision.core.horizon.params import HorizonParams
from watercraft_vision.core.horizon.result import HorizonResult
from watercraft_vision.core.horizon.result import line_points
from watercraft_vision.core.images import magnitude
from watercraft_vision.core.images import require_grey
from watercraft_vision.core.otsu import threshold_otsu

FAITHFUL = HorizonParams.faithful()
MIN_SIZE_PX = 8


def gradient(grey: np.ndarray,
             blur_sigma: float = 1.0) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Blurred image and its Sobel derivatives (Algorithm 2 steps 2 and 3).

    Parameters
    ----------
    grey : (H, W) ndarray
        Grey image.
    blur_sigma : float
        Gaussian standard deviation, px (0: no blur).

    Returns
    -------
    (blurred, gx, gy) : three (H, W) float32 ndarrays
        gx = d/d column, gy = d/d row (positive where the image gets brighter downwards).
    """
    img = grey.astype(np.float32)
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3)
    return img, gx, gy


def _largest_components(binary: np.ndarray,
                        count: int) -> Tuple[np.ndarray, np.ndarray, List[int]]:
    n, labels, stats, _centroids = cv2.connectedComponentsWithStats(
        binary, connectivity=8, ltype=cv2.CV_32S)
    if n <= 1:
        return labels, stats, []
    areas = stats[1:, cv2.CC_STAT_AREA]
    order = np.argsort(-areas, kind='stable')[:count] + 1
    return labels, stats, [int(k) for k in order]


def fit_line_lsq(xs: ArrayLike, ys: ArrayLike) -> Optional[Tuple[float, float]]:
    """(intercept, slope) of the least-squares line y = intercept + slope x.

    Returns None for fewer than two points or points all in one column.
    """
    xs = np.asarray(xs, float)
    ys = np.asarray(ys, float)
    if len(xs) < 2 or np.ptp(xs) == 0:
        return None
    slope, intercept = np.polyfit(xs, ys, 1)
    return float(intercept), float(slope)


def detect_faithful(grey: ArrayLike, params: HorizonParams = FAITHFUL) -> HorizonResult:
    """Algorithm 2 exactly as written (see the module docstring).

    Parameters
    ----------
    grey : (H, W) uint8 ndarray
        The PSI (mono8), at least 8 x 8.
    params : HorizonParams
        ``blur_sigma`` (step 2) and ``candidates`` (the largest components given an
        ellipse) are used; the other fields belong to the improved variant.

    Returns
    -------
    HorizonResult
        The least-squares line of the component maximising HM (4.21); confidence is that
        component's share of the summed HM of the candidates.  ``variant`` 'faithful'.

    Raises
    ------
    ValueError
        An image that is not (H, W) uint8 of at least 8 x 8.
    """
    grey = require_grey(grey, user='the horizon detector', min_size=MIN_SIZE_PX)
    h, w = grey.shape
    _, gx, gy = gradient(grey, params.blur_sigma)
    mag = magnitude(gx, gy)
    t = threshold_otsu(mag, 256)
    if t is None:                 # a flat image: no edge at all
        return HorizonResult.none(w, h, 'faithful')
    binary = (mag > t).astype(np.uint8)
    labels, stats, order = _largest_components(binary, params.candidates)
    if not order:
        return HorizonResult.none(w, h, 'faithful')
    moments = component_moments(labels, stats, order, 'thesis')
    hms = np.array([m.horizon_measure if m is not None else -1.0 for m in moments])
    best = int(np.argmax(hms))
    m, k = moments[best], order[best]
    ys, xs = np.nonzero(labels == k)
    line = fit_line_lsq(xs, ys)
    if line is None:
        return HorizonResult.none(w, h, 'faithful')
    intercept, slope = line
    total = float(np.sum(np.maximum(hms, 0)))
    return HorizonResult(
        True, line_points(intercept, slope, w), float(math.atan(slope)),
        float(hms[best] / total) if total > 0 else 0.0, w, h,
        np.stack([xs, ys], axis=1).astype(float), (m.cx, m.cy, m.a, m.b, m.theta),
        float(m.horizon_measure), 'faithful')
