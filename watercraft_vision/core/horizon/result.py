"""The horizon as a result: points, angle, confidence, and what follows from it.

Coordinates: x = column, y = row, origin top-left, y down.  The line angle ``angle_rad``
is ``atan(d row / d column)`` in the image (positive when the line descends to the right on
screen); ``camera_attitude`` turns it into the camera's roll and, given a CameraModel, its
pitch (REP 103).
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
import math
from typing import Optional
from typing import Sequence
from typing import Tuple

import numpy as np
from numpy.typing import ArrayLike

from watercraft_vision.core.camera import CameraModel

Ellipse = Tuple[float, float, float, float, float]


@dataclass
class HorizonResult:
    """A detected horizon (or its absence).

    Attributes
    ----------
    found : bool
        Whether a horizon was found.
    points : (N, 2) float ndarray
        The horizon as image points [x, y] (column, row), left to right, from column 0 to
        column width - 1; empty (0, 2) when not found.
    angle_rad : float
        The image-line angle atan(d row / d column) (the camera roll estimate, see
        ``camera_attitude``); 0 when not found.
    confidence : float
        In [0, 1]: how clearly the horizon separates two regions (0 when not found).
    width, height : int
        Size of the image it was found in, px.
    edge_points : (M, 2) float ndarray
        The edge points the line was fitted to ([x, y]; for drawing and diagnostics).
    ellipse : (cx, cy, a, b, theta_rad) or None
        The moment ellipse of the chosen edge points (thesis eqs. 4.17 to 4.20), for
        drawing.
    horizon_measure : float
        HM (thesis eq. 4.21) of the chosen edge points.
    variant : str
        The detector variant that produced it.
    """

    found: bool
    points: np.ndarray
    angle_rad: float = 0.0
    confidence: float = 0.0
    width: int = 0
    height: int = 0
    edge_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    ellipse: Optional[Ellipse] = None
    horizon_measure: float = 0.0
    variant: str = ''

    @classmethod
    def none(cls, width: int, height: int, variant: str = '') -> HorizonResult:
        """The result for "no horizon" in an image of ``width`` x ``height``."""
        return cls(False, np.zeros((0, 2)), 0.0, 0.0, int(width), int(height),
                   variant=variant)

    def row_at(self, x: ArrayLike) -> np.ndarray:
        """Rows of the horizon at columns ``x`` (interpolated, linearly extrapolated).

        Parameters
        ----------
        x : float or ndarray
            Columns, px.

        Returns
        -------
        ndarray of float, the shape of ``x``
            Rows, px.

        Raises
        ------
        ValueError
            When no horizon was found.
        """
        if not self.found or len(self.points) == 0:
            raise ValueError('no horizon')
        x = np.asarray(x, dtype=float)
        px, py = self.points[:, 0], self.points[:, 1]
        if len(px) == 1:
            return np.full(x.shape, py[0])
        rows = np.interp(x, px, py)
        left, right = x < px[0], x > px[-1]
        if np.any(left):
            slope = (py[1] - py[0]) / max(px[1] - px[0], 1e-9)
            rows = np.where(left, py[0] + slope * (x - px[0]), rows)
        if np.any(right):
            slope = (py[-1] - py[-2]) / max(px[-1] - px[-2], 1e-9)
            rows = np.where(right, py[-1] + slope * (x - px[-1]), rows)
        return rows

    def centre_row(self) -> float:
        """Row of the horizon at the centre column (width - 1) / 2, px."""
        return float(self.row_at((self.width - 1) / 2.0))


def horizon_from_points(points: Sequence[Sequence[float]] | np.ndarray, width: int,
                        height: int, confidence: float = 1.0) -> HorizonResult:
    """Rebuild a HorizonResult from its points (e.g. a PolygonStamped's).

    Parameters
    ----------
    points : (N, 2) array_like
        [x, y] image points in any order (sorted left to right here).
    width, height : int
        Image size, px.
    confidence : float
        Stored as the result's confidence.

    Returns
    -------
    HorizonResult
        ``HorizonResult.none`` for an empty point list; otherwise the points, and the angle
        of the least-squares line through them.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2) if len(points) else np.zeros((0, 2))
    if len(pts) == 0:
        return HorizonResult.none(width, height)
    pts = pts[np.argsort(pts[:, 0], kind='stable')]
    if len(pts) >= 2 and np.ptp(pts[:, 0]) > 0:
        slope = np.polyfit(pts[:, 0], pts[:, 1], 1)[0]
    else:
        slope = 0.0
    return HorizonResult(True, pts, float(math.atan(slope)), float(confidence), int(width),
                         int(height))


def line_points(intercept: float, slope: float, width: int, n: int = 13) -> np.ndarray:
    """Points of the line y = intercept + slope x at ``n`` columns from 0 to width - 1.

    Returns
    -------
    (max(2, n), 2) float ndarray
        [x, y] pairs, left to right.
    """
    xs = np.linspace(0.0, width - 1.0, max(2, int(n)))
    return np.stack([xs, intercept + slope * xs], axis=1)


def camera_attitude(result: HorizonResult,
                    camera: Optional[CameraModel] = None) -> Tuple[float, Optional[float]]:
    """Camera roll (and pitch, given its intrinsics) from a horizon, REP 103 body frame.

    Parameters
    ----------
    result : HorizonResult
        A found horizon.
    camera : CameraModel, optional
        Intrinsics; without them the pitch is None.

    Returns
    -------
    (float, float or None)
        ``roll_rad`` = -angle_rad (a positive roll about x forward lifts the left side, so the
        horizon rises to the right: its image angle is negative); ``pitch_rad`` =
        atan((cy - v) cos(angle) / fy) with v the horizon row at the principal point's column
        (positive = nose down, the horizon above the image centre).  The horizon's dip below
        the true horizontal (about 1 mrad per square root of a metre of height) is
        neglected.

    Raises
    ------
    ValueError
        When no horizon was found.
    """
    if not result.found:
        raise ValueError('no horizon')
    roll = -float(result.angle_rad)
    if camera is None:
        return roll, None
    v = float(result.row_at(camera.cx))
    pitch = math.atan((camera.cy - v) * math.cos(result.angle_rad) / camera.fy)
    return roll, pitch
