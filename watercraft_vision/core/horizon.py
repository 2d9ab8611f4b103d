"""Horizon by fitting moment ellipses to edge components (thesis chapter 4, Algorithm 2).

Two variants:

``faithful``
    Algorithm 2 as written: Gaussian blur (sigma 1), Sobel magnitude, Otsu's threshold,
    8-connected components, the moment ellipses of the 10 largest, and the component that
    maximises the Horizon Measure HM = pi b^2 (4.16 to 4.21) is the horizon.  The line is
    the component's least-squares line.

``improved`` (default)
    The same idea (the horizon is the interface edge between two homogeneous regions, found
    from global statistics), with the changes that measurement on ../shared/data asked for:

    1. candidates are lines, not components: every row and tilt (up to ``max_tilt_deg``)
       of a small area-averaged copy is scored by Fisher's criterion between the bands
       above and below the line, plus the variances of the whole regions
       (``interface_score``, O(W) per line with column cumulative sums), and the
       ``candidates`` best row-separated lines are kept; a long wave crest has sea on both
       sides and scores low, the faint sea/sky line high, where the Horizon Measure (which
       grows with length squared) prefers the crest;
    2. local searches with narrower bands refine the best candidate;
    3. sub-pixel edge: in every sampled column the peak of the vertical gradient of the
       interface's sign (parabolic fit), a Tukey biweight line fit (robust to boats and
       clutter on the line);
    4. the boundary within the transition: a two-phase regression break per column
       (``refine_two_phase``: under haze the sky brightens in a ramp down to the sea, and
       the horizon is where the ramp ends, not its steepest point), Tukey fit again;
    5. temporal consistency (``HorizonDetector.detect`` on a sequence): the last horizon
       reweights the candidates (a prior, not a window: a wrong prior cannot lock on).

    The chosen edge points and their moment ellipse (4.17 to 4.21) are kept for drawing.

Coordinates: x = column, y = row, origin top-left, y down.  The line angle ``angle_rad``
is ``atan(d row / d column)`` in the image (positive when the line descends to the right on
screen); ``camera_attitude`` turns it into the camera's roll and, given a CameraModel, its
pitch (REP 103).

Pure numpy/OpenCV: no ROS, no clock.
"""

from dataclasses import dataclass
from dataclasses import field
import math

import cv2
import numpy as np

VARIANTS = ('improved', 'faithful')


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
        Size of the image it was found in.
    edge_points : (M, 2) float ndarray
        The edge points the line was fitted to ([x, y]; for drawing and diagnostics).
    ellipse : tuple or None
        ``(cx, cy, a, b, theta_rad)`` of the chosen component's moment ellipse (4.17 to
        4.20), for drawing.
    horizon_measure : float
        HM (4.21) of the chosen component.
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
    ellipse: tuple = None
    horizon_measure: float = 0.0
    variant: str = ''

    @classmethod
    def none(cls, width, height, variant=''):
        """The result for "no horizon" in an image of ``width`` x ``height``."""
        return cls(False, np.zeros((0, 2)), 0.0, 0.0, int(width), int(height),
                   variant=variant)

    def row_at(self, x):
        """Rows (float) of the horizon at columns ``x`` (interpolated, linearly extrapolated).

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

    def centre_row(self):
        """Row of the horizon at the centre column (width - 1) / 2."""
        return float(self.row_at((self.width - 1) / 2.0))


def horizon_from_points(points, width, height, confidence=1.0):
    """Rebuild a HorizonResult from its points (e.g. a PolygonStamped's), sorted left to right.

    An empty point list gives ``HorizonResult.none``.  The angle is that of the
    least-squares line through the points.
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


def line_points(intercept, slope, width, n=13):
    """Points [x, y] of the line y = intercept + slope x at n columns from 0 to width - 1."""
    xs = np.linspace(0.0, width - 1.0, max(2, int(n)))
    return np.stack([xs, intercept + slope * xs], axis=1)


def camera_attitude(result, camera=None):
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
        the true horizontal (about 1 mrad per metre of height, squared root) is neglected.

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


# --- Building blocks (Algorithm 2 steps) ------------------------------------------------


def otsu_threshold(values, bins=256, value_range=None):
    """Otsu's threshold of float values (between-class variance maximised over a histogram).

    Parameters
    ----------
    values : ndarray
        Any shape, finite floats.
    bins : int
        Histogram bins.
    value_range : (float, float), optional
        Histogram range; defaults to (min, max) of ``values``.

    Returns
    -------
    float
        The threshold (upper edge of the last bin of the lower class); values strictly
        above it are the upper class.
    """
    v = np.asarray(values, dtype=np.float64).ravel()
    lo, hi = value_range if value_range is not None else (float(v.min()), float(v.max()))
    if not hi > lo:
        return float(hi)
    hist, edges = np.histogram(v, bins=bins, range=(lo, hi))
    hist = hist.astype(np.float64)
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(hist)
    w1 = w0[-1] - w0
    s0 = np.cumsum(hist * centres)
    mu0 = s0 / np.maximum(w0, 1e-12)
    mu1 = (s0[-1] - s0) / np.maximum(w1, 1e-12)
    between = w0 * w1 * (mu0 - mu1) ** 2
    k = int(np.argmax(between[:-1])) if bins > 1 else 0
    return float(edges[k + 1])


def gradient(grey, blur_sigma=1.0):
    """Blurred image and its Sobel derivatives (steps 2 and 3), float32.

    Returns
    -------
    (blurred, gx, gy) : three (H, W) float32 ndarrays
        gx = d/d column, gy = d/d row (positive where the image gets brighter downwards).
    """
    img = grey.astype(np.float32)
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3)
    return img, gx, gy


@dataclass
class Moments:
    """Moment ellipse of one component (4.16 to 4.21)."""

    m00: float
    cx: float
    cy: float
    dxx: float
    dyy: float
    dxy: float
    theta: float           # 4.18
    inertia: float         # I of 4.19 as written
    a: float               # 4.20
    b: float               # 4.20
    horizon_measure: float  # 4.21: pi b^2

    @property
    def axis_angle(self):
        """Angle of the principal (largest-variance) axis, atan2 in image coordinates."""
        return 0.5 * math.atan2(2.0 * self.dxy, self.dxx - self.dyy)


def moment_ellipse(xs, ys, convention='thesis'):
    """Moment ellipse and Horizon Measure of a set of pixels (4.16 to 4.21).

    Parameters
    ----------
    xs, ys : (N,) ndarray
        Pixel columns and rows.
    convention : {'thesis', 'principal'}
        ``'thesis'``: I = d_xx cos^2 theta + d_yy sin^2 theta - 2 d_xy cos theta sin theta,
        exactly (4.19).  ``'principal'``: the moment along the principal axis,
        d_xx cos^2 + d_yy sin^2 + 2 d_xy cos sin (the largest eigenvalue of the covariance).

    Returns
    -------
    Moments
        m00 = N (4.16); centroid (4.17); central moments d_xx = sum (x - cx)^2 etc.;
        theta = 0.5 atan2(2 d_xy, d_xx - d_yy) (4.18); I (4.19); b = 2 sqrt(I / m00),
        a = m00 / (pi b) (4.20); HM = (b / a) m00 = pi b^2 (4.21).

    Notes
    -----
    Checked on synthetic lines (test_horizon.py): theta is the angle of the line itself
    (image coordinates, y down).  With the thesis's sign in (4.19), I is the second moment
    along the direction -theta, which equals the line's length moment only for a horizontal
    or vertical line: for a thin line at angle theta, I = d cos^2(2 theta), so the Horizon
    Measure of a line tilted 45 degrees is 0.  With ``'principal'`` I is the moment along
    the line (rotation invariant).  b is then proportional to the line's length and a to
    its thickness: the "moment axes" are swapped against the geometric ones, as the thesis
    warns, which is why HM = pi b^2 grows with length squared.
    """
    xs = np.asarray(xs, dtype=np.float64)
    ys = np.asarray(ys, dtype=np.float64)
    m00 = float(len(xs))
    if m00 == 0:
        raise ValueError('empty component')
    cx, cy = xs.mean(), ys.mean()
    dx, dy = xs - cx, ys - cy
    dxx, dyy, dxy = float(dx @ dx), float(dy @ dy), float(dx @ dy)
    return _moments_from_sums(m00, cx, cy, dxx, dyy, dxy, convention)


def _moments_from_sums(m00, cx, cy, dxx, dyy, dxy, convention='thesis'):
    theta = 0.5 * math.atan2(2.0 * dxy, dxx - dyy)
    c, s = math.cos(theta), math.sin(theta)
    sign = -1.0 if convention == 'thesis' else 1.0
    inertia = max(dxx * c * c + dyy * s * s + sign * 2.0 * dxy * c * s, 0.0)
    b = 2.0 * math.sqrt(inertia / m00)
    a = m00 / (math.pi * b) if b > 0 else math.inf
    hm = math.pi * b * b
    return Moments(m00, cx, cy, dxx, dyy, dxy, theta, inertia, a, b, hm)


def component_moments(labels, stats, centroids, indices, convention='thesis'):
    """Moments of the labelled components ``indices`` (one pass over their bounding boxes)."""
    out = []
    for k in indices:
        x, y, w, h, area = stats[k]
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
        out.append(_moments_from_sums(m00, cx, cy, m['mu20'], m['mu02'], m['mu11'],
                                      convention))
    return out


def _largest_components(binary, count):
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(
        binary, connectivity=8, ltype=cv2.CV_32S)
    if n <= 1:
        return labels, stats, centroids, []
    areas = stats[1:, cv2.CC_STAT_AREA]
    order = np.argsort(-areas, kind='stable')[:count] + 1
    return labels, stats, centroids, [int(k) for k in order]


def _line_of_moments(m):
    """(intercept, slope) of the component's principal axis, y = intercept + slope x."""
    angle = m.axis_angle
    if abs(math.cos(angle)) < 1e-6:
        return None
    slope = math.tan(angle)
    return m.cy - slope * m.cx, slope


# --- Faithful variant -------------------------------------------------------------------


def detect_faithful(grey, blur_sigma=1.0, candidates=10, convention='thesis'):
    """Algorithm 2 exactly as written (see the module docstring).

    Parameters
    ----------
    grey : (H, W) uint8 ndarray
        The PSI (mono8).
    blur_sigma : float
        Standard deviation of the Gaussian of step 2, px (1.0).
    candidates : int
        How many of the largest components get an ellipse (10).
    convention : {'thesis', 'principal'}
        Moment convention of (4.19), see ``moment_ellipse``.

    Returns
    -------
    HorizonResult
        The least-squares line of the component maximising HM (4.21); confidence is that
        component's share of the summed HM of the candidates.
    """
    grey = _check_grey(grey)
    h, w = grey.shape
    _, gx, gy = gradient(grey, blur_sigma)
    mag = cv2.magnitude(gx, gy)
    t = otsu_threshold(mag)
    binary = (mag > t).astype(np.uint8)
    labels, stats, centroids, order = _largest_components(binary, candidates)
    if not order:
        return HorizonResult.none(w, h, 'faithful')
    moments = component_moments(labels, stats, centroids, order, convention)
    hms = np.array([m.horizon_measure if m is not None else -1.0 for m in moments])
    best = int(np.argmax(hms))
    m, k = moments[best], order[best]
    ys, xs = np.nonzero(labels == k)
    line = _fit_line_lsq(xs, ys)
    if line is None:
        return HorizonResult.none(w, h, 'faithful')
    intercept, slope = line
    total = float(np.sum(np.maximum(hms, 0)))
    return HorizonResult(
        True, line_points(intercept, slope, w), float(math.atan(slope)),
        float(hms[best] / total) if total > 0 else 0.0, w, h,
        np.stack([xs, ys], axis=1).astype(float), (m.cx, m.cy, m.a, m.b, m.theta),
        float(m.horizon_measure), 'faithful')


def _fit_line_lsq(xs, ys):
    xs = np.asarray(xs, float)
    ys = np.asarray(ys, float)
    if len(xs) < 2 or np.ptp(xs) == 0:
        return None
    slope, intercept = np.polyfit(xs, ys, 1)
    return float(intercept), float(slope)


def _check_grey(grey):
    grey = np.asarray(grey)
    if grey.ndim == 3 and grey.shape[2] == 1:
        grey = grey[:, :, 0]
    if grey.ndim != 2:
        raise ValueError(f'the horizon detector needs a grey (H, W) image, got {grey.shape}')
    if grey.shape[0] < 8 or grey.shape[1] < 8:
        raise ValueError(f'image too small for the horizon detector: {grey.shape}')
    if grey.dtype != np.uint8:
        raise ValueError(f'the horizon detector needs uint8 (the mono8 PSI), got {grey.dtype}')
    return grey


# --- Improved variant -------------------------------------------------------------------


def _column_sums(img):
    """Cumulative column sums of img and img^2, with a zero row on top ((H+1, W) each)."""
    f = img.astype(np.float64)
    s1 = np.zeros((f.shape[0] + 1, f.shape[1]))
    s2 = np.zeros_like(s1)
    np.cumsum(f, axis=0, out=s1[1:])
    np.cumsum(f * f, axis=0, out=s2[1:])
    return s1, s2


def _tukey_line(xs, ys, weights=None, c=4.685, iterations=4, scale_floor=0.5):
    """Robust line y = a + b x by iteratively reweighted least squares (Tukey biweight)."""
    xs = np.asarray(xs, float)
    ys = np.asarray(ys, float)
    w0 = np.ones_like(xs) if weights is None else np.asarray(weights, float)
    if len(xs) < 2 or np.ptp(xs) == 0:
        return None
    w = w0.copy()
    a = b = 0.0
    for _ in range(iterations):
        sw = w.sum()
        if sw <= 0:
            return None
        xm, ym = (w @ xs) / sw, (w @ ys) / sw
        dx = xs - xm
        denom = w @ (dx * dx)
        if denom <= 0:
            return None
        b = (w @ (dx * (ys - ym))) / denom
        a = ym - b * xm
        res = ys - (a + b * xs)
        scale = max(1.4826 * np.median(np.abs(res[w0 > 0])), scale_floor)
        u = res / (c * scale)
        w = w0 * np.where(np.abs(u) < 1, (1 - u * u) ** 2, 0.0)
    inliers = w > 0
    return float(a), float(b), inliers


def refine_edge(gy, intercept, slope, sign, band_px, column_step=4, min_strength=0.0):
    """Sub-pixel edge points along a line: the signed vertical-gradient peak per column.

    Parameters
    ----------
    gy : (H, W) float ndarray
        Vertical derivative (d/d row) of the blurred image.
    intercept, slope : float
        The line row = intercept + slope column around which to search.
    sign : float
        +1 when the image is brighter below the line (gy > 0 at the edge), -1 otherwise.
    band_px : float
        Half-height of the search band, rows.
    column_step : int
        Columns sampled every ``column_step`` px.
    min_strength : float
        Peaks weaker than this (in signed gy) are dropped.

    Returns
    -------
    (xs, ys, strengths) : three (N,) ndarrays
        Column, sub-pixel row (parabolic fit through the peak and its neighbours) and the
        peak's signed gradient.
    """
    h, w = gy.shape
    xs = np.arange(0, w, column_step)
    centre = intercept + slope * xs
    half = max(int(math.ceil(band_px)), 2)
    offsets = np.arange(-half, half + 1)
    rows = np.rint(centre)[:, None].astype(np.intp) + offsets[None, :]
    valid = (rows >= 1) & (rows < h - 1)
    rows_c = np.clip(rows, 1, h - 2)
    vals = sign * gy[rows_c, xs[:, None]]
    vals = np.where(valid, vals, -np.inf)
    k = np.argmax(vals, axis=1)
    peak = vals[np.arange(len(xs)), k]
    r0 = rows_c[np.arange(len(xs)), k]
    up = sign * gy[r0 - 1, xs]
    down = sign * gy[r0 + 1, xs]
    denom = up - 2 * peak + down
    with np.errstate(invalid='ignore', divide='ignore'):
        delta = np.where(denom < 0, 0.5 * (up - down) / denom, 0.0)
    delta = np.clip(np.nan_to_num(delta), -0.5, 0.5)
    keep = np.isfinite(peak) & (peak > min_strength)
    return xs[keep].astype(float), (r0 + delta)[keep].astype(float), peak[keep]




def _mean_var(n, t1, t2):
    n = np.maximum(n, 1.0)     # empty bands are scored 0 by the caller
    m = t1 / n
    return m, np.maximum(t2 / n - m * m, 0.0)


def interface_score(s1, s2, rows, band_px, global_weight=0.0):
    """How well lines separate two homogeneous regions: the interface criterion.

    Parameters
    ----------
    s1, s2 : (H + 1, W) ndarray
        Cumulative column sums of the image and of its square (``_column_sums``).
    rows : (K, W) ndarray
        Row of each of K lines at every column (the boundary lies between rows r - 1 and r).
    band_px : int
        Height of the bands compared on each side of a line.
    global_weight : float
        Weight of the variances of the whole regions above and below (to the image's top
        and bottom edges).

    Returns
    -------
    (score, step) : two (K,) ndarrays
        step = mean of the band below - mean of the band above; score = step^2 /
        (var band above + var band below + g (var above + var below) + 1).  Lines whose
        bands leave the image by more than half are scored 0.

    Notes
    -----
    This is the thesis's idea of the horizon (an interface between two regions, each
    homogeneous) measured on the regions themselves, Fisher's criterion: a long wave crest
    has sea on both sides and scores low at a band width larger than the crest; the faint
    sea/sky line scores high.  With column cumulative sums every line costs O(W).
    """
    # Rounded to the nearest row (negative rows are clipped to 0 below anyway).
    r = (np.asarray(rows) + 0.5).astype(np.intp)
    width = r.shape[1]
    h = s1.shape[0] - 1
    d = max(1, int(band_px))

    def clipped(x):
        np.maximum(x, 0, out=x)
        return np.minimum(x, h, out=x)

    # Column sums at the rows r - d, r and r + d (clipped to the image) give both bands.
    lo, mid, hi = clipped(r - d), clipped(r.copy()), clipped(r + d)
    cols = np.arange(width)[None, :]
    f1, f2 = s1.ravel(), s2.ravel()
    g1, g2 = [], []
    for x in (lo, mid, hi):
        flat = x * width + cols
        g1.append(np.take(f1, flat).sum(axis=1))
        g2.append(np.take(f2, flat).sum(axis=1))
    na = (mid - lo).sum(axis=1).astype(np.float64)
    nb = (hi - mid).sum(axis=1).astype(np.float64)
    ma, va = _mean_var(na, g1[1] - g1[0], g2[1] - g2[0])
    mb, vb = _mean_var(nb, g1[2] - g1[1], g2[2] - g2[1])
    den = va + vb + 1.0
    if global_weight > 0:
        n_above = mid.sum(axis=1).astype(np.float64)
        n_below = h * width - n_above
        t1, t2 = s1[h].sum(), s2[h].sum()
        v_above = _mean_var(n_above, g1[1], g2[1])[1]
        v_below = _mean_var(n_below, t1 - g1[1], t2 - g2[1])[1]
        den = den + global_weight * (v_above + v_below)
    step = mb - ma
    ok = (na > 0.5 * d * width) & (nb > 0.5 * d * width)
    return np.where(ok, step * step / den, 0.0), np.where(ok, step, 0.0)


def _line_rows(centre_rows, slopes, width):
    """(K, width) rows of lines given their row at the centre column and their slopes."""
    cols = np.arange(width) - (width - 1) / 2.0
    return centre_rows[:, None] + slopes[:, None] * cols[None, :]


def _grid(rows, slopes):
    rr, ss = np.meshgrid(rows, slopes, indexing='ij')
    return rr.ravel(), ss.ravel()


def _nms_rows(scores, rows, window, limit):
    """Indices of up to ``limit`` row-local maxima of ``scores`` (best first), ``window``
    apart."""
    order = np.argsort(-scores, kind='stable')
    order = order[scores[order] > 0]
    kept = []
    free = np.ones(len(rows), bool)
    for i in order:
        if free[i]:
            kept.append(int(i))
            if len(kept) >= limit:
                break
            free &= np.abs(rows - rows[i]) >= window
    return kept


def detect_improved(grey, blur_sigma=1.0, candidates=10, max_tilt_deg=20.0,
                    region_width=80, coarse_width=40, coarse_band=0.15,
                    fine_bands=(0.08, 0.04),
                    global_weight=0.5, window=0.06, refine_band=0.015, column_step=4,
                    two_phase=True, prior=None, prior_sigma=0.05, min_inliers=0.3,
                    return_candidates=False):
    """Improved horizon: the interface between two homogeneous regions, then a sub-pixel edge.

    Parameters
    ----------
    grey : (H, W) uint8 ndarray
        The PSI (mono8).
    blur_sigma : float
        Gaussian blur before the gradient and the region statistics, px (1.0).
    candidates : int
        Row-separated local maxima of the coarse interface score kept as candidates (10).
    max_tilt_deg : float
        Largest horizon tilt searched (20 degrees).
    region_width, coarse_width : int
        Widths of the small images (area-averaged) on which lines are searched finely
        (80 px) and coarsely (40 px).
    coarse_band, fine_bands : float
        Band heights of ``interface_score`` as fractions of the image height: a coarse
        search over all rows and tilts (0.15, with the whole regions' variances), then
        local searches with narrower bands (0.08, 0.04) around the best.
    global_weight : float
        ``interface_score``'s weight of the whole regions in the coarse search (0.5).
    window : float
        Half-height of the local searches, fraction of the height (0.06).
    refine_band : float
        Half-height of the sub-pixel edge search around the line, fraction of the height
        (plus 2 px).
    column_step : int
        Columns sampled by the edge refinement, px.
    two_phase : bool
        Place the line at the boundary within the transition (``refine_two_phase``, one
        pass across the band around the steepest-gradient line) rather than at the
        steepest gradient (True).
    prior : (float, float, float) or None
        (row at the centre column, slope, confidence) of the previous horizon: candidate
        scores are multiplied by (1 - c) + c exp(-d^2 / 2), d = row distance / (prior_sigma
        H), c = 0.8 confidence (temporal consistency; the search stays global, so a wrong
        prior cannot lock the detector).
    prior_sigma : float
        Width of the prior, fraction of the height (0.05).
    min_inliers : float
        Least share of sampled columns that must carry an inlier edge point (0.3).
    return_candidates : bool
        Also return the candidates as a list of (centre_row, slope, score) in pixels.

    Returns
    -------
    HorizonResult
        The robust sub-pixel line; ``edge_points`` are the inlier edge points and
        ``ellipse`` / ``horizon_measure`` their moment ellipse and HM (4.17 to 4.21).
        Confidence = (1 - runner-up score / best score) (how distinct the interface is)
        times the inlier share.  Not found for flat images or when the refinement finds too
        few edge points.

    Notes
    -----
    Step 1 (coarse): lines over all rows and tilts on the small image, scored by
    ``interface_score`` with a wide band.  Step 2 (fine): two local searches with narrower
    bands.  Step 3: in every sampled column, the peak of the vertical gradient of the same
    sign as the interface step within the band, parabolic sub-pixel peak, then a Tukey
    biweight line fit (robust to boats, waves and clutter on the line), done twice with a
    halved band.  Step 4: per column, the two-phase regression break within the band
    (where the sky's ramp ends and the sea begins under haze), Tukey fit again.
    """
    grey = _check_grey(grey)
    H, W = grey.shape
    none = HorizonResult.none(W, H, 'improved')
    f = max(1, int(W // region_width))
    # Area averaging over f x f pixels low-passes the small image already; the Gaussian of
    # step 2 is needed only where the edge is refined (below), and only there it is paid.
    if f == 1:
        small = cv2.GaussianBlur(grey, (0, 0), blur_sigma) if blur_sigma > 0 else grey
    else:
        small = cv2.resize(grey, (W // f, H // f), interpolation=cv2.INTER_AREA)
    hs, ws = small.shape
    if hs < 8 or float(small.std()) < 0.5:
        return (none, []) if return_candidates else none
    s1, s2 = _column_sums(small)
    sy, sx = H / float(hs), W / float(ws)
    tilt = math.tan(math.radians(max_tilt_deg))
    # Step 1: coarse search on a smaller image, one tilt step = one row across its width.
    fc = max(1, int(ws // coarse_width))
    coarse = small if fc == 1 else cv2.resize(small, (ws // fc, hs // fc),
                                              interpolation=cv2.INTER_AREA)
    hc, wc = coarse.shape
    c1, c2 = _column_sums(coarse)
    n_slopes = max(1, int(round(tilt * wc)))
    slopes = np.arange(-n_slopes, n_slopes + 1) / float(wc)
    rows = np.arange(1.0, hc)
    rr, ss = _grid(rows, slopes)
    score, _ = interface_score(c1, c2, _line_rows(rr, ss, wc), coarse_band * hc,
                               global_weight)
    score = score.reshape(len(rows), len(slopes))
    best_slope = score.argmax(axis=1)
    row_score = score[np.arange(len(rows)), best_slope]
    keep = _nms_rows(row_score, rows, max(1.0, window * hc), max(1, int(candidates)))
    if not keep:
        return (none, []) if return_candidates else none
    # Candidates in the fine image's rows (slopes are rows per column, the same at any scale
    # when both axes shrink alike).
    rc = hs / float(hc)
    cand_rows = rows[keep] * rc
    cand_slopes = slopes[best_slope[keep]] * rc / (ws / float(wc))
    cand_scores = row_score[keep].copy()
    if prior is not None:
        p_row, p_slope, p_conf = prior
        c = 0.8 * float(np.clip(p_conf, 0.0, 1.0))
        # Candidate rows in full-resolution pixels at the centre column.
        d = (cand_rows * sy - 0.5 - p_row) / (prior_sigma * H)
        cand_scores = cand_scores * ((1.0 - c) + c * np.exp(-0.5 * d * d))
    order = np.argsort(-cand_scores, kind='stable')
    best = int(order[0])
    distinct = 1.0 - (cand_scores[order[1]] / cand_scores[best] if len(order) > 1 else 0.0)
    r, slope = float(cand_rows[best]), float(cand_slopes[best])
    # Step 2: local searches with narrower bands.
    step = 0.0
    for band in fine_bands:
        rows2 = np.arange(max(1.0, r - window * hs), min(hs - 1.0, r + window * hs) + 1e-9,
                          0.5)
        slopes2 = slope + np.arange(-3, 4) / (2.0 * ws)   # half-row steps across the width
        slopes2 = np.unique(np.clip(slopes2, -tilt, tilt))
        rr, ss = _grid(rows2, slopes2)
        sc, st = interface_score(s1, s2, _line_rows(rr, ss, ws), band * hs)
        k = int(np.argmax(sc))
        r, slope, step = float(rr[k]), float(ss[k]), float(st[k])
    if step == 0.0:
        return (none, []) if return_candidates else none
    # Back to full-resolution pixels: small row r is the boundary between full rows.
    centre_row = r * sy - 0.5
    full_slope = slope * sy / sx
    intercept = centre_row - full_slope * (W - 1) / 2.0
    # Step 3: sub-pixel edge and robust line.
    sign = 1.0 if step > 0 else -1.0
    band_px = refine_band * H + 2.0
    band0 = band_px
    # Blur and gradient only in the rows the refinement can reach: the band around the
    # line, which moves by less than the band itself.
    ends = intercept + full_slope * np.array([0.0, W - 1.0])
    top = int(max(0, math.floor(ends.min() - 2 * band0) - 3))
    bottom = int(min(H, math.ceil(ends.max() + 2 * band0) + 4))
    pad = int(math.ceil(3 * blur_sigma)) + 1
    top_p, bottom_p = max(0, top - pad), min(H, bottom + pad)
    crop = grey[top_p:bottom_p].astype(np.float32)
    if blur_sigma > 0:
        crop = cv2.GaussianBlur(crop, (0, 0), blur_sigma)
    blurred = np.zeros((H, W), np.float32)
    blurred[top:bottom] = crop[top - top_p:bottom - top_p]
    gy = np.zeros((H, W), np.float32)
    gy[top:bottom] = cv2.Sobel(crop, cv2.CV_32F, 0, 1, ksize=3)[top - top_p:bottom - top_p]
    xs = ys = np.zeros(0)
    inliers_share = 0.0
    # With the two-phase step to follow, one gradient pass is enough to centre its band.
    for _ in range(1 if two_phase else 2):
        ex, ey, _strength = refine_edge(gy, intercept, full_slope, sign, band_px, column_step)
        fit = _tukey_line(ex, ey) if len(ex) >= 4 else None
        if fit is None or abs(fit[1]) > tilt:
            break
        intercept, full_slope, inl = fit
        xs, ys = ex[inl], ey[inl]
        inliers_share = len(xs) / float(len(np.arange(0, W, column_step)))
        band_px = max(2.0, band_px / 2.0)
    if two_phase and inliers_share >= min_inliers:
        # Step 4: the boundary within the transition (see refine_two_phase), one pass
        # across the band centred on the steepest-gradient line.
        bx, by, _gain = refine_two_phase(blurred, intercept, full_slope, band0, column_step)
        fit = _tukey_line(bx, by) if len(bx) >= 4 else None
        if fit is not None and abs(fit[1]) <= tilt and fit[2].mean() >= 0.5:
            intercept, full_slope, inl = fit
            xs, ys = bx[inl], by[inl]
    cands = [(cr * sy - 0.5, cs * sy / sx, float(sc_))
             for cr, cs, sc_ in zip(cand_rows, cand_slopes, cand_scores)]
    if inliers_share < min_inliers:
        return (none, cands) if return_candidates else none
    m = moment_ellipse(xs, ys, 'principal')
    result = HorizonResult(
        True, line_points(intercept, full_slope, W), float(math.atan(full_slope)),
        float(np.clip(distinct * inliers_share, 0.0, 1.0)), W, H,
        np.stack([xs, ys], axis=1), (m.cx, m.cy, m.a, m.b, m.theta),
        float(m.horizon_measure), 'improved')
    return (result, cands) if return_candidates else result


def detect_horizon(grey, variant='improved', blur_sigma=1.0, candidates=10, **kwargs):
    """Detect the horizon in one image (no temporal state); see ``HorizonDetector``.

    Parameters
    ----------
    grey : (H, W) uint8 ndarray
        The PSI (mono8).
    variant : {'improved', 'faithful'}
        Detector variant.
    blur_sigma, candidates : float, int
        Algorithm 2's blur and candidate count.
    **kwargs
        Passed to ``detect_improved`` or ``detect_faithful``.

    Raises
    ------
    ValueError
        Unknown variant, or an image that is not (H, W) uint8 of at least 8 x 8.
    """
    if variant == 'improved':
        return detect_improved(grey, blur_sigma=blur_sigma, candidates=candidates, **kwargs)
    if variant == 'faithful':
        return detect_faithful(grey, blur_sigma=blur_sigma, candidates=candidates, **kwargs)
    raise ValueError(f'unknown horizon variant {variant!r} (one of {", ".join(VARIANTS)})')


class HorizonDetector:
    """Horizon detector with temporal state (the improved variant uses the last horizon).

    Parameters
    ----------
    variant : {'improved', 'faithful'}
        ``'faithful'`` is Algorithm 2 as written and keeps no state.
    blur_sigma : float
        Gaussian standard deviation, px (1.0).
    candidates : int
        Candidate count (10).
    temporal : bool
        Use the previous horizon as a prior (improved variant only; True).
    **kwargs
        More parameters of ``detect_improved`` / ``detect_faithful``.
    """

    def __init__(self, variant='improved', blur_sigma=1.0, candidates=10, temporal=True,
                 **kwargs):
        if variant not in VARIANTS:
            raise ValueError(f'unknown horizon variant {variant!r} (one of '
                             f'{", ".join(VARIANTS)})')
        if not blur_sigma >= 0:
            raise ValueError(f'blur_sigma must be >= 0, got {blur_sigma}')
        if int(candidates) < 1:
            raise ValueError(f'candidates must be >= 1, got {candidates}')
        self.variant = variant
        self.blur_sigma = float(blur_sigma)
        self.candidates = int(candidates)
        self.temporal = bool(temporal)
        self.kwargs = kwargs
        self._last = None

    def reset(self):
        """Forget the previous horizon (a new sequence, or a camera that moved)."""
        self._last = None

    def detect(self, grey):
        """Detect the horizon in the next frame of a sequence; returns a HorizonResult."""
        grey = _check_grey(grey)
        if self.variant == 'faithful':
            return detect_faithful(grey, self.blur_sigma, self.candidates, **self.kwargs)
        prior = None
        if self.temporal and self._last is not None and self._last[3] == grey.shape:
            prior = self._last[:3]
        result = detect_improved(grey, blur_sigma=self.blur_sigma, candidates=self.candidates,
                                 prior=prior, **self.kwargs)
        if result.found:
            self._last = (result.centre_row(), math.tan(result.angle_rad), result.confidence,
                          grey.shape)
        elif self._last is not None:
            # Fade the prior while the horizon is lost, so an old one cannot hold on.
            row, slope, conf, shape = self._last
            self._last = (row, slope, conf * 0.5, shape) if conf > 0.05 else None
        return result


def refine_two_phase(image, intercept, slope, band_px, column_step=4, min_side=3):
    """Sub-pixel boundary per column by two-phase linear regression (a change point).

    Parameters
    ----------
    image : (H, W) float ndarray
        The (blurred) grey image.
    intercept, slope : float
        The line row = intercept + slope column around which to search.
    band_px : float
        Half-height of the profile taken across the line, rows.
    column_step : int
        Columns sampled every ``column_step`` px (each profile averages 3 columns).
    min_side : int
        Least number of rows on each side of a break.

    Returns
    -------
    (xs, ys, gains) : three (N,) ndarrays
        Column, row of the break between the two regions (between pixel rows, sub-pixel by
        a parabola through the residuals), and how much the break explains: 1 - SSE(two
        lines) / SSE(one line).

    Notes
    -----
    Each side of the horizon is modelled as its own straight intensity ramp along the
    column (sky brightening towards a hazy horizon, the sea's plateau), and the break that
    minimises the summed squared residuals of the two least-squares lines is the
    boundary.  For a clean step it is the step itself; for a haze ramp ending at the sea it
    is the ramp's end, where the sea begins, whereas the gradient peak would lie halfway up
    the ramp.
    """
    h, w = image.shape
    half = max(int(math.ceil(band_px)), min_side + 1)
    xs = np.arange(1, w - 1, column_step)
    centre = intercept + slope * xs
    r0 = np.rint(centre).astype(np.intp) - half
    offsets = np.arange(2 * half + 1)
    rows = r0[:, None] + offsets[None, :]
    valid = (rows[:, 0] >= 0) & (rows[:, -1] < h)
    xs, rows, r0 = xs[valid], rows[valid], r0[valid]
    if len(xs) == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    prof = (image[rows, xs[:, None] - 1] + image[rows, xs[:, None]]
            + image[rows, xs[:, None] + 1]) / 3.0
    n_rows = prof.shape[1]
    t = offsets.astype(np.float64)
    zero = np.zeros((len(xs), 1))

    def prefix(v):
        return np.concatenate([zero, np.cumsum(v, axis=1)], axis=1)

    sy, syy, sty = prefix(prof), prefix(prof * prof), prefix(prof * t[None, :])
    st = np.concatenate([[0.0], np.cumsum(t)])
    stt = np.concatenate([[0.0], np.cumsum(t * t)])

    def sse(a, b):
        """Residual sum of squares of the line fit to band rows [a, b) (arrays allowed)."""
        n = (b - a).astype(np.float64)
        Sy, Syy, Sty = sy[:, b] - sy[:, a], syy[:, b] - syy[:, a], sty[:, b] - sty[:, a]
        St, Stt = st[b] - st[a], stt[b] - stt[a]
        var_t = Stt - St * St / n
        cov = Sty - St * Sy / n
        return np.maximum(Syy - Sy * Sy / n - cov * cov / var_t, 0.0)

    ks = np.arange(min_side, n_rows - min_side + 1)
    first, last = np.zeros_like(ks), np.full_like(ks, n_rows)
    cost = sse(first, ks) + sse(ks, last)
    total = sse(np.array([0]), np.array([n_rows]))[:, 0]
    j = np.argmin(cost, axis=1)
    best = cost[np.arange(len(xs)), j]
    # Parabolic sub-pixel minimum of the cost over the break index.
    jm, jp = np.clip(j - 1, 0, len(ks) - 1), np.clip(j + 1, 0, len(ks) - 1)
    cm, cp = cost[np.arange(len(xs)), jm], cost[np.arange(len(xs)), jp]
    denom = cm - 2 * best + cp
    with np.errstate(invalid='ignore', divide='ignore'):
        delta = np.where((denom > 0) & (jm != j) & (jp != j), 0.5 * (cm - cp) / denom, 0.0)
    delta = np.clip(np.nan_to_num(delta), -0.5, 0.5)
    # Break k lies between band rows k - 1 and k: image row r0 + k - 0.5.
    ys = r0 + ks[j] + delta - 0.5
    with np.errstate(invalid='ignore', divide='ignore'):
        gains = np.where(total > 0, 1.0 - best / total, 0.0)
    return xs.astype(float), ys.astype(float), gains
