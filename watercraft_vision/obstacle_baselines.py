"""Baselines the obstacle step is measured against (benchmark and issue note).

``plain_otsu_obstacles``: the thesis's own comparison, Otsu's threshold on the Sobel
magnitude at zero scale over the water region, every component a box.
"""

import numpy as np

from watercraft_vision.obstacles import ObstacleDetector
from watercraft_vision.obstacles import ObstacleResult
from watercraft_vision.obstacles import water_mask_below
from watercraft_vision.scalespace import reference_sweep  # noqa: F401  (the bench's sweep)
from watercraft_vision.scalespace import sobel_magnitude
from watercraft_vision.scalespace import otsu_threshold

__all__ = ['plain_otsu_mask', 'plain_otsu_obstacles', 'reference_sweep']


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
    grey = np.asarray(grey)
    if grey.ndim != 2:
        raise ValueError(f'grey image must be 2-D, got shape {grey.shape}')
    h, w = grey.shape
    region = water_mask_below(horizon, w, h, margin_px)
    grad = sobel_magnitude(grey)
    grad[~region] = 0.0
    if not region.any():
        return np.zeros((h, w), bool)
    t = otsu_threshold(grad[region], bins=bins, value_range=(0.0, float(grad[region].max())))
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
    det = ObstacleDetector('faithful')
    boxes = det._components(mask)
    if camera is None:
        from watercraft_msgs_py.camera import CameraModel
        camera = CameraModel.from_fov(w, h, 60.0)
    obstacles = [det._locate(b, 1.0, horizon, camera, camera_height_m, w, h) for b in boxes]
    return ObstacleResult(obstacles, mask.astype(np.uint8) * 255, 0.0, None)
