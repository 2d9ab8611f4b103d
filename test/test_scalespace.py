"""Otsu's threshold across scale-space: Theorems 1 to 5 numerically, the trace, the sweeps."""

import math

import cv2
import numpy as np
import pytest

from watercraft_vision.core import scalespace as ss
from watercraft_vision.core.otsu import threshold_otsu
from watercraft_vision.core.tiled_sweep import column_quantile


def texture(shape, seed, sigma=1.5, mean=110.0, std=12.0):
    """A continuous random texture (blurred white noise), like water or grass."""
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, 1.0, shape).astype(np.float32)
    tex = cv2.GaussianBlur(noise, (0, 0), sigma)
    tex = tex / tex.std() * std + mean
    return tex


def step_image(height=16, width=201, amplitude=100.0):
    img = np.zeros((height, width), np.float32)
    img[:, width // 2 + 1:] = amplitude
    return img


def blurred_step_gradient(t, amplitude=100.0, width=201):
    """1-D derivative (central difference) of a step blurred at scale t."""
    row = ss.gaussian_blur(step_image(3, width, amplitude), t)[1]
    return (row[2:] - row[:-2]) / 2.0


# --- discrete Gaussian ----------------------------------------------------------------------


@pytest.mark.parametrize('t', [0.1, 0.5, 2.0, 12.0])
def test_kernel_has_variance_t_and_unit_sum(t):
    k = ss.discrete_gaussian_kernel(t).astype(np.float64)
    n = np.arange(k.size) - k.size // 2
    assert k.sum() == pytest.approx(1.0, abs=1e-6)
    assert (k * n * n).sum() == pytest.approx(t, rel=2e-3)


def test_kernel_semigroup_property():
    a = np.convolve(ss.discrete_gaussian_kernel(0.3), ss.discrete_gaussian_kernel(1.7))
    b = ss.discrete_gaussian_kernel(2.0)
    pad = (a.size - b.size) // 2
    a = a[pad:pad + b.size] if pad >= 0 else np.pad(a, -pad)
    assert np.max(np.abs(a - b)) < 1e-4


def test_kernel_rejects_negative_scale():
    with pytest.raises(ValueError):
        ss.discrete_gaussian_kernel(-1.0)


# --- Theorems 1 to 5 ------------------------------------------------------------------------


@pytest.mark.parametrize('t', [4.0, 9.0, 16.0])
def test_theorem1_gradient_of_blurred_step_is_a_gaussian(t):
    a = 100.0
    grad = blurred_step_gradient(t, a)
    x = np.arange(grad.size) + 1 - (201 // 2 + 0.5)   # the step lies between 100 and 101
    expected = a * np.exp(-x * x / (2 * t)) / math.sqrt(2 * math.pi * t)
    # The central difference of the discrete scale-space: close to A G(x; t).
    assert np.max(np.abs(grad - expected)) < 0.08 * expected.max()
    assert grad.max() == pytest.approx(a / math.sqrt(2 * math.pi * t), rel=0.08)


def test_theorems2to4_values_of_a_gaussian_are_bimodal_and_unbalanced():
    t = 4.0
    grad = blurred_step_gradient(t, 100.0, width=2001)
    hist, _ = np.histogram(grad, bins=20, range=(0.0, grad.max()))
    share = hist / hist.sum()
    # A huge mode near 0 ...
    assert share[0] > 0.9
    # ... and a second, tiny mode at the peak: the last bin beats the bins before it.
    assert hist[-1] > hist[-4:-1].min()
    assert hist[-1] >= hist[len(hist) // 2]
    assert share[-1] < 0.01
    # Otsu's threshold is pulled to the outliers: it splits off the peak's class.
    thr = threshold_otsu(grad, 255)
    assert thr > 0.2 * grad.max()


@pytest.mark.parametrize('amplitude, e', [(100.0, 1.0), (60.0, 0.5)])
def test_theorem5_scale_life(amplitude, e):
    life = ss.scale_life(amplitude, e)
    assert life == pytest.approx(amplitude ** 2 / (2 * math.pi * e * e))
    # The blurred step's peak drops below the error bound e at the scale life.
    for t in (0.5 * life, 0.9 * life):
        assert blurred_step_gradient(t, amplitude, width=4001).max() >= e * 0.98
    for t in (1.1 * life, 2.0 * life):
        assert blurred_step_gradient(t, amplitude, width=4001).max() < e * 1.02


def test_interface_half_width_matches_the_blurred_step():
    amplitude, e = 100.0, 2.0
    for t in (2.0, 8.0, 50.0):
        grad = blurred_step_gradient(t, amplitude, width=801)
        measured = (grad >= e).sum() / 2.0
        assert measured == pytest.approx(ss.interface_half_width(t, amplitude, e), abs=1.5)
    assert ss.interface_half_width(10 * ss.scale_life(amplitude, e), amplitude, e) == 0.0


# --- the OT trace ---------------------------------------------------------------------------


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_trace_is_monotone_on_continuous_texture(seed):
    grad = ss.sobel_magnitude(texture((200, 200), seed))
    sweep = ss.reference_sweep(grad)
    assert not sweep.rose
    assert np.all(np.diff(sweep.thresholds) <= 1e-9)
    assert sweep.scale is None and sweep.threshold is None


def with_foreground(seed, share=0.01, value=220.0, shape=(200, 200)):
    img = texture(shape, seed)
    side = int(round(math.sqrt(share * shape[0] * shape[1])))
    r, c = shape[0] // 3, shape[1] // 2
    img[r:r + side, c:c + side] = value
    return img, (c, r, side)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_trace_rises_with_a_one_percent_foreground(seed):
    img, (c, r, side) = with_foreground(seed, share=0.01)
    grad = ss.sobel_magnitude(img)
    sweep = ss.reference_sweep(grad)
    assert sweep.rose
    k = sweep.index
    assert k > 0 and sweep.thresholds[k] > sweep.thresholds[:k].min()
    # Thresholding at the upper inflection gives the foreground's boundary.
    mask = ss.blurred_at(grad, sweep.scale) > sweep.threshold
    ys, xs = np.nonzero(mask)
    assert xs.min() >= c - 6 and xs.max() <= c + side + 6
    assert ys.min() >= r - 6 and ys.max() <= r + side + 6


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_foreground_inside_the_background_range_is_missed_as_predicted(seed):
    # Syn18-like: a foreground whose intensity lies inside the background's range (here
    # its mean) has no boundary stronger than the texture's own edges: the trace does not
    # rise, the method's predicted failure.  The same square outside the range is found.
    base = texture((200, 200), seed)
    inside, outside = base.copy(), base.copy()
    inside[66:86, 100:120] = 110.0
    outside[66:86, 100:120] = 220.0
    assert base.min() < 110.0 < base.max() < 220.0
    assert not ss.reference_sweep(ss.sobel_magnitude(inside)).rose
    assert ss.reference_sweep(ss.sobel_magnitude(outside)).rose


def test_upper_inflection_follows_the_rise_to_its_maximum():
    trace = [5, 4, 4, 5, 6, 6, 7, 5, 3]
    assert ss.upper_inflection(trace) == 6
    assert ss.upper_inflection([5, 4, 3, 3, 2]) is None
    assert ss.upper_inflection([5, 4, 4.5, 3], min_rise=1.0) is None
    assert ss.upper_inflection([1]) is None


# --- fast == straightforward ------------------------------------------------------------------


def fast_cases():
    cases = [('texture', ss.sobel_magnitude(texture((240, 320), 3)), None)]
    for seed, share in ((4, 0.01), (5, 0.03)):
        img, _ = with_foreground(seed, share=share, shape=(240, 320))
        cases.append((f'foreground{share}', ss.sobel_magnitude(img), None))
    img, _ = with_foreground(6, share=0.01, shape=(240, 320))
    mask = np.zeros(img.shape, bool)
    mask[60:, :] = True
    grad = ss.sobel_magnitude(img)
    grad[~mask] = 0
    cases.append(('masked', grad, mask))
    return cases


@pytest.mark.parametrize('name, grad, mask', fast_cases(), ids=lambda v: v
                         if isinstance(v, str) else '')
def test_fast_sweep_picks_the_reference_scale_and_threshold(name, grad, mask):
    ref = ss.reference_sweep(grad, mask)
    fast = ss.fast_sweep(grad, mask)
    assert fast.rose == ref.rose
    if ref.rose:
        assert fast.scale == pytest.approx(ref.scale)
        assert abs(fast.threshold - ref.threshold) <= ref.bin_width + 1e-9
    n = len(fast.thresholds)
    assert np.max(np.abs(fast.thresholds - ref.thresholds[:n])) <= ref.bin_width + 1e-9


def test_fast_sweep_stops_after_the_peak():
    img, _ = with_foreground(8, share=0.01)
    grad = ss.sobel_magnitude(img)
    fast = ss.fast_sweep(grad)
    assert fast.rose and len(fast.thresholds) < len(ss.THESIS_SCALES)
    full = ss.fast_sweep(grad, early_stop=False)
    assert len(full.thresholds) == len(ss.THESIS_SCALES)
    assert full.scale == fast.scale


# --- bad inputs -------------------------------------------------------------------------------


@pytest.mark.parametrize('sweep', [ss.reference_sweep, ss.fast_sweep])
def test_empty_mask_and_constant_image_find_nothing(sweep):
    grad = ss.sobel_magnitude(texture((64, 64), 1))
    assert not sweep(grad, np.zeros(grad.shape, bool)).rose
    flat = ss.sobel_magnitude(np.full((64, 64), 77, np.uint8))
    result = sweep(flat)
    assert not result.rose and result.scale is None


@pytest.mark.parametrize('sweep', [ss.reference_sweep, ss.fast_sweep])
def test_nan_and_tiny_images(sweep):
    img, _ = with_foreground(2, share=0.02, shape=(100, 100))
    img[5:9, 5:9] = np.nan
    grad = ss.sobel_magnitude(img)
    assert np.all(np.isfinite(grad))
    assert sweep(grad).rose
    for shape in ((1, 1), (2, 3), (5, 5)):
        assert not sweep(ss.sobel_magnitude(np.zeros(shape, np.uint8))).rose


def test_bad_shapes_raise():
    with pytest.raises(ValueError):
        ss.sobel_magnitude(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(ValueError):
        ss.fast_sweep(np.zeros((8, 8), np.float32), np.zeros((4, 4), bool))


def test_column_quantile_matches_numpy():
    rng = np.random.default_rng(3)
    for rows in (1, 2, 3, 7, 40):
        values = rng.random((rows, 5))
        for q in (0.0, 0.25, 0.5, 0.9, 1.0):
            np.testing.assert_allclose(column_quantile(values, q),
                                       np.quantile(values, q, axis=0), rtol=0, atol=1e-12)


def test_sobel_of_grey_levels_equals_that_of_their_float_copy():
    # uint8 is filtered as it is: the Sobel sums of grey levels are exact in float32.
    # (The magnitude itself may differ by one float32 step: OpenCV's rounds with the
    # alignment of its output, which the allocator decides.)
    rng = np.random.default_rng(11)
    grey = rng.integers(0, 256, (67, 91)).astype(np.uint8)
    grey[10:30, 20:50] = 255
    grey[40:, :7] = 0
    for image in (grey, grey[3:, 1:], grey[::2]):
        for dx, dy in ((1, 0), (0, 1)):
            as_is = cv2.Sobel(image, cv2.CV_32F, dx, dy, ksize=3,
                              borderType=cv2.BORDER_REPLICATE)
            copied = cv2.Sobel(image.astype(np.float32), cv2.CV_32F, dx, dy, ksize=3,
                               borderType=cv2.BORDER_REPLICATE)
            assert np.array_equal(as_is.view(np.uint32), copied.view(np.uint32))
        gx = ss.sobel_magnitude(image)
        gf = ss.sobel_magnitude(image.astype(np.float32))
        assert gx.dtype == np.float32
        assert np.max(np.abs(gx.view(np.int32) - gf.view(np.int32))) <= 1


def test_sobel_magnitude_is_correctly_rounded_whatever_the_buffers_alignment():
    # cv2.magnitude is a float32 step off on about a third of the pixels, and on which ones
    # depends on its buffers' alignment: the same frame gave other thresholds in other runs.
    grey = np.random.default_rng(3).integers(0, 256, (61, 83), dtype=np.uint8)
    gx = cv2.Sobel(grey, cv2.CV_64F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(grey, cv2.CV_64F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    exact = (np.sqrt(gx * gx + gy * gy).astype(np.float32) * np.float32(0.125))
    assert np.array_equal(ss.sobel_magnitude(grey), exact)
    for offset in (1, 3, 7):
        # The same pixels at another offset in memory (a row-padded, shifted copy).
        buffer = np.zeros((61, 83 + offset), np.uint8)
        shifted = buffer[:, offset:]
        shifted[:] = grey
        assert np.array_equal(ss.sobel_magnitude(shifted), exact)
