"""Pinhole camera geometry: intrinsics, bearings, ranges on the sea (numpy and OpenCV only).

Image coordinates: x = column u, y = row v, origin top-left, v pointing down.  Bearings
follow REP 103 in the camera body frame (x forward, y left, z up): positive to the left of
the optical axis, ``bearing = -atan((u_undistorted - cx) / fx)``.  The intrinsics come from
and go to sensor_msgs/CameraInfo through ``watercraft_msgs_py.camera_info``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Optional

import cv2
import numpy as np
from numpy.typing import ArrayLike

from watercraft_msgs_py.camera_info import fill_camera_info
from watercraft_msgs_py.camera_info import read_camera_info


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of one camera.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    K : (3, 3) ndarray
        Camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]].
    D : (N,) ndarray
        Distortion coefficients (plumb_bob / rational_polynomial order), may be empty.
    distortion_model : str
        ``'plumb_bob'``, ``'rational_polynomial'``, ``'equidistant'`` or ``''``.
    """

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray
    distortion_model: str = 'plumb_bob'

    @property
    def fx(self) -> float:
        """Focal length along columns, px."""
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        """Focal length along rows, px."""
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        """Principal point's column, px."""
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        """Principal point's row, px."""
        return float(self.K[1, 2])

    @property
    def horizontal_fov_rad(self) -> float:
        """Horizontal field of view 2 atan(W / (2 fx)), rad."""
        return 2.0 * math.atan(self.width / (2.0 * self.fx))

    @classmethod
    def from_fov(cls, width: int, height: int, horizontal_fov_deg: float) -> CameraModel:
        """An ideal camera (square pixels, centred, no distortion) of a given field of view."""
        if width <= 0 or height <= 0:
            raise ValueError(f'image size must be positive, got {width}x{height}')
        if not 0.0 < horizontal_fov_deg < 180.0:
            raise ValueError(f'horizontal_fov_deg must be in (0, 180), got {horizontal_fov_deg}')
        fx = (width / 2.0) / math.tan(math.radians(horizontal_fov_deg) / 2.0)
        K = np.array([[fx, 0.0, (width - 1) / 2.0], [0.0, fx, (height - 1) / 2.0],
                      [0.0, 0.0, 1.0]])
        return cls(int(width), int(height), K, np.zeros(0), '')

    @classmethod
    def from_camera_info(cls, msg) -> CameraModel:
        """Build from a sensor_msgs/CameraInfo (or any object with its fields).

        Raises
        ------
        ValueError
            When the size is zero or K has no focal length (an uncalibrated camera).
        """
        info = read_camera_info(msg)
        return cls(info.width, info.height, np.asarray(info.k, dtype=float).reshape(3, 3),
                   np.asarray(info.d, dtype=float), info.distortion_model)

    def fill_camera_info(self, msg):
        """Write this model into a CameraInfo message (P = [K | 0], R = identity)."""
        return fill_camera_info(msg, self.width, self.height, self.K.reshape(-1), self.D,
                                self.distortion_model)

    def undistort_points(self, points: ArrayLike) -> np.ndarray:
        """Undistort pixel points (N, 2) [u, v]; returns ideal pixel coordinates (N, 2)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if len(self.D) == 0 or not np.any(self.D):
            return pts.copy()
        src = pts.reshape(-1, 1, 2)
        if self.distortion_model == 'equidistant':
            out = cv2.fisheye.undistortPoints(src, self.K, self.D[:4], P=self.K)
        else:
            out = cv2.undistortPoints(src, self.K, self.D, P=self.K)
        return out.reshape(-1, 2)

    def bearing_of_column(self, u: ArrayLike, v: Optional[ArrayLike] = None):
        """Bearing in radians (left positive, REP 103) of pixel column(s) ``u``.

        ``v`` (row) matters only with distortion; it defaults to the principal point's row.
        """
        u = np.asarray(u, dtype=float)
        rows = np.full(u.shape, self.cy) if v is None else np.broadcast_to(
            np.asarray(v, dtype=float), u.shape)
        ideal = self.undistort_points(np.stack([u.ravel(), rows.ravel()], axis=1))
        bearing = -np.arctan((ideal[:, 0] - self.cx) / self.fx)
        return bearing.reshape(u.shape) if u.shape else float(bearing[0])

    def column_of_bearing(self, bearing_rad: ArrayLike) -> np.ndarray:
        """Ideal (undistorted) pixel column of a bearing; inverse of bearing_of_column."""
        return self.cx - self.fx * np.tan(np.asarray(bearing_rad, dtype=float))

    def depression_rad(self, v: ArrayLike, v_horizon: ArrayLike) -> np.ndarray:
        """Angle below the horizon of row ``v``, given the horizon's row at that column."""
        return np.arctan((np.asarray(v, dtype=float) - v_horizon) / self.fy)


def range_on_flat_sea(depression_rad: ArrayLike, camera_height_m: float,
                      max_range_m: Optional[float] = None):
    """Distance along the water to a point seen ``depression_rad`` below the horizon.

    range = h / tan(depression).  Points at or above the horizon get ``inf`` (or
    ``max_range_m``, e.g. the distance to the horizon ``horizon_distance_m(h)``, when given).
    """
    d = np.asarray(depression_rad, dtype=float)
    with np.errstate(divide='ignore', invalid='ignore'):
        rng = np.where(d > 0, camera_height_m / np.tan(np.clip(d, 1e-12, None)), np.inf)
    if max_range_m is not None:
        rng = np.minimum(rng, max_range_m)
    return rng if rng.shape else float(rng)


EARTH_RADIUS_M = 6371000.0


def horizon_distance_m(camera_height_m: float) -> float:
    """Distance to the geometric sea horizon for an eye ``camera_height_m`` above the water.

    d = sqrt(2 R h + h^2); about 3.57 km * sqrt(h / 1 m).
    """
    h = float(camera_height_m)
    if h <= 0:
        raise ValueError(f'camera height must be positive, got {h}')
    return math.sqrt(2.0 * EARTH_RADIUS_M * h + h * h)
