"""Otsu's threshold across the scale-space of the gradient magnitude (thesis chapter 5).

Pure core (numpy and OpenCV).  The gradient magnitude of the grey image is blurred with
Gaussians of increasing scale ``t`` (the variance, pixels^2; standard deviation sqrt(t)); at
each scale the histogram of the blurred values inside a mask (the water below the horizon)
gives Otsu's threshold (OT).  The OT trace against scale decreases monotonically for a
continuous texture (maximum principle, Theorem 10) and rises for a while when the region
holds a foreground/background interface (Theorem 9), because the blurred gradient of a step
is a Gaussian whose values are bimodal and extremely unbalanced (Theorems 1 to 4): the edge
is an outlier and Otsu's threshold follows outliers.

Discretisation.  Blurring uses the *discrete* Gaussian kernel T(n; t) = exp(-t) I_n(t)
(Lindeberg's discrete scale-space), whose variance is exactly ``t`` and which obeys the
semigroup property T(t1) * T(t2) = T(t1 + t2) exactly on the pixel grid.  A sampled
continuous Gaussian does neither below sigma ~ 0.7 (at t = 0.1 its variance is 0.013), so
the straightforward sweep and the incremental one would disagree exactly where the thesis's
0.1 steps live.

Error bound (Theorem 5).  Values are histogrammed in ``bins`` bins over ``value_range``
(default: 0 to the largest gradient inside the mask at scale 0, kept for every scale; by the
maximum principle no blurred value exceeds it).  Two values in one bin are indistinguishable,
so the error bound is one bin width, e = (hi - lo) / bins.  A step of height A (gradient
units) keeps its peak A / sqrt(2 pi t) above e, i.e. stays detectable, for scales
t <= A^2 / (2 pi e^2) (the scale life, eq. 5.35), and its interface class has the half-width
delta(t) = sqrt(-t ln(2 pi t e^2 / A^2)) (eq. 5.36).  More bins or a narrower range lower e
and lengthen the scale life; they also make the trace noisier (fewer samples per bin).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Optional
from typing import Sequence
from typing import Tuple

import cv2
import numpy as np
from numpy.typing import ArrayLike

from watercraft_vision.core.images import require_grey
from watercraft_vision.core.otsu import otsu_split
from watercraft_vision.core.otsu import otsu_split_rows

# The thesis's sweep: t = 0.1 .. 12 in steps of 0.1, 255 bins.
THESIS_SCALES = np.round(np.arange(1, 121) * 0.1, 10)
THESIS_BINS = 255

_KERNEL_TAIL = 1e-5


@dataclass
class SweepResult:
    """The OT trace and the decision taken on it.

    Attributes
    ----------
    scales : (K,) float ndarray
        Scales evaluated (variance t, full-resolution pixels^2), increasing.
    thresholds : (K,) float ndarray
        Otsu's threshold at each scale (gradient units).
    rose : bool
        True when the trace rises somewhere (a discontinuity is present).
    index : int or None
        Index of the upper point of inflection (the maximum that follows the first rise).
    scale, threshold : float or None
        ``scales[index]`` and ``thresholds[index]``; None when the trace never rose.
    bin_width : float
        Histogram bin width, the error bound e of Theorem 5 (gradient units).
    value_range : tuple of float
        Histogram range used.
    """

    scales: np.ndarray
    thresholds: np.ndarray
    rose: bool
    index: int | None
    scale: float | None
    threshold: float | None
    bin_width: float
    value_range: tuple

    @classmethod
    def flat(cls, value_range: Tuple[float, float] = (0.0, 1.0),
             bins: int = THESIS_BINS) -> SweepResult:
        """A sweep that found nothing (empty mask, constant image)."""
        lo, hi = value_range
        return cls(np.zeros(0), np.zeros(0), False, None, None, None, (hi - lo) / bins,
                   (float(lo), float(hi)))


def sobel_magnitude(grey: ArrayLike) -> np.ndarray:
    """Gradient magnitude of a grey image by the 3x3 Sobel operator.

    Parameters
    ----------
    grey : (H, W) ndarray, uint8 or float
        Grey image (the PSI).  Non-finite values are treated as 0.

    Returns
    -------
    (H, W) float32 ndarray
        |grad| in grey levels per pixel (the Sobel responses divided by 8, so a unit ramp
        gives 1).

    Raises
    ------
    ValueError
        When ``grey`` is not (H, W) (or (H, W, 1)) and numeric.
    """
    grey = require_grey(grey, user='sobel_magnitude', dtype=None)
    img = grey.astype(np.float32, copy=False)
    if not np.all(np.isfinite(img)):
        img = np.nan_to_num(img, nan=0.0, posinf=0.0, neginf=0.0)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    return cv2.magnitude(gx, gy) * np.float32(0.125)


_kernel_cache = {}


def discrete_gaussian_kernel(t: float) -> np.ndarray:
    """1-D discrete Gaussian kernel T(n; t) = exp(-t) I_n(t), truncated where it is < 1e-5.

    Parameters
    ----------
    t : float
        Variance (pixels^2), >= 0.

    Returns
    -------
    (2 r + 1,) float32 ndarray
        Kernel, sums to 1, variance t (up to the truncation).

    Notes
    -----
    Computed as the inverse DFT of its generating function exp(t (cos w - 1)), which is why
    kernels compose exactly: T(t1) * T(t2) = T(t1 + t2) (the semigroup property).
    """
    t = float(t)
    if t < 0 or not math.isfinite(t):
        raise ValueError(f'scale must be a finite variance >= 0, got {t}')
    key = round(t, 9)
    kernel = _kernel_cache.get(key)
    if kernel is None:
        if t == 0:
            kernel = np.ones(1, np.float32)
        else:
            n = 1 << max(6, int(math.ceil(math.log2(16 * math.sqrt(t) + 16))))
            w = 2 * np.pi * np.arange(n) / n
            k = np.real(np.fft.ifft(np.exp(t * (np.cos(w) - 1.0))))
            k = np.concatenate([k[n // 2:], k[:n // 2]])
            centre = n // 2
            big = np.nonzero(k > _KERNEL_TAIL)[0]
            radius = int(max(centre - big[0], big[-1] - centre, 1))
            kernel = k[centre - radius:centre + radius + 1]
            kernel = (kernel / kernel.sum()).astype(np.float32)
        if len(_kernel_cache) < 4096:
            _kernel_cache[key] = kernel
    return kernel


def gaussian_blur(image: np.ndarray, t: float) -> np.ndarray:
    """Blur ``image`` (float32) with the discrete Gaussian of variance ``t`` (reflect border)."""
    kernel = discrete_gaussian_kernel(t)
    if kernel.size == 1:
        return image.copy()
    return cv2.sepFilter2D(image, cv2.CV_32F, kernel, kernel, borderType=cv2.BORDER_REFLECT)


def upper_inflection(thresholds: ArrayLike, min_rise: float = 0.0) -> Optional[int]:
    """Index of the upper point of inflection of an OT trace, or None if it never rises.

    Parameters
    ----------
    thresholds : (K,) array
        OT against increasing scale.
    min_rise : float
        A rise counts when OT grows by more than ``min_rise`` over the preceding running
        minimum (0 = any increase, Algorithm 3 as written).

    Returns
    -------
    int or None
        The first rise is followed while the trace does not decrease; the index where that
        run first reaches its maximum.
    """
    thr = np.asarray(thresholds, dtype=np.float64)
    n = thr.size
    if n < 2:
        return None
    running_min = thr[0]
    for k in range(1, n):
        if thr[k] > running_min + min_rise and thr[k] > thr[k - 1]:
            j = k
            while j + 1 < n and thr[j + 1] >= thr[j]:
                j += 1
            run = thr[k:j + 1]
            return k + int(np.argmax(run))
        running_min = min(running_min, thr[k])
    return None


def _prepare(gradient, mask):
    gradient = require_grey(gradient, user='the scale-space sweep', dtype=None)
    grad = gradient.astype(np.float32, copy=False)
    if not np.all(np.isfinite(grad)):
        grad = np.nan_to_num(grad, nan=0.0, posinf=0.0, neginf=0.0)
    if mask is None:
        m = np.ones(grad.shape, bool)
    else:
        m = np.asarray(mask).astype(bool)
        if m.shape != grad.shape:
            raise ValueError(f'mask shape {m.shape} != gradient shape {grad.shape}')
    return grad, m


def _default_range(grad, m, value_range):
    if value_range is not None:
        lo, hi = float(value_range[0]), float(value_range[1])
        return (lo, hi) if hi > lo else None
    if not m.any():
        return None
    hi = float(grad[m].max())
    return (0.0, hi) if hi > 0 else None


def _result(scales, thresholds, value_range, bins, min_rise):
    scales = np.asarray(scales, dtype=np.float64)
    thresholds = np.asarray(thresholds, dtype=np.float64)
    idx = upper_inflection(thresholds, min_rise=min_rise)
    lo, hi = value_range
    if idx is None:
        return SweepResult(scales, thresholds, False, None, None, None, (hi - lo) / bins,
                           value_range)
    return SweepResult(scales, thresholds, True, idx, float(scales[idx]),
                       float(thresholds[idx]), (hi - lo) / bins, value_range)


def reference_sweep(gradient: ArrayLike, mask: Optional[np.ndarray] = None,
                    scales: Sequence[float] = THESIS_SCALES, bins: int = THESIS_BINS,
                    value_range: Optional[Tuple[float, float]] = None,
                    min_rise: float = 0.0) -> SweepResult:
    """Algorithm 3 straight: blur from scratch at every scale, histogram, Otsu.

    Parameters
    ----------
    gradient : (H, W) ndarray
        Gradient magnitude (``sobel_magnitude``), zero outside the region of interest.
    mask : (H, W) bool ndarray, optional
        Pixels whose blurred values are histogrammed (default: all).
    scales : (K,) array
        Increasing variances t (default 0.1 .. 12 step 0.1, the thesis's).
    bins : int
        Histogram bins (default 255, the thesis's); the bin width is the error bound e.
    value_range : (lo, hi), optional
        Histogram range (default 0 .. max gradient in the mask at scale 0).
    min_rise : float
        See ``upper_inflection`` (0 = Algorithm 3 as written).

    Returns
    -------
    SweepResult
        The full trace (no early stop) and the upper point of inflection.

    Notes
    -----
    Thesis Algorithm 3 (Theorems 9 and 10).  O(K N w) for K scales, N pixels and kernel
    width w: the straightforward version the benchmark compares against.
    """
    grad, m = _prepare(gradient, mask)
    rng = _default_range(grad, m, value_range)
    if rng is None:
        return SweepResult.flat(bins=bins)
    values_thr = []
    for t in scales:
        blurred = gaussian_blur(grad, float(t))
        hist, _ = np.histogram(blurred[m], bins=bins, range=rng)
        k = otsu_split(hist)
        values_thr.append(rng[0] if k is None else rng[0] + (k + 1) * (rng[1] - rng[0]) / bins)
    return _result(scales, values_thr, rng, bins, min_rise)


def _histogram_u8(image, mask_u8, lo, inv_width, bins, buffer):
    # floor((v - lo) / width) as round(. - 0.5), saturated to 255, counted by calcHist.
    cv2.convertScaleAbs(image, buffer, inv_width, -lo * inv_width - 0.5)
    hist = cv2.calcHist([buffer], [0], mask_u8, [256], [0, 256]).ravel()
    if bins < 256:
        hist[bins - 1] += hist[bins:].sum()
        hist = hist[:bins]
    return hist


def fast_sweep(gradient: ArrayLike, mask: Optional[np.ndarray] = None,
               scales: Sequence[float] = THESIS_SCALES, bins: int = THESIS_BINS,
               value_range: Optional[Tuple[float, float]] = None, min_rise: float = 0.0,
               early_stop: bool = True, downsample_at: Optional[float] = 4.0,
               stop_after: int = 3) -> SweepResult:
    """The same sweep as ``reference_sweep``, fast.

    Parameters
    ----------
    gradient, mask, scales, bins, value_range, min_rise
        As in ``reference_sweep``.
    early_stop : bool
        Stop once the trace has risen and then fallen for ``stop_after`` consecutive scales
        (the upper point of inflection is then known).
    downsample_at : float or None
        Variance (full-resolution pixels^2) from which the blurred image is decimated by 2
        (and again at 4x that, ...): once sigma >= 2 the image holds no detail at the pixel
        scale, and its values' histogram barely changes.  None keeps full resolution.

    Returns
    -------
    SweepResult
        The trace up to the stop and the same decision as the straightforward sweep
        (within one histogram bin in threshold; pinned by tests on synthetic and real data).

    Notes
    -----
    Work is saved four ways: (1) the region's bounding box only; (2) incremental blurring by
    the semigroup property, G(t_k) = G(t_k - t_{k-1}) * G(t_{k-1}), so each step convolves
    with a 3- to 5-tap kernel instead of one of width 6 sqrt(t); (3) decimation for large
    scales (variance t at full resolution is t / 4 at half resolution); (4) an 8-bit bin
    index image and OpenCV's histogram instead of a float histogram of gathered values.
    Bins above 256 fall back to numpy.
    """
    grad, m = _prepare(gradient, mask)
    rng = _default_range(grad, m, value_range)
    scales = np.asarray(scales, dtype=np.float64)
    if rng is None or scales.size == 0:
        return SweepResult.flat(bins=bins)
    rows = np.nonzero(m.any(axis=1))[0]
    cols = np.nonzero(m.any(axis=0))[0]
    # Pad the box so blurring inside it sees what blurring the whole image would.
    pad = int(math.ceil(4.0 * math.sqrt(scales[-1]))) + 2
    r0, r1 = max(rows[0] - pad, 0), min(rows[-1] + pad + 1, grad.shape[0])
    c0, c1 = max(cols[0] - pad, 0), min(cols[-1] + pad + 1, grad.shape[1])
    current = np.ascontiguousarray(grad[r0:r1, c0:c1])
    level_mask = m[r0:r1, c0:c1]
    lo, hi = rng
    inv_width = bins / (hi - lo)
    use_cv_hist = bins <= 256
    level = 0
    t_current = 0.0
    next_down = downsample_at if downsample_at else math.inf
    mask_u8 = level_mask.astype(np.uint8)
    buffer = np.empty(current.shape, np.uint8)
    done_scales, done_thr = [], []
    fall_run = 0
    rose_at = None
    for t in scales:
        while t >= next_down and min(current.shape) >= 8:
            # Decimate: variance t at level L is t / 4^L at level L + 1 pixels.
            current = np.ascontiguousarray(current[::2, ::2])
            level_mask = level_mask[::2, ::2]
            mask_u8 = level_mask.astype(np.uint8)
            buffer = np.empty(current.shape, np.uint8)
            level += 1
            next_down *= 4.0
        dt = (t - t_current) / (4.0 ** level)
        if dt > 0:
            current = gaussian_blur(current, dt)
        t_current = float(t)
        if not level_mask.any():
            k = None
        elif use_cv_hist:
            hist = _histogram_u8(current, mask_u8, lo, inv_width, bins, buffer)
            k = otsu_split(hist)
        else:
            hist, _ = np.histogram(current[level_mask], bins=bins, range=rng)
            k = otsu_split(hist)
        thr = lo if k is None else lo + (k + 1) / inv_width
        done_scales.append(float(t))
        if done_thr:
            running_min = min(done_thr)
            if rose_at is None and thr > running_min + min_rise and thr > done_thr[-1]:
                rose_at = len(done_thr)
            if rose_at is not None:
                fall_run = fall_run + 1 if thr < done_thr[-1] else 0
        done_thr.append(thr)
        if early_stop and rose_at is not None and fall_run >= stop_after:
            break
    return _result(done_scales, done_thr, rng, bins, min_rise)


def blurred_at(gradient: ArrayLike, t: float) -> np.ndarray:
    """The gradient blurred at scale ``t`` (discrete Gaussian), full resolution, float32."""
    grad, _ = _prepare(gradient, None)
    return gaussian_blur(grad, float(t))


def scale_life(step_height: float, bin_width: float) -> float:
    """Largest scale at which a step of height A stays detectable (Theorem 5, eq. 5.35).

    Parameters
    ----------
    step_height : float
        A, in the units of the blurred signal's integral (grey levels for a grey step).
    bin_width : float
        Error bound e (histogram bin width), gradient units.

    Returns
    -------
    float
        t_max = A^2 / (2 pi e^2), pixels^2.
    """
    return step_height ** 2 / (2.0 * math.pi * bin_width ** 2)


def interface_half_width(t: float, step_height: float, bin_width: float) -> float:
    """Half-width delta(t) of the interface class at scale t (eq. 5.36); 0 past the life."""
    arg = 2.0 * math.pi * t * bin_width ** 2 / step_height ** 2
    return math.sqrt(-t * math.log(arg)) if 0 < arg < 1 else 0.0


@dataclass
class TiledSweep:
    """OT traces of the tiles of a region (``tiled_sweep``).

    Attributes
    ----------
    scales : (K,) float ndarray
    thresholds : (T, K) float ndarray
        OT trace of each tile (gradient units; NaN where the tile had < 2 occupied bins).
    index : (T,) int ndarray
        Upper point of inflection per tile, -1 where the trace never rose.
    boxes : (T, 4) int ndarray
        Tile boxes [x, y, w, h].
    bin_width : (T,) float ndarray
        Error bound e per tile (its range / bins).
    mask : (H, W) bool ndarray
        Union over rising tiles of the pixels above the tile's OT at its inflection scale.
    upper_share : (T, K) float ndarray or None
        Share of each tile's pixels above its OT at each scale.
    """

    scales: np.ndarray
    thresholds: np.ndarray
    index: np.ndarray
    boxes: np.ndarray
    bin_width: np.ndarray
    mask: np.ndarray
    upper_share: np.ndarray = None


def tiled_sweep(gradient, mask, tile_px=64, scales=THESIS_SCALES, bins=THESIS_BINS,
                min_rise_bins=1.0, min_fill=0.25, min_rise_rel=0.0, min_threshold=0.0,
                contrast=None, background_rows=1, decision_min_scale=0.0,
                contrast_large=None, grow_contrast=None, background_quantile=0.5,
                max_share=1.0):
    """Algorithm 3 per tile: one OT trace per tile of the region, one decision per tile.

    Parameters
    ----------
    gradient : (H, W) ndarray
        Gradient magnitude, zero outside ``mask``.
    mask : (H, W) bool ndarray
        Region (water below the horizon).
    tile_px : int
        Tile side in pixels.  A boundary that is a few percent of a tile is the rare,
        strong class of Theorems 2 to 4 there, while it would be lost among the shore's
        edges over the whole water area.
    scales, bins
        As in ``reference_sweep``.  Each tile's histogram spans 0 .. its own maximum at
        scale 0, so its error bound is e = max / bins (Theorem 5 per tile).
    min_rise_bins : float
        A tile's trace must rise by at least this many bins above its running minimum.
    min_fill : float
        Tiles with less than this share of region pixels are skipped.
    min_rise_rel : float
        The rise must also exceed this fraction of the running minimum (a relative rise:
        texture wiggles by a bin or two, an interface lifts OT to its own level).
    min_threshold : float
        The OT at the inflection must be at least this (gradient units): the interface
        class is strong as well as rare.
    contrast : float or None
        None: each tile decides on its own trace (Algorithm 3 per tile).  A number: the
        tile's trace is divided by the background trace (the median trace of the tiles,
        i.e. the water texture's, at every scale); a tile holds an interface when that
        ratio reaches ``contrast`` at some scale, and the scale of the largest ratio is
        chosen (a scale-normalised trace: texture decays with scale as the background
        does, an interface stands out from it).
    background_rows : int
        With ``contrast``: the background of a tile is the median trace of the tiles within
        this many tile rows of it (negative or None: of all tiles).
    max_share : float
        With ``contrast``: a tile holds an interface only when the pixels above its OT at
        the chosen scale are at most this share of its pixels (the interface class is
        rare; glitter and foam are not).
    background_quantile : float
        With ``contrast``: the quantile of those tiles' traces taken as the background
        (0.5 = median; lower keeps a dense row of obstacles from raising it).
    decision_min_scale : float
        With ``contrast``: only scales from this one up take part in the decision (the
        thesis's "somewhat larger scale": texture and glints have a short scale life,
        a strong boundary a long one, Theorem 5).
    contrast_large : float or None
        With ``contrast``: hysteresis across scales, the ratio must also be at least this at
        the largest scale (a glint's contrast fades with scale, an obstacle's persists).
    grow_contrast : float or None
        With ``contrast``: hysteresis in space.  From the pixels of the deciding tiles, the
        mask grows through connected pixels above ``grow_contrast`` times their own tile
        row's background OT at the smallest chosen scale, so that an obstacle larger than a
        tile (whose tiles are not all "rare") is found whole.

    Returns
    -------
    TiledSweep

    Notes
    -----
    The blur is shared (incremental, semigroup property); the histograms of all tiles at
    one scale come from one ``bincount`` over (tile, bin) pairs.
    """
    grad, m = _prepare(gradient, mask)
    h, w = grad.shape
    scales = np.asarray(scales, dtype=np.float64)
    tile_px = max(int(tile_px), 2)
    ntx, nty = -(-w // tile_px), -(-h // tile_px)
    ntiles = ntx * nty
    ids = np.arange(ntiles)
    bx, by = (ids % ntx) * tile_px, (ids // ntx) * tile_px
    boxes = np.stack([bx, by, np.minimum(tile_px, w - bx), np.minimum(tile_px, h - by)], 1)
    empty = TiledSweep(scales, np.full((ntiles, scales.size), np.nan), np.full(ntiles, -1),
                       boxes, np.full(ntiles, np.nan), np.zeros((h, w), bool))
    if not m.any() or scales.size == 0:
        return empty
    # Work on the tile rows that hold the region (plus a margin for the blur).
    rows = np.flatnonzero(m.any(axis=1))
    tr0, tr1 = rows[0] // tile_px, rows[-1] // tile_px + 1
    pad = int(math.ceil(4.0 * math.sqrt(scales[-1]))) + 2
    r0, r1 = max(tr0 * tile_px - pad, 0), min(tr1 * tile_px + pad, h)
    crop = np.ascontiguousarray(grad[r0:r1])
    cm = m[r0:r1]
    ch = r1 - r0
    ty = (np.arange(ch) + r0) // tile_px
    tx = np.arange(w) // tile_px
    tile_id = ty[:, None] * ntx + tx[None, :]
    # Per-tile pixel counts and maxima by reshaping a tile-aligned copy (no scatter).
    a0 = (r0 // tile_px) * tile_px
    a1 = -(-r1 // tile_px) * tile_px
    aligned = np.zeros((a1 - a0, ntx * tile_px), np.float32)
    inside = np.zeros(aligned.shape, np.float32)
    aligned[r0 - a0:r1 - a0, :w] = np.where(cm, crop, 0.0)
    inside[r0 - a0:r1 - a0, :w] = cm
    shape4 = (aligned.shape[0] // tile_px, tile_px, ntx, tile_px)
    first_tile = (a0 // tile_px) * ntx
    fill = np.zeros(ntiles)
    tile_hi = np.zeros(ntiles)
    count_rows = inside.reshape(shape4).sum(axis=(1, 3)).ravel()
    fill[first_tile:first_tile + count_rows.size] = count_rows
    hi_rows = aligned.reshape(shape4).max(axis=(1, 3)).ravel()
    tile_hi[first_tile:first_tile + hi_rows.size] = hi_rows
    size = boxes[:, 2] * boxes[:, 3]
    active = (fill >= min_fill * size) & (tile_hi > 0)
    if not active.any():
        return empty
    inv_w = np.where(active, bins / np.maximum(tile_hi, 1e-12), 0.0)
    # Pixel sets for the histograms: every pixel at small scales, every other row and
    # column once sigma >= 1 (t >= 1), every fourth from sigma 2.8 (t >= 8): the blurred
    # image then has no detail at that stride, and its histogram hardly changes.
    samples = {}

    def sample(stride):
        if stride not in samples:
            strided = np.zeros_like(cm)
            strided[::stride, ::stride] = True
            idx = np.flatnonzero((cm & strided & active[tile_id]).ravel())
            t_of = tile_id.ravel()[idx]
            samples[stride] = (idx, (t_of * bins).astype(np.intp),
                               inv_w[t_of].astype(np.float32))
        return samples[stride]

    traces = np.full((ntiles, scales.size), np.nan)
    upper_share = np.ones((ntiles, scales.size))
    active_ids = np.flatnonzero(active)
    blurred = []
    current = crop
    t_prev = 0.0
    for j, t in enumerate(scales):
        current = gaussian_blur(current, t - t_prev) if t > t_prev else current
        t_prev = float(t)
        blurred.append(current)
        idx, offsets, scale_px = sample(4 if t >= 8.0 else 2 if t >= 1.0 else 1)
        q = np.minimum((current.ravel()[idx] * scale_px).astype(np.intp), bins - 1)
        hist = np.bincount(offsets + q, minlength=ntiles * bins).reshape(ntiles, bins)
        k = np.full(ntiles, -1)
        sub_hist = hist[active_ids]
        k_act = otsu_split_rows(sub_hist)
        k[active_ids] = k_act
        traces[:, j] = np.where(k >= 0, (k + 1) / np.maximum(inv_w, 1e-300), np.nan)
        cum = np.cumsum(sub_hist, axis=1)
        total = np.maximum(cum[:, -1], 1)
        upper_share[active_ids, j] = np.where(
            k_act >= 0, 1.0 - cum[np.arange(k_act.size), np.maximum(k_act, 0)] / total, 1.0)
    bin_width = np.where(active, tile_hi / bins, np.nan)
    index = np.full(ntiles, -1)
    if contrast is not None:
        ok = active & np.isfinite(traces).all(axis=1)
        if ok.sum() >= 1:
            # The background trace of each tile: the median trace of the tiles in its row
            # band (perspective changes the texture with the row, not with the column).
            background = np.empty_like(traces)
            tile_rows = np.arange(ntiles) // ntx
            overall = column_quantile(traces[ok], background_quantile)
            if background_rows is None or background_rows < 0:
                background[:] = overall
            else:
                for row in np.unique(tile_rows):
                    near = ok & (np.abs(tile_rows - row) <= background_rows)
                    background[tile_rows == row] = (
                        column_quantile(traces[near], background_quantile)
                        if near.sum() >= 3 else overall)
            ratio = traces / np.maximum(background, 1e-12)
            ratio[~ok] = 0.0
            persists = ratio[:, -1] >= (contrast_large if contrast_large else 0.0)
            ratio[:, scales < decision_min_scale] = 0.0
            best = np.argmax(ratio, axis=1)
            hit = ok & persists & (ratio[np.arange(ntiles), best] >= contrast)
            # Rare as well as strong (Theorems 2 to 4): the class above the OT must be a
            # small share of the tile; sun glitter and foam fill their tiles.
            hit &= upper_share[np.arange(ntiles), best] <= max_share
            hit &= traces[np.arange(ntiles), best] >= min_threshold
            index[hit] = best[hit]
    else:
        for tile in np.flatnonzero(active):
            tr = traces[tile]
            if np.isnan(tr).any():
                continue
            k = upper_inflection(tr, min_rise=max(min_rise_bins - 0.5, 0.0) * bin_width[tile])
            if k is None or tr[k] < min_threshold:
                continue
            if min_rise_rel > 0 and tr[k] < (1.0 + min_rise_rel) * tr[:k + 1].min():
                continue
            index[tile] = k
    out = np.zeros((h, w), bool)
    rising = index >= 0
    if rising.any():
        thr = np.where(rising, traces[np.arange(ntiles), np.maximum(index, 0)], np.inf)
        thr_img = thr[tile_id]
        k_img = index[tile_id]
        sub = np.zeros((ch, w), bool)
        for k in np.unique(index[rising]):
            sel = (k_img == k) & cm
            sub[sel] = blurred[k][sel] > thr_img[sel]
        if contrast is not None and grow_contrast is not None:
            # Hysteresis in space: the boundary goes on, in the neighbouring tiles, where
            # the blurred gradient stays above grow_contrast times their background OT.
            k0 = int(index[rising].min())
            low_thr = (grow_contrast * background[:, k0])[tile_id]
            low = (blurred[k0] > low_thr) & cm & active[tile_id]
            count, labels = cv2.connectedComponents(low.astype(np.uint8), connectivity=8)
            if count > 1:
                touched = np.zeros(count, bool)
                touched[np.unique(labels[sub & low])] = True
                touched[0] = False
                sub |= touched[labels]
        out[r0:r1] = sub
    return TiledSweep(scales, traces, index, boxes, bin_width, out, upper_share)


def column_quantile(values: ArrayLike, q: float) -> np.ndarray:
    """``np.quantile(values, q, axis=0)`` (linear interpolation) of a small 2-D array, fast.

    The tile sweep takes one per tile row and frame; numpy's general quantile costs about
    20 times more than the sort it needs on arrays of a few dozen rows.
    """
    v = np.sort(np.asarray(values, dtype=np.float64), axis=0)
    pos = float(q) * (v.shape[0] - 1)
    lo = int(math.floor(pos))
    hi = min(lo + 1, v.shape[0] - 1)
    frac = pos - lo
    return v[lo] + frac * (v[hi] - v[lo])
