"""sensor_msgs/CameraInfo to plain fields and back (no ROS import: any object with its fields).

Only the fields a pinhole model needs are read: ``width``, ``height``, ``k`` (row-major 3x3),
``d`` and ``distortion_model``.  Filling writes those and the ones a monocular camera
implies: ``r`` the identity and ``p`` = [K | 0].
"""

from __future__ import annotations

import math
from typing import NamedTuple
from typing import Sequence
from typing import Tuple

IDENTITY_3X3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
DEFAULT_DISTORTION_MODEL = 'plumb_bob'


class CameraInfoFields(NamedTuple):
    """The intrinsics of a CameraInfo as plain values.

    Attributes
    ----------
    width, height : int
        Image size, px.
    k : tuple of 9 float
        Camera matrix, row-major: fx, 0, cx, 0, fy, cy, 0, 0, 1 (px).
    d : tuple of float
        Distortion coefficients in ``distortion_model``'s order (may be empty).
    distortion_model : str
        ``'plumb_bob'``, ``'rational_polynomial'``, ``'equidistant'`` or ``''``.
    """

    width: int
    height: int
    k: Tuple[float, ...]
    d: Tuple[float, ...]
    distortion_model: str


def read_camera_info(msg) -> CameraInfoFields:
    """The intrinsics of a CameraInfo message, checked.

    Parameters
    ----------
    msg : sensor_msgs.msg.CameraInfo or any object with its fields

    Returns
    -------
    CameraInfoFields

    Raises
    ------
    ValueError
        When the size is zero or K has no finite, positive focal length (an uncalibrated
        camera publishes K all zeros).
    """
    k = tuple(float(v) for v in msg.k)
    if len(k) != 9:
        raise ValueError(f'CameraInfo K must have 9 values, got {len(k)}')
    if msg.width <= 0 or msg.height <= 0:
        raise ValueError(f'CameraInfo has zero size ({msg.width}x{msg.height})')
    if not (k[0] > 0 and k[4] > 0) or not all(math.isfinite(v) for v in k):
        raise ValueError('CameraInfo has no valid focal length in K (uncalibrated?)')
    return CameraInfoFields(int(msg.width), int(msg.height), k,
                            tuple(float(v) for v in msg.d), str(msg.distortion_model))


def fill_camera_info(msg, width: int, height: int, k: Sequence[float], d: Sequence[float],
                     distortion_model: str = DEFAULT_DISTORTION_MODEL):
    """Write intrinsics into a CameraInfo message (R = identity, P = [K | 0]); returns it.

    Parameters
    ----------
    msg : sensor_msgs.msg.CameraInfo or any object taking its fields
    width, height : int
        Image size, px.
    k : 9 floats
        Camera matrix, row-major.
    d : floats
        Distortion coefficients; none are written as five zeros (``plumb_bob``).
    distortion_model : str
        '' is written as ``plumb_bob``.
    """
    k = [float(v) for v in k]
    if len(k) != 9:
        raise ValueError(f'K must have 9 values, got {len(k)}')
    msg.width, msg.height = int(width), int(height)
    msg.distortion_model = distortion_model or DEFAULT_DISTORTION_MODEL
    msg.d = [float(v) for v in d] if len(d) else [0.0] * 5
    msg.k = k
    msg.r = list(IDENTITY_3X3)
    msg.p = k[0:3] + [0.0] + k[3:6] + [0.0] + k[6:9] + [0.0]
    return msg
