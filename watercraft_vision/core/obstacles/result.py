"""What the obstacle step returns: the obstacles of one frame and the evidence behind them."""

from dataclasses import dataclass
from dataclasses import field

import numpy as np


@dataclass
class Obstacle:
    """One obstacle standing on (or in) the water.

    Attributes
    ----------
    bbox : tuple of int
        ``(x, y, w, h)`` pixel box, origin top-left.
    foot_row : float
        Image row where the obstacle meets the water (bottom of its boundary edges).
    bearing_rad : float
        Bearing of the box centre column, REP 103 (left positive), undistorted.
    range_m : float or None
        Distance on a flat sea from the depression of ``foot_row`` below the horizon;
        None when it cannot be estimated (foot at or above the horizon, no horizon).
    area_px : int
        Boundary-edge pixels in the component(s) of this obstacle.
    danger : bool
        Within the danger range (``ObstacleParams.danger_range_m``): in reach within the
        next seconds.  False when the range is unknown.
    """

    bbox: tuple
    foot_row: float
    bearing_rad: float
    range_m: float | None
    area_px: int
    danger: bool = False


@dataclass
class ObstacleResult:
    """Output of one obstacle step.

    Attributes
    ----------
    obstacles : list of Obstacle
    mask : (H, W) uint8 ndarray
        255 = boundary edge between an obstacle and the water, 0 elsewhere.
    scale : float or None
        Scale (variance t, pixels^2) chosen at the upper point of inflection; None when the
        trace never rose ("no discontinuity").
    threshold : float or None
        Otsu threshold at that scale; None with ``scale``.  Units: grey levels per pixel
        (``sobel_magnitude``) for the faithful variant; multiples of the row's mean water
        texture gradient (``row_normalised``) for the improved one, whose scale and
        threshold are those of the deciding tile with the strongest boundary.
    trace_scales, trace_thresholds : (K,) float ndarray
        The OT trace (scale, threshold) that the decision was taken on.
    """

    obstacles: list = field(default_factory=list)
    mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.uint8))
    scale: float | None = None
    threshold: float | None = None
    trace_scales: np.ndarray = field(default_factory=lambda: np.zeros(0))
    trace_thresholds: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @classmethod
    def empty(cls, width, height):
        """No obstacle, an all-zero mask of the image size."""
        return cls(mask=np.zeros((int(height), int(width)), np.uint8))
