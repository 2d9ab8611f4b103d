"""Camera and sea geometry of the synthetic scenes: frames, the horizon's dip, projection.

Frames: the boat's level frame is x forward (bow), y left, z up; the camera body frame is
that frame turned by ``roll`` about x and ``pitch`` about y (REP 103: positive pitch is nose
down, positive roll is starboard side down), the optical frame is x right, y down, z
forward. The world is ENU, centred where the boat starts; compass heading is degrees
clockwise from north (``watercraft_msgs_py.frames``).  The sea is a sphere of the earth's
radius; the camera stands ``camera_height_m`` above it.
"""

import math

import cv2
import numpy as np

from watercraft_msgs_py.frames import heading_deg_to_enu_yaw
from watercraft_vision.core.camera import EARTH_RADIUS_M

# Columns at which the truth samples the horizon and the water edge (as the pipeline does).
SAMPLE_STEP_PX = 8


def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# optical (x right, y down, z forward) from camera body (x forward, y left, z up)
OPTICAL_FROM_BODY = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def camera_rotation(heading_deg, roll_rad, pitch_rad):
    """Rotation world(ENU) <- camera body, for a camera looking along the bow.

    ``R = Rz(yaw) Ry(pitch) Rx(roll)`` with yaw the bow's ENU yaw (REP 103 Euler order).
    """
    yaw = heading_deg_to_enu_yaw(heading_deg)
    return _rot_z(yaw) @ _rot_y(pitch_rad) @ _rot_x(roll_rad)


def horizon_dip_rad(camera_height_m):
    """Depression of the sea horizon below level for an eye at ``camera_height_m``.

    dip = acos(R / (R + h)), about 0.6 mrad for 1.2 m (R = 6371 km).
    """
    h = float(camera_height_m)
    return math.acos(EARTH_RADIUS_M / (EARTH_RADIUS_M + h))


class Projector:
    """Projects world points (ENU, metres) to distorted pixels for one camera pose."""

    def __init__(self, camera, R_world_cam, position_enu):
        self.camera = camera
        R_opt_world = OPTICAL_FROM_BODY @ R_world_cam.T
        self.rvec, _ = cv2.Rodrigues(R_opt_world)
        self.tvec = -R_opt_world @ np.asarray(position_enu, dtype=float)
        self.R_opt_world = R_opt_world
        self.position = np.asarray(position_enu, dtype=float)
        self.dist = (np.asarray(camera.D, dtype=float) if len(camera.D)
                     else np.zeros(5))

    def project(self, points_enu):
        """(N, 3) world points -> (N, 2) pixels, and a mask of points in front."""
        pts = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
        depth = (pts - self.position) @ self.R_opt_world[2]
        uv, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), self.rvec, self.tvec,
                                  self.camera.K.astype(np.float64), self.dist)
        return uv.reshape(-1, 2), depth > 1e-6


def pixel_rays(camera):
    """Unit ray directions in the optical frame for every pixel centre, (H, W, 3)."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64),
                       np.arange(camera.height, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=1)
    if len(camera.D) and np.any(camera.D):
        norm = cv2.undistortPoints(pts.reshape(-1, 1, 2), camera.K, camera.D).reshape(-1, 2)
    else:
        norm = np.stack([(pts[:, 0] - camera.cx) / camera.fx,
                         (pts[:, 1] - camera.cy) / camera.fy], axis=1)
    rays = np.concatenate([norm, np.ones((len(norm), 1))], axis=1)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    return rays.reshape(camera.height, camera.width, 3)


def true_horizon(camera, R_world_cam, camera_height_m, columns):
    """Rows of the true sea horizon at ``columns`` (float pixels, distorted image).

    The horizon is the cone of directions at the dip angle below level; it is projected
    densely through the camera (with distortion) and interpolated at the columns.

    Returns
    -------
    rows : ndarray
        Row at each column (may lie outside the image when the horizon does).
    """
    dip = horizon_dip_rad(camera_height_m)
    fwd = R_world_cam[:, 0]
    yaw0 = math.atan2(fwd[1], fwd[0])
    half = 0.5 * camera.horizontal_fov_rad + 0.6
    az = yaw0 + np.linspace(-half, half, 6001)
    dirs = np.stack([np.cos(az) * math.cos(dip), np.sin(az) * math.cos(dip),
                     np.full_like(az, -math.sin(dip))], axis=1)
    proj = Projector(camera, R_world_cam, np.zeros(3))
    uv, front = proj.project(dirs * 1e7)
    # Only the part of the curve that the distortion model maps monotonically (near the
    # image); far outside, polynomial distortion folds back.
    ideal_x = (dirs @ proj.R_opt_world.T)
    with np.errstate(divide='ignore', invalid='ignore'):
        xn = ideal_x[:, 0] / ideal_x[:, 2]
    limit = 1.3 * (camera.width / 2.0) / camera.fx
    keep = front & (np.abs(xn) < limit)
    u, v = uv[keep, 0], uv[keep, 1]
    order = np.argsort(u)
    u, v = u[order], v[order]
    return np.interp(np.asarray(columns, dtype=float), u, v)


def sample_columns(width):
    cols = list(range(0, width, SAMPLE_STEP_PX))
    if cols[-1] != width - 1:
        cols.append(width - 1)
    return np.array(cols)
