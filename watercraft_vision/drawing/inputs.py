"""Rebuild a frame analysis from the vision topics, and draw it (pure: numpy and OpenCV).

The overlay node receives the vision graph's outputs as messages: the horizon as points,
obstacles as poses (bearing as yaw, position on the water where a range is known, else at
unit distance), the boundary-edge mask, the compass heading and the obstacles in ENU.  This
module turns those plain values back into the objects that ``draw_overlay`` of
``watercraft_vision.drawing.overlay`` takes (a ``FrameAnalysis``-like namespace with a
``HorizonResult`` and an ``ObstacleResult``).

Image coordinates: x = column, y = row, origin top-left.  Bearings REP 103 (left
positive); headings and bearings from north in degrees clockwise.
"""

import math
from types import SimpleNamespace

import cv2
import numpy as np

from watercraft_msgs_py.frames import enu_yaw_to_heading_deg
from watercraft_vision.core.camera import CameraModel
from watercraft_vision.core.components import boxes_from_mask
from watercraft_vision.core.horizon import horizon_from_points
from watercraft_vision.core.horizon import HorizonResult
from watercraft_vision.core.obstacles import Obstacle
from watercraft_vision.core.obstacles import ObstacleResult
from watercraft_vision.core.pipeline import water_edge

# A pose at exactly unit distance means "range unknown" (as obstacle_node publishes it).
UNIT_RANGE_TOLERANCE = 1e-6


def _distorted_column(camera, column_ideal, row):
    if len(camera.D) == 0 or not np.any(camera.D):
        return float(column_ideal)
    xn = (column_ideal - camera.cx) / camera.fx
    yn = (row - camera.cy) / camera.fy
    uv, _ = cv2.projectPoints(np.array([[[xn, yn, 1.0]]]), np.zeros(3), np.zeros(3),
                              camera.K.astype(np.float64), np.asarray(camera.D, float))
    return float(uv[0, 0, 0])


def obstacles_from_poses(poses, camera, horizon, mask=None, camera_height_m=1.5):
    """Obstacles (with pixel boxes) from the poses of ``vision/obstacles``.

    Parameters
    ----------
    poses : iterable of (x, y, yaw_rad)
        Camera body frame (x forward, y left); yaw is the bearing (REP 103).  A pose at
        unit distance has no range (as obstacle_node publishes it).
    camera : CameraModel
    horizon : HorizonResult
        Where the water starts, to place the foot of an obstacle from its range.
    mask : (H, W) uint8 ndarray, optional
        ``vision/obstacle_mask`` of the same frame: the box of the edge group under the
        obstacle's column is used when there is one.
    camera_height_m : float
        Camera height above the water (to turn a range into a foot row).

    Returns
    -------
    list of Obstacle
        ``bbox`` from the mask when a group covers the column, else a small box at the
        foot; ``foot_row`` = horizon row + fy h / range (flat sea); poses with a non-finite
        value are skipped.
    """
    groups = boxes_from_mask(mask) if mask is not None and np.asarray(mask).size else []
    out = []
    for x, y, yaw in poses:
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)):
            continue
        dist = math.hypot(x, y)
        range_m = None if abs(dist - 1.0) <= UNIT_RANGE_TOLERANCE or dist <= 0 else dist
        col_ideal = float(camera.column_of_bearing(yaw))
        h_row = float(horizon.row_at([col_ideal])[0]) if horizon.found else camera.cy
        col = _distorted_column(camera, col_ideal, h_row)
        if horizon.found:
            h_row = float(horizon.row_at([col])[0])
        foot = h_row + camera.fy * camera_height_m / range_m if range_m else h_row + 4.0
        candidates = [g for g in groups if g[0] - 3 <= col <= g[0] + g[2] + 2]
        if candidates:
            bx, by, bw, bh, area = max(candidates, key=lambda g: g[4])
            foot_row = float(by + bh - 1) if range_m is None else foot
        else:
            size = 12
            bx, by, bw, bh, area = int(round(col)) - size // 2, int(round(foot)) - size, \
                size, size, 0
            foot_row = foot
        out.append(Obstacle(bbox=(int(bx), int(by), int(bw), int(bh)), foot_row=foot_row,
                            bearing_rad=float(yaw), range_m=range_m, area_px=int(area)))
    return out


def build_analysis(width, height, horizon_points=None, obstacles=None, mask=None,
                   water_edge_points=None, water_mask=None):
    """A ``FrameAnalysis``-like namespace for ``draw_overlay``.

    Attributes: ``width``, ``height``, ``grey`` (None), ``horizon`` (HorizonResult),
    ``obstacles`` (ObstacleResult), ``water_edge`` (the water model's points when given,
    else the horizon lowered to obstacle feet), ``water_mask`` (mono8 or None), ``ms``
    ({}).
    """
    if horizon_points is None or len(horizon_points) == 0:
        horizon = HorizonResult.none(width, height)
    else:
        # a line from points has no confidence: NaN, so nothing shows one
        horizon = horizon_from_points(np.asarray(horizon_points, float), width, height,
                                      confidence=math.nan)
    mask = np.zeros((height, width), np.uint8) if mask is None else np.asarray(mask)
    result = ObstacleResult(obstacles=list(obstacles or []), mask=mask)
    if water_edge_points:
        edge = [[float(x), float(y)] for x, y in water_edge_points]
    else:
        edge = water_edge(horizon, result.obstacles, width)
    return SimpleNamespace(width=int(width), height=int(height), grey=None, horizon=horizon,
                           obstacles=result, water_edge=edge, water_mask=water_mask, ms={})


def enu_targets(poses_enu):
    """Bearings from north and ranges of ``vision/obstacles_enu`` poses (x east, y north).

    Returns
    -------
    list of dict
        ``bearing_from_north_deg`` (from the orientation's yaw, which is the direction to
        the target), ``east_m``, ``north_m``, ``range_m`` (None at unit distance).
    """
    out = []
    for x, y, yaw in poses_enu:
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)):
            continue
        dist = math.hypot(x, y)
        out.append({'bearing_from_north_deg': enu_yaw_to_heading_deg(yaw),
                    'east_m': float(x), 'north_m': float(y),
                    'range_m': None if abs(dist - 1.0) <= UNIT_RANGE_TOLERANCE else dist})
    return out


def camera_for(camera, width, height, horizontal_fov_deg):
    """The CameraInfo model when it fits the image size, else an ideal camera of the fov."""
    if camera is not None and camera.width == width and camera.height == height:
        return camera
    return CameraModel.from_fov(width, height, horizontal_fov_deg)
