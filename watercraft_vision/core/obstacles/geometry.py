"""Where obstacles are: the water region under a horizon, foot rows, bearings, ranges, scans.

Image coordinates: x = column, y = row, origin top-left.  Bearings are REP 103 (camera body
frame, left of the optical axis positive).
"""

import math

import cv2
import numpy as np

from watercraft_vision.core.camera import horizon_distance_m
from watercraft_vision.core.camera import range_on_flat_sea
from watercraft_vision.core.obstacles.result import Obstacle


def polygon_mask(polygon, width, height):
    """(H, W) bool: inside a polygon given in fractions (0..1) of the image size."""
    out = np.zeros((int(height), int(width)), np.uint8)
    if len(polygon) >= 3:
        pts = np.array([[x * (width - 1), y * (height - 1)] for x, y in polygon])
        cv2.fillPoly(out, [np.round(pts).astype(np.int32)], 1)
    return out.astype(bool)


def water_mask_below(horizon, width, height, margin_px=2.0):
    """Pixels below the horizon (by more than ``margin_px`` rows): the water region.

    Parameters
    ----------
    horizon : HorizonResult or None
        Anything with ``found`` and ``row_at(x)``; None or not found gives the whole image.
    width, height : int
    margin_px : float
        Rows skipped under the horizon so that its own edge is not taken for an obstacle.

    Returns
    -------
    (H, W) bool ndarray
    """
    if horizon is None or not getattr(horizon, 'found', False):
        return np.ones((height, width), bool)
    rows = np.asarray(horizon.row_at(np.arange(width, dtype=float)), dtype=float)
    rows = np.where(np.isfinite(rows), rows, height)
    # An integer row y lies below the limit exactly when y >= floor(limit) + 1: one small
    # integer comparison per pixel instead of a float64 one (a few times cheaper on a
    # frame).  A NaN limit (no pixel is below it) starts past the last row.
    first = np.floor(rows + margin_px) + 1.0
    first = np.clip(np.where(np.isnan(first), height, first), 0, height)
    index = np.int16 if height < np.iinfo(np.int16).max else np.int64
    return np.arange(height, dtype=index)[:, None] >= first.astype(index)[None, :]


def locate_box(bbox, horizon, camera, camera_height_m):
    """Bearing, range and foot row of an obstacle's pixel box.

    Parameters
    ----------
    bbox : (x, y, w, h)
        Pixel box, origin top-left.
    horizon : HorizonResult or None
    camera : CameraModel
    camera_height_m : float
        Height of the camera above the water (m).

    Returns
    -------
    bearing_rad : float
        Of the box's centre column at its foot row: undistorted, REP 103 (left positive),
        ``-atan((u - cx) / fx)`` (interfaces.md).
    range_m : float or None
        On a flat sea: ``h / tan(depression)`` with the depression ``atan((v - v_h) / fy)``
        of the foot row v below the horizon row v_h at that column, capped at the distance
        of the horizon for that height, ``sqrt(2 R h + h^2)``.  None without a horizon, at or
        above it, or for a height <= 0.
    foot_row : float
        The box's bottom row (where it meets the water).
    """
    x, y, w, h = (float(v) for v in bbox)
    foot = y + h - 1.0
    u = x + w / 2.0
    bearing = float(camera.bearing_of_column(u, foot))
    range_m = None
    if horizon is not None and getattr(horizon, 'found', False) and camera_height_m > 0:
        v_h = float(np.asarray(horizon.row_at(np.array([u])))[0])
        dep = float(camera.depression_rad(foot, v_h))
        if dep > 0 and math.isfinite(dep):
            range_m = float(range_on_flat_sea(dep, camera_height_m,
                                              horizon_distance_m(camera_height_m)))
    return bearing, range_m, foot


def obstacle_from_box(box, scale, horizon, camera, camera_height_m, width, height,
                      danger_range_m=0.0):
    """The Obstacle of a working-resolution box (x, y, w, h, area), at full resolution.

    ``scale`` is working / full resolution; the box is mapped back, clipped to the image of
    ``width`` x ``height``, and located by ``locate_box``; ``danger`` when its range is
    known and at most ``danger_range_m``.
    """
    x, y, bw, bh, area = box
    inv = 1.0 / scale
    fx0, fy0 = int(round(x * inv)), int(round(y * inv))
    fx1 = min(int(round((x + bw) * inv)), width)
    fy1 = min(int(round((y + bh) * inv)), height)
    bbox = (fx0, fy0, max(fx1 - fx0, 1), max(fy1 - fy0, 1))
    bearing, range_m, foot = locate_box(bbox, horizon, camera, camera_height_m)
    danger = range_m is not None and range_m <= danger_range_m
    return Obstacle(bbox, foot, bearing, range_m, int(round(area * inv * inv)), danger)


def scan_angles(camera, n_beams):
    """Beam angles (rad, REP 103, increasing from right to left) across the field of view.

    Returns ``(angle_min, angle_increment, angles)``: the bearings of the image's right and
    left edges (undistorted, at the principal point's row) and ``n_beams`` evenly spaced
    angles between them.
    """
    n = max(int(n_beams), 2)
    right = float(camera.bearing_of_column(camera.width - 0.5))
    left = float(camera.bearing_of_column(-0.5))
    increment = (left - right) / (n - 1)
    return right, increment, right + increment * np.arange(n)


def obstacle_scan_ranges(obstacles, camera, n_beams=181, unknown_range_m=np.inf):
    """Nearest obstacle range per bearing across the field of view (a LaserScan's ranges).

    Parameters
    ----------
    obstacles : list of Obstacle
    camera : CameraModel
    n_beams : int
        Beams from the right edge of the image (angle_min) to the left edge (angle_max).
    unknown_range_m : float
        Range written for an obstacle whose range is unknown (foot at or above the
        horizon: as far as the horizon, e.g. ``horizon_distance_m``).

    Returns
    -------
    angle_min, angle_increment : float
        Radians, REP 103 (left positive).
    ranges : (n_beams,) float32 ndarray
        Metres; +inf where no obstacle is seen.

    Notes
    -----
    A beam is blocked when its bearing lies within the obstacle's box, whose columns map to
    bearings through the (undistorted) camera model at the foot row.
    """
    angle_min, increment, angles = scan_angles(camera, n_beams)
    ranges = np.full(angles.shape, np.inf, np.float32)
    half = abs(increment) / 2.0
    for ob in obstacles:
        x, _, w, _ = ob.bbox
        b_left = float(camera.bearing_of_column(x - 0.5, ob.foot_row))
        b_right = float(camera.bearing_of_column(x + w - 0.5, ob.foot_row))
        lo, hi = min(b_left, b_right) - half, max(b_left, b_right) + half
        r = ob.range_m if ob.range_m is not None else unknown_range_m
        hit = (angles >= lo) & (angles <= hi)
        ranges[hit] = np.minimum(ranges[hit], np.float32(r))
    return angle_min, increment, ranges


def obstacle_position(obstacle, camera_height_m):
    """Position (x forward, y left, z up; m) of an obstacle in the camera body frame.

    On the water plane (z = -camera_height_m) at its range along its bearing when the range
    is known; at unit distance along the bearing (z = 0) otherwise (interfaces.md).
    """
    b = obstacle.bearing_rad
    if obstacle.range_m is None or not np.isfinite(obstacle.range_m):
        return float(np.cos(b)), float(np.sin(b)), 0.0
    r = float(obstacle.range_m)
    return r * float(np.cos(b)), r * float(np.sin(b)), -float(camera_height_m)
