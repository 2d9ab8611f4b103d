"""Classical baselines the method is measured against (``watercraft bench``, evaluation).

``hough_horizon``: Canny edges and the standard Hough transform; the strongest line within
30 degrees of horizontal is the horizon.  ``plain_otsu_obstacles``: the thesis's own
comparison, Otsu's threshold on the Sobel magnitude at zero scale over the water region,
every component a box.  ``reference_sweep`` (re-exported): the straightforward scale sweep.
Pure OpenCV/numpy.
"""

import math

import cv2
import numpy as np

from watercraft_vision.core.camera import CameraModel
from watercraft_vision.core.horizon import HorizonResult
from watercraft_vision.core.horizon import line_points
from watercraft_vision.core.images import require_grey
from watercraft_vision.core.obstacles import boxes_of_mask
from watercraft_vision.core.obstacles import obstacle_from_box
from watercraft_vision.core.obstacles import ObstacleResult
from watercraft_vision.core.obstacles import water_mask_below
from watercraft_vision.core.otsu import threshold_otsu
from watercraft_vision.core.scalespace import reference_sweep
from watercraft_vision.core.scalespace import sobel_magnitude

__all__ = ['hough_horizon', 'plain_otsu_mask', 'plain_otsu_obstacles', 'reference_sweep']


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
    grey = require_grey(grey, user='the Hough baseline', min_size=8)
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


def plain_otsu_mask(grey, horizon, margin_px=2.0, bins=255):
    """Boundary mask by plain Otsu at zero scale below the horizon.

    Parameters
    ----------
    grey : (H, W) uint8 ndarray
    horizon : HorizonResult or None
    margin_px : float
        Rows skipped under the horizon.
    bins : int
        Histogram bins over 0 .. max.

    Returns
    -------
    (H, W) bool ndarray
        Pixels whose Sobel magnitude exceeds Otsu's threshold of the region.
    """
    grey = require_grey(grey, user='the plain Otsu baseline', dtype=None)
    h, w = grey.shape
    region = water_mask_below(horizon, w, h, margin_px)
    grad = sobel_magnitude(grey)
    grad[~region] = 0.0
    if not region.any():
        return np.zeros((h, w), bool)
    t = threshold_otsu(grad[region], bins, value_range=(0.0, float(grad[region].max())))
    if t is None:
        return np.zeros((h, w), bool)
    return (grad > t) & region


def plain_otsu_obstacles(grey, horizon, camera=None, camera_height_m=1.0):
    """Obstacles as the components of ``plain_otsu_mask`` (no size filter, no persistence).

    Returns
    -------
    ObstacleResult
        ``scale`` = 0 and ``threshold`` None (not reported), empty trace.
    """
    grey = np.asarray(grey)
    h, w = grey.shape[:2]
    if grey.ndim != 2 or h < 8 or w < 8:
        return ObstacleResult.empty(w, h)
    mask = plain_otsu_mask(grey, horizon)
    boxes = boxes_of_mask(mask)
    if camera is None:
        camera = CameraModel.from_fov(w, h, 60.0)
    obstacles = [obstacle_from_box(b, 1.0, horizon, camera, camera_height_m, w, h)
                 for b in boxes]
    return ObstacleResult(obstacles, mask.astype(np.uint8) * 255, 0.0, None)
