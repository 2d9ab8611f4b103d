"""Classical baselines to measure the method against (``watercraft bench``, the issue note).

``hough_horizon``: Canny edges and the standard Hough transform; the strongest line within
30 degrees of horizontal is the horizon.  Pure OpenCV/numpy.
"""

import math

import cv2
import numpy as np

from watercraft_vision.horizon import _check_grey
from watercraft_vision.horizon import HorizonResult
from watercraft_vision.horizon import line_points


def hough_horizon(grey, max_tilt_deg=30.0, canny=(20, 60), blur_sigma=1.0,
                  rho_px=1.0, theta_deg=0.25):
    """Horizon as the strongest Hough line within ``max_tilt_deg`` of horizontal.

    Parameters
    ----------
    grey : (H, W) uint8 ndarray
        Grey image (the PSI).
    max_tilt_deg : float
        Lines steeper than this are ignored (30 degrees).
    canny : (int, int)
        Canny hysteresis thresholds (20, 60: low enough for the faint infrared horizon;
        with OpenCV's usual 50, 150 the baseline finds no line in those frames at all).
    blur_sigma : float
        Gaussian blur before Canny, px.
    rho_px, theta_deg : float
        Hough accumulator resolution.

    Returns
    -------
    HorizonResult
        The line, or ``HorizonResult.none`` when no line qualifies.  Confidence: 1 (Hough
        gives no calibrated measure).
    """
    grey = _check_grey(grey)
    h, w = grey.shape
    img = cv2.GaussianBlur(grey, (0, 0), blur_sigma) if blur_sigma > 0 else grey
    edges = cv2.Canny(img, canny[0], canny[1])
    lines = cv2.HoughLines(edges, rho_px, math.radians(theta_deg), threshold=max(10, w // 10),
                           min_theta=math.radians(90.0 - max_tilt_deg),
                           max_theta=math.radians(90.0 + max_tilt_deg))
    if lines is None or len(lines) == 0:
        return HorizonResult.none(w, h, 'hough')
    # OpenCV returns lines sorted by accumulator votes: the first is the strongest.
    rho, theta = (float(v) for v in lines[0][0])
    sin_t, cos_t = math.sin(theta), math.cos(theta)
    if abs(sin_t) < 1e-9:
        return HorizonResult.none(w, h, 'hough')
    # x cos(theta) + y sin(theta) = rho  ->  y = rho / sin - x cos / sin.
    intercept, slope = rho / sin_t, -cos_t / sin_t
    return HorizonResult(True, line_points(intercept, slope, w), math.atan(slope), 1.0, w, h,
                         np.zeros((0, 2)), None, 0.0, 'hough')
