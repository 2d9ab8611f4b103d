"""The horizon as the interface between two homogeneous regions, then a sub-pixel edge.

The idea of the thesis's Algorithm 2 (the horizon is the interface edge between two
homogeneous regions, found from global statistics), measured on the regions themselves:

1. candidates are lines, not components: every row and tilt (up to ``max_tilt_deg``) of a
   small area-averaged copy is scored by Fisher's criterion between the bands above and
   below the line, plus the variances of the whole regions (``interface_score``, O(W) per
   line with column cumulative sums), and the ``candidates`` best row-separated lines are
   kept; a long wave crest has sea on both sides and scores low, the faint sea/sky line
   high, where the Horizon Measure (which grows with length squared) prefers the crest;
2. local searches with narrower bands refine the best candidate;
3. sub-pixel edge: in every sampled column the peak of the vertical gradient of the
   interface's sign (parabolic fit), a Tukey biweight line fit (robust to boats and clutter
   on the line);
4. the boundary within the transition: a two-phase regression break per column
   (``refine_two_phase``: under haze the sky brightens in a ramp down to the sea, and the
   horizon is where the ramp ends, not its steepest point), Tukey fit again;
5. temporal consistency (``prior``): the last horizon reweights the candidates (a prior,
   not a window: a wrong prior cannot lock on).

The chosen edge points and their moment ellipse (eqs. 4.17 to 4.21) are kept for drawing.
docs/decisions/0001-horizon-interface-search.md says why each step replaced Algorithm 2's.

Pure numpy/OpenCV: no ROS, no clock.
"""

from __future__ import annotations

import functools
import math
from typing import List
from typing import NamedTuple
from typing import Optional
from typing import Tuple

import cv2
import numpy as np
from numpy.typing import ArrayLike

from watercraft_vision.core.horizon.moments import moment_ellipse
from watercraft_vision.core.horizon.params import HorizonParams
from watercraft_vision.core.horizon.result import HorizonResult
from watercraft_vision.core.horizon.result import line_points
from watercraft_vision.core.images import require_grey
from watercraft_vision.core.stats import median

IMPROVED = HorizonParams.improved()
MIN_SIZE_PX = 8
# The prior's weight at full confidence: below 1, so a candidate far from the last horizon
# keeps a fifth of its score and a clearly better interface still wins.
PRIOR_WEIGHT = 0.8

Prior = Tuple[float, float]


def _column_sums(img: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Cumulative column sums of img and img^2, with a zero row on top ((H+1, W) each)."""
    f = img.astype(np.float64)
    s1 = np.zeros((f.shape[0] + 1, f.shape[1]))
    s2 = np.zeros_like(s1)
    np.cumsum(f, axis=0, out=s1[1:])
    np.cumsum(f * f, axis=0, out=s2[1:])
    return s1, s2


def _tukey_line(xs: np.ndarray, ys: np.ndarray, c: float = 4.685, iterations: int = 4,
                scale_floor: float = 0.5) -> Optional[Tuple[float, float, np.ndarray]]:
    """Robust line y = a + b x by iteratively reweighted least squares (Tukey biweight).

    ``c`` is the biweight's tuning constant (4.685: 95 % efficiency at Gaussian noise), in
    units of the residuals' robust scale 1.4826 MAD, at least ``scale_floor`` px.  Returns
    (a, b, inlier mask) or None when the points do not determine a line.
    """
    xs = np.asarray(xs, float)
    ys = np.asarray(ys, float)
    if len(xs) < 2 or np.ptp(xs) == 0:
        return None
    # Every point starts with weight 1, and the scale is taken over all of them.
    w = np.ones_like(xs)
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
        scale = max(1.4826 * median(np.abs(res)), scale_floor)
        u = res / (c * scale)
        w = np.where(np.abs(u) < 1, (1 - u * u) ** 2, 0.0)
    inliers = w > 0
    return float(a), float(b), inliers


def _at(image: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``image[rows, cols]`` for integer indices inside the image (broadcast together).

    From a contiguous image, one gather at the flat indices rows * W + cols: the same
    values, for about a quarter of the cost of numpy's two-index fancy indexing.
    """
    if not image.flags.c_contiguous:
        return image[rows, cols]
    return np.take(image.ravel(), rows * image.shape[1] + cols)


def refine_edge(gy: np.ndarray, intercept: float, slope: float, sign: float, band_px: float,
                column_step: int = 4) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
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

    Returns
    -------
    (xs, ys, strengths) : three (N,) ndarrays
        Column, sub-pixel row (parabolic fit through the peak and its neighbours) and the
        peak's signed gradient (only positive peaks are kept).
    """
    h, w = gy.shape
    xs = np.arange(0, w, column_step)
    centre = intercept + slope * xs
    half = max(int(math.ceil(band_px)), 2)
    offsets = np.arange(-half, half + 1)
    rows = np.rint(centre)[:, None].astype(np.intp) + offsets[None, :]
    valid = (rows >= 1) & (rows < h - 1)
    rows_c = np.clip(rows, 1, h - 2)
    vals = sign * _at(gy, rows_c, xs[:, None])
    vals = np.where(valid, vals, -np.inf)
    k = np.argmax(vals, axis=1)
    peak = vals[np.arange(len(xs)), k]
    r0 = rows_c[np.arange(len(xs)), k]
    up = sign * _at(gy, r0 - 1, xs)
    down = sign * _at(gy, r0 + 1, xs)
    denom = up - 2 * peak + down
    # Divided only where the parabola opens downward (0 elsewhere): no division by zero
    # to silence, so no error-state context per call.
    delta = np.divide(0.5 * (up - down), denom, out=np.zeros_like(denom), where=denom < 0)
    delta = np.clip(np.nan_to_num(delta), -0.5, 0.5)
    keep = np.isfinite(peak) & (peak > 0.0)
    return xs[keep].astype(float), (r0 + delta)[keep].astype(float), peak[keep]


def _mean_var(n: np.ndarray, t1: np.ndarray,
              t2: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    n = np.maximum(n, 1.0)     # empty bands are scored 0 by the caller
    m = t1 / n
    return m, np.maximum(t2 / n - m * m, 0.0)


def interface_score(s1: np.ndarray, s2: np.ndarray, rows: np.ndarray, band_px: float,
                    global_weight: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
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
    return band_scores(s1, s2, line_bands(rows, s1.shape[0] - 1, band_px), global_weight)


class LineBands(NamedTuple):
    """Where the bands of K lines lie in (H + 1, W) column sums (``line_bands``).

    Attributes
    ----------
    flat : three (K, W) intp ndarrays
        Flat indices into the column sums of the rows r - d, r and r + d (clipped to the
        image) at every column: the bands' ends.
    above, below : (K,) float ndarrays
        Pixels in the band above and in the band below each line.
    region_above : (K,) float ndarray
        Pixels above each line (to the image's top edge).
    ok : (K,) bool ndarray
        Lines whose bands lie more than half inside the image.
    height, width : int
        H and W of the image.
    distinct : ((U, W) intp ndarray, (3, K) intp ndarray) or None
        The different rows of ``flat`` and the place of each of its rows among them
        (``with_distinct_rows``), or None.
    """

    flat: tuple
    above: np.ndarray
    below: np.ndarray
    region_above: np.ndarray
    ok: np.ndarray
    height: int
    width: int
    distinct: Optional[tuple] = None


def line_bands(rows: np.ndarray, height: int, band_px: float) -> LineBands:
    """The bands ``interface_score`` compares, from the lines' geometry alone.

    Nothing here depends on the image: a search over a fixed grid of lines (the coarse
    one) works this out once per image size (``_coarse_search``) and pays per frame only
    for reading the column sums.
    """
    # Rounded to the nearest row (negative rows are clipped to 0 below anyway).
    r = (np.asarray(rows) + 0.5).astype(np.intp)
    width = r.shape[1]
    h = int(height)
    d = max(1, int(band_px))

    def clipped(x):
        np.maximum(x, 0, out=x)
        return np.minimum(x, h, out=x)

    # Column sums at the rows r - d, r and r + d (clipped to the image) give both bands.
    lo, mid, hi = clipped(r - d), clipped(r.copy()), clipped(r + d)
    cols = np.arange(width)[None, :]
    na = (mid - lo).sum(axis=1).astype(np.float64)
    nb = (hi - mid).sum(axis=1).astype(np.float64)
    ok = (na > 0.5 * d * width) & (nb > 0.5 * d * width)
    return LineBands(tuple(x * width + cols for x in (lo, mid, hi)), na, nb,
                     mid.sum(axis=1).astype(np.float64), ok, h, width)


def with_distinct_rows(bands: LineBands) -> LineBands:
    """``bands`` with the different rows of its flat indices (``LineBands.distinct``).

    On a fixed grid of lines a band's end row is often another line's: the row r + d of
    the line at row r is the row r of the line d rows lower, and the image's edges clip
    many alike.  The coarse grid (every row, every slope) has fewer than half as many
    different index rows as band ends, so its sums gather each once.
    """
    unique, inverse = np.unique(np.concatenate(bands.flat), axis=0, return_inverse=True)
    return bands._replace(distinct=(unique, inverse.reshape(len(bands.flat), -1)))


def band_scores(s1: np.ndarray, s2: np.ndarray, bands: LineBands,
                global_weight: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
    """``interface_score`` of lines whose ``line_bands`` are known already."""
    f1, f2 = s1.ravel(), s2.ravel()
    g1, g2 = [], []
    for flat in bands.flat:
        g1.append(np.take(f1, flat).sum(axis=1))
        g2.append(np.take(f2, flat).sum(axis=1))
    return _scores_of_sums(g1, g2, (s1[bands.height].sum(), s2[bands.height].sum()), bands,
                           global_weight)


def _packed_sums(s1: np.ndarray, s2: np.ndarray) -> np.ndarray:
    """The column sums of an integer image and of its square as one complex array (s1 the
    real, s2 the imaginary part), for ``_integer_band_scores``."""
    packed = np.empty(s1.shape, np.complex128)
    packed.real = s1
    packed.imag = s2
    return packed


def _integer_band_scores(packed: np.ndarray, bands: LineBands,
                         global_weight: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
    """``band_scores`` of the column sums of an integer image (a uint8 frame), packed by
    ``_packed_sums``: one gather per band end reads both sums.

    Every sum of such column sums is an integer far below 2^53, so float64 adds it
    exactly in any order: summing the real and imaginary parts of the complex gathers
    gives the very numbers of ``band_scores``' six real gathers, for half of its index
    reads.
    """
    flat_sums = packed.ravel()
    # Summed along rows by numpy, not by a product with ones: a BLAS product runs on
    # OpenBLAS's pool of threads, which in a process that has not been given one thread
    # spin between calls and cost other processes their CPU (the integers add exactly
    # either way).
    if bands.distinct is None:
        g = [np.take(flat_sums, flat).sum(axis=1) for flat in bands.flat]
    else:
        # The same index rows give the same sums: each distinct row is summed once.
        unique, place = bands.distinct
        g = list(np.take(flat_sums, unique).sum(axis=1)[place])
    total = packed[bands.height].sum()
    return _scores_of_sums([x.real for x in g], [x.imag for x in g],
                           (total.real, total.imag), bands, global_weight)


def _scores_of_sums(g1: list, g2: list, totals: Tuple[float, float], bands: LineBands,
                    global_weight: float) -> Tuple[np.ndarray, np.ndarray]:
    """The scores of ``band_scores`` from the column sums of s1 (``g1``) and s2 (``g2``)
    at the lines' rows r - d, r and r + d, and the whole image's sums (``totals``)."""
    na, nb = bands.above, bands.below
    ma, va = _mean_var(na, g1[1] - g1[0], g2[1] - g2[0])
    mb, vb = _mean_var(nb, g1[2] - g1[1], g2[2] - g2[1])
    den = va + vb + 1.0
    if global_weight > 0:
        h, width = bands.height, bands.width
        n_above = bands.region_above
        n_below = h * width - n_above
        t1, t2 = totals
        v_above = _mean_var(n_above, g1[1], g2[1])[1]
        v_below = _mean_var(n_below, t1 - g1[1], t2 - g2[1])[1]
        den = den + global_weight * (v_above + v_below)
    step = mb - ma
    ok = bands.ok
    return np.where(ok, step * step / den, 0.0), np.where(ok, step, 0.0)


@functools.lru_cache(maxsize=8)
def _coarse_search(height: int, width: int, n_slopes: int, band_px: float):
    """Rows, slopes and ``line_bands`` of the coarse search's lines (every row from 1 and
    every slope step, on a ``height`` x ``width`` image): the same for every frame of a
    size, so made once (read-only)."""
    slopes = np.arange(-n_slopes, n_slopes + 1) / float(width)
    rows = np.arange(1.0, height)
    rr, ss = _grid(rows, slopes)
    bands = with_distinct_rows(line_bands(_line_rows(rr, ss, width), height, band_px))
    for a in (rows, slopes, bands.above, bands.below, bands.region_above, bands.ok,
              *bands.flat, *bands.distinct):
        a.setflags(write=False)
    return rows, slopes, bands


def _line_rows(centre_rows: np.ndarray, slopes: np.ndarray, width: int) -> np.ndarray:
    """(K, width) rows of lines given their row at the centre column and their slopes."""
    cols = np.arange(width) - (width - 1) / 2.0
    return centre_rows[:, None] + slopes[:, None] * cols[None, :]


def _grid(rows: np.ndarray, slopes: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    rr, ss = np.meshgrid(rows, slopes, indexing='ij')
    return rr.ravel(), ss.ravel()


def _nms_rows(scores: np.ndarray, rows: np.ndarray, window: float, limit: int) -> List[int]:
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


def detect_improved(grey: ArrayLike, params: HorizonParams = IMPROVED, *,
                    prior: Optional[Prior] = None) -> HorizonResult:
    """Improved horizon: the interface between two homogeneous regions, then a sub-pixel edge.

    Parameters
    ----------
    grey : (H, W) uint8 ndarray
        The PSI (mono8), at least 8 x 8.
    params : HorizonParams
        The improved variant's fields (``HorizonParams`` documents each); ``variant`` and
        ``temporal`` are not used here.
    prior : (float, float) or None
        (row at the centre column in px, confidence) of the previous horizon: candidate
        scores are multiplied by (1 - c) + c exp(-d^2 / 2), d = row distance /
        (prior_sigma H), c = 0.8 confidence (temporal consistency; the search stays global,
        so a wrong prior cannot lock the detector).

    Returns
    -------
    HorizonResult
        The robust sub-pixel line; ``edge_points`` are the inlier edge points and
        ``ellipse`` / ``horizon_measure`` their moment ellipse and HM (eqs. 4.17 to 4.21,
        principal-axis convention).  Confidence = (1 - runner-up score / best score) (how
        distinct the interface is) times the inlier share.  Not found for flat images or
        when the refinement finds too few edge points.  ``variant`` 'improved'.

    Raises
    ------
    ValueError
        An image that is not (H, W) uint8 of at least 8 x 8.

    Notes
    -----
    Step 1 (coarse): lines over all rows and tilts on the small image, scored by
    ``interface_score`` with a wide band.  Step 2 (fine): local searches with the narrower
    ``fine_bands``.  Step 3: in every sampled column, the peak of the vertical gradient of
    the same sign as the interface step within the band, parabolic sub-pixel peak, then a
    Tukey biweight line fit (robust to boats, waves and clutter on the line), done twice
    with a halved band (once when step 4 follows).  Step 4: per column, the two-phase
    regression break within the band (where the sky's ramp ends and the sea begins under
    haze), Tukey fit again.
    """
    blur_sigma, candidates = params.blur_sigma, params.candidates
    window, column_step = params.window, params.column_step
    grey = require_grey(grey, user='the horizon detector', min_size=MIN_SIZE_PX)
    H, W = grey.shape
    f = max(1, int(W // params.region_width))
    # Area averaging over f x f pixels low-passes the small image already; the Gaussian of
    # step 2 is needed only where the edge is refined (below), and only there it is paid.
    if f == 1:
        small = cv2.GaussianBlur(grey, (0, 0), blur_sigma) if blur_sigma > 0 else grey
    else:
        small = cv2.resize(grey, (W // f, H // f), interpolation=cv2.INTER_AREA)
    hs, ws = small.shape
    if hs < 8 or float(small.std()) < 0.5:
        return HorizonResult.none(W, H, 'improved')
    packed = _packed_sums(*_column_sums(small))
    sy, sx = H / float(hs), W / float(ws)
    tilt = math.tan(math.radians(params.max_tilt_deg))
    # Step 1: coarse search on a smaller image, one tilt step = one row across its width.
    fc = max(1, int(ws // params.coarse_width))
    coarse = small if fc == 1 else cv2.resize(small, (ws // fc, hs // fc),
                                              interpolation=cv2.INTER_AREA)
    hc, wc = coarse.shape
    coarse_sums = _packed_sums(*_column_sums(coarse))
    n_slopes = max(1, int(round(tilt * wc)))
    rows, slopes, bands = _coarse_search(hc, wc, n_slopes, params.coarse_band * hc)
    score, _ = _integer_band_scores(coarse_sums, bands, params.global_weight)
    score = score.reshape(len(rows), len(slopes))
    best_slope = score.argmax(axis=1)
    row_score = score[np.arange(len(rows)), best_slope]
    keep = _nms_rows(row_score, rows, max(1.0, window * hc), max(1, int(candidates)))
    if not keep:
        return HorizonResult.none(W, H, 'improved')
    # Candidates in the fine image's rows (slopes are rows per column, the same at any scale
    # when both axes shrink alike).
    rc = hs / float(hc)
    cand_rows = rows[keep] * rc
    cand_slopes = slopes[best_slope[keep]] * rc / (ws / float(wc))
    cand_scores = row_score[keep].copy()
    if prior is not None:
        p_row, p_conf = prior
        c = PRIOR_WEIGHT * float(min(max(p_conf, 0.0), 1.0))
        # Candidate rows in full-resolution pixels at the centre column.
        d = (cand_rows * sy - 0.5 - p_row) / (params.prior_sigma * H)
        cand_scores = cand_scores * ((1.0 - c) + c * np.exp(-0.5 * d * d))
    order = np.argsort(-cand_scores, kind='stable')
    best = int(order[0])
    distinct = 1.0 - (cand_scores[order[1]] / cand_scores[best] if len(order) > 1 else 0.0)
    r, slope = float(cand_rows[best]), float(cand_slopes[best])
    # Step 2: local searches with narrower bands.
    step = 0.0
    for band in params.fine_bands:
        rows2 = np.arange(max(1.0, r - window * hs), min(hs - 1.0, r + window * hs) + 1e-9,
                          0.5)
        slopes2 = slope + np.arange(-3, 4) / (2.0 * ws)   # half-row steps across the width
        slopes2 = np.unique(np.clip(slopes2, -tilt, tilt))
        rr, ss = _grid(rows2, slopes2)
        sc, st = _integer_band_scores(packed, line_bands(_line_rows(rr, ss, ws), hs, band * hs))
        k = int(np.argmax(sc))
        r, slope, step = float(rr[k]), float(ss[k]), float(st[k])
    if step == 0.0:
        return HorizonResult.none(W, H, 'improved')
    # Back to full-resolution pixels: small row r is the boundary between full rows.
    centre_row = r * sy - 0.5
    full_slope = slope * sy / sx
    intercept = centre_row - full_slope * (W - 1) / 2.0
    # Step 3: sub-pixel edge and robust line.
    sign = 1.0 if step > 0 else -1.0
    band_px = params.refine_band * H + 2.0
    band0 = band_px
    # Blur and gradient only in the rows the refinement can reach: the band around the
    # line, which moves by less than the band itself.
    ends = (intercept + full_slope * 0.0, intercept + full_slope * (W - 1.0))
    top = int(max(0, math.floor(min(ends) - 2 * band0) - 3))
    bottom = int(min(H, math.ceil(max(ends) + 2 * band0) + 4))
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
    for _ in range(1 if params.two_phase else 2):
        ex, ey, _strength = refine_edge(gy, intercept, full_slope, sign, band_px, column_step)
        fit = _tukey_line(ex, ey) if len(ex) >= 4 else None
        if fit is None or abs(fit[1]) > tilt:
            break
        intercept, full_slope, inl = fit
        xs, ys = ex[inl], ey[inl]
        inliers_share = len(xs) / float(len(np.arange(0, W, column_step)))
        band_px = max(2.0, band_px / 2.0)
    if params.two_phase and inliers_share >= params.min_inliers:
        # Step 4: the boundary within the transition (see refine_two_phase), one pass
        # across the band centred on the steepest-gradient line.
        bx, by, _gain = refine_two_phase(blurred, intercept, full_slope, band0, column_step)
        fit = _tukey_line(bx, by) if len(bx) >= 4 else None
        if fit is not None and abs(fit[1]) <= tilt and fit[2].mean() >= 0.5:
            intercept, full_slope, inl = fit
            xs, ys = bx[inl], by[inl]
    if inliers_share < params.min_inliers:
        return HorizonResult.none(W, H, 'improved')
    m = moment_ellipse(xs, ys, 'principal')
    result = HorizonResult(
        True, line_points(intercept, full_slope, W), float(math.atan(full_slope)),
        float(np.clip(distinct * inliers_share, 0.0, 1.0)), W, H,
        np.stack([xs, ys], axis=1), (m.cx, m.cy, m.a, m.b, m.theta),
        float(m.horizon_measure), 'improved')
    return result


def refine_two_phase(image: np.ndarray, intercept: float, slope: float, band_px: float,
                     column_step: int = 4,
                     min_side: int = 3) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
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
    prof = (_at(image, rows, xs[:, None] - 1) + _at(image, rows, xs[:, None])
            + _at(image, rows, xs[:, None] + 1)) / 3.0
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
    delta = np.divide(0.5 * (cm - cp), denom, out=np.zeros_like(denom),
                      where=(denom > 0) & (jm != j) & (jp != j))
    delta = np.clip(np.nan_to_num(delta), -0.5, 0.5)
    # Break k lies between band rows k - 1 and k: image row r0 + k - 0.5.
    ys = r0 + ks[j] + delta - 0.5
    explained = np.divide(best, total, out=np.zeros_like(total), where=total > 0)
    gains = np.where(total > 0, 1.0 - explained, 0.0)
    return xs.astype(float), ys.astype(float), gains
