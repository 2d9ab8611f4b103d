"""Moment ellipse and Horizon Measure of a set of pixels (thesis eqs. 4.16 to 4.21).

Both detector variants use it: the faithful variant to choose among edge components, the
improved one to describe the edge points it fitted (for drawing).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import List
from typing import Literal
from typing import Optional
from typing import Sequence

import cv2
import numpy as np
from numpy.typing import ArrayLike

Convention = Literal['thesis', 'principal']


@dataclass(frozen=True)
class Moments:
    """Moment ellipse of one component (thesis eqs. 4.16 to 4.21), pixel units.

    Attributes
    ----------
    m00 : float
        Pixel count (4.16).
    cx, cy : float
        Centroid, px (4.17).
    dxx, dyy, dxy : float
        Central second moments, px^2: sum (x - cx)^2, sum (y - cy)^2, sum (x - cx)(y - cy).
    theta : float
        0.5 atan2(2 d_xy, d_xx - d_yy), rad (4.18).
    inertia : float
        I of (4.19) in the chosen convention.
    a, b : float
        Axes of (4.20): b = 2 sqrt(I / m00), a = m00 / (pi b), px.
    horizon_measure : float
        HM = (b / a) m00 = pi b^2 (4.21).
    """

    m00: float
    cx: float
    cy: float
    dxx: float
    dyy: float
    dxy: float
    theta: float
    inertia: float
    a: float
    b: float
    horizon_measure: float


def moments_from_sums(m00: float, cx: float, cy: float, dxx: float, dyy: float, dxy: float,
                      convention: Convention = 'thesis') -> Moments:
    """Moments (4.18 to 4.21) from the count, centroid and central second moments.

    Parameters
    ----------
    m00, cx, cy, dxx, dyy, dxy : float
        As the attributes of ``Moments``.
    convention : {'thesis', 'principal'}
        See ``moment_ellipse``.
    """
    theta = 0.5 * math.atan2(2.0 * dxy, dxx - dyy)
    c, s = math.cos(theta), math.sin(theta)
    sign = -1.0 if convention == 'thesis' else 1.0
    inertia = max(dxx * c * c + dyy * s * s + sign * 2.0 * dxy * c * s, 0.0)
    b = 2.0 * math.sqrt(inertia / m00)
    a = m00 / (math.pi * b) if b > 0 else math.inf
    hm = math.pi * b * b
    return Moments(m00, cx, cy, dxx, dyy, dxy, theta, inertia, a, b, hm)


def moment_ellipse(xs: ArrayLike, ys: ArrayLike, convention: Convention = 'thesis') -> Moments:
    """Moment ellipse and Horizon Measure of a set of pixels (4.16 to 4.21).

    Parameters
    ----------
    xs, ys : (N,) array_like
        Pixel columns and rows.
    convention : {'thesis', 'principal'}
        ``'thesis'``: I = d_xx cos^2 theta + d_yy sin^2 theta - 2 d_xy cos theta sin theta,
        exactly (4.19).  ``'principal'``: the moment along the principal axis,
        d_xx cos^2 + d_yy sin^2 + 2 d_xy cos sin (the largest eigenvalue of the covariance).

    Returns
    -------
    Moments

    Raises
    ------
    ValueError
        For an empty set.

    Notes
    -----
    theta is the angle of a line itself (image coordinates, y down).  With the thesis's
    sign in (4.19), I is the second moment along the direction -theta, which equals the
    line's length moment only for a horizontal or vertical line: for a thin line at angle
    theta, I = d cos^2(2 theta), so the Horizon Measure of a line tilted 45 degrees is 0.
    With ``'principal'`` I is the moment along the line (rotation invariant).  b is then
    proportional to the line's length and a to its thickness: the "moment axes" are swapped
    against the geometric ones, as the thesis warns, which is why HM = pi b^2 grows with
    length squared.
    """
    xs = np.asarray(xs, dtype=np.float64)
    ys = np.asarray(ys, dtype=np.float64)
    m00 = float(len(xs))
    if m00 == 0:
        raise ValueError('empty component')
    cx, cy = xs.mean(), ys.mean()
    dx, dy = xs - cx, ys - cy
    dxx, dyy, dxy = float(dx @ dx), float(dy @ dy), float(dx @ dy)
    return moments_from_sums(m00, cx, cy, dxx, dyy, dxy, convention)


def component_moments(labels: np.ndarray, stats: np.ndarray, indices: Sequence[int],
                      convention: Convention = 'thesis') -> List[Optional[Moments]]:
    """Moments of the labelled components ``indices``, one pass over each bounding box.

    Parameters
    ----------
    labels : (H, W) int32 ndarray
        Labels of ``cv2.connectedComponentsWithStats``.
    stats : (K, 5) int ndarray
        Its stats (x, y, width, height, area per label).
    indices : sequence of int
        Labels to describe.
    convention : {'thesis', 'principal'}
        See ``moment_ellipse``.

    Returns
    -------
    list of Moments or None
        One per index (None for an empty label).
    """
    out = []
    for k in indices:
        x, y, w, h, _area = stats[k]
        sub = labels[y:y + h, x:x + w] == k
        m = cv2.moments(sub.astype(np.uint8), binaryImage=True)
        m00 = m['m00']
        if m00 <= 0:
            out.append(None)
            continue
        cx = m['m10'] / m00 + x
        cy = m['m01'] / m00 + y
        # OpenCV's mu are central moments in pixel units: d_xx = mu20, d_yy = mu02,
        # d_xy = mu11.
        out.append(moments_from_sums(m00, cx, cy, m['mu20'], m['mu02'], m['mu11'],
                                     convention))
    return out
