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

from watercraft_vision.core.images import magnitude
from watercraft_vision.core.images import require_grey
from watercraft_vision.core.otsu import otsu_split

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
    if grey.dtype == np.uint8:
        return _sobel_magnitude_u8(grey)
    img = grey.astype(np.float32, copy=False)
    if not np.all(np.isfinite(img)):
        img = np.nan_to_num(img, nan=0.0, posinf=0.0, neginf=0.0)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    mag = magnitude(gx, gy)
    mag *= np.float32(0.125)
    return mag


def _sobel_magnitude_u8(grey):
    """``sobel_magnitude`` of a uint8 image, the same float32 values at less cost.

    The 3x3 Sobel responses of grey levels are integers below 2^11: OpenCV's joint
    derivative pass gives them exactly in int16 (one pass over the image for both), and
    their squares and the squares' sum (below 2^22) are exact in float32, so the sum is the
    one ``magnitude`` forms from float32 responses; its correctly rounded square root
    scaled by 1/8 (exact) is then the same to the bit.
    """
    grey = np.ascontiguousarray(grey)
    gx, gy = cv2.spatialGradient(grey, ksize=3, borderType=cv2.BORDER_REPLICATE)
    mag = cv2.multiply(gx, gx, dtype=cv2.CV_32F)
    cv2.add(mag, cv2.multiply(gy, gy, dtype=cv2.CV_32F), dst=mag)
    np.sqrt(mag, out=mag)
    mag *= np.float32(0.125)
    return mag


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


def prepare_gradient(gradient, mask):
    """The gradient as float32 with non-finite values zeroed, and the mask as bool.

    Both may be the caller's own arrays (the sweeps only read them).  Only an image with
    a non-finite value goes through ``nan_to_num`` (which leaves finite values as they
    are); the test is numpy's vectorised ``isfinite``, about half the cost of the float32
    sum whose finiteness proved the same.
    """
    gradient = require_grey(gradient, user='the scale-space sweep', dtype=None)
    grad = gradient.astype(np.float32, copy=False)
    if not np.isfinite(grad).all():
        grad = np.nan_to_num(grad, nan=0.0, posinf=0.0, neginf=0.0)
    if mask is None:
        m = np.ones(grad.shape, bool)
    else:
        m = np.asarray(mask).astype(bool, copy=False)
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
    grad, m = prepare_gradient(gradient, mask)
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
    grad, m = prepare_gradient(gradient, mask)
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
    grad, _ = prepare_gradient(gradient, None)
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
