"""The tile sweep's vectorised passes against a tile-by-tile restatement of the same sweep."""

import numpy as np

from watercraft_vision.core.otsu import otsu_split_rows
from watercraft_vision.core.scalespace import gaussian_blur
from watercraft_vision.core.tiled_sweep import tiled_sweep

SCALES = (1.0, 2.0, 4.0, 6.0, 8.0)
BINS = 128


def gradient_with_a_boundary(seed, h=150, w=200):
    rng = np.random.default_rng(seed)
    grad = np.abs(rng.normal(1.0, 0.4, (h, w))).astype(np.float32)
    grad[60:64, 70:110] += 9.0                      # a strong, rare boundary in two tiles
    grad[100:140, 150:154] += 6.0
    return grad


def reference_traces(grad, region, tile_px, min_fill=0.25):
    """Each tile on its own: its pixels, its range, its histogram, its Otsu split."""
    h, w = grad.shape
    blurred, current, t_prev = [], grad, 0.0
    for t in SCALES:
        current = gaussian_blur(current, t - t_prev)
        t_prev = t
        blurred.append(current)
    ntx, nty = -(-w // tile_px), -(-h // tile_px)
    traces = np.full((ntx * nty, len(SCALES)), np.nan)
    for tile in range(ntx * nty):
        y, x = (tile // ntx) * tile_px, (tile % ntx) * tile_px
        box = (slice(y, min(y + tile_px, h)), slice(x, min(x + tile_px, w)))
        inside = region[box]
        hi = float(grad[box][inside].max()) if inside.any() else 0.0
        if inside.sum() < min_fill * inside.size or not hi > 0:
            continue
        inv_w = BINS / hi
        for j, (t, image) in enumerate(zip(SCALES, blurred)):
            stride = 4 if t >= 8.0 else 2
            # The sample grid starts at the sweep's first row and column (0 here).
            rows = np.arange(box[0].start, box[0].stop)
            cols = np.arange(box[1].start, box[1].stop)
            rows, cols = rows[rows % stride == 0], cols[cols % stride == 0]
            values = image[np.ix_(rows, cols)][region[np.ix_(rows, cols)]]
            q = np.minimum((values * np.float32(inv_w)).astype(np.intp), BINS - 1)
            k = otsu_split_rows(np.bincount(q, minlength=BINS)[None, :])[0]
            if k >= 0:
                traces[tile, j] = (k + 1) / inv_w
    return traces, blurred


def test_traces_and_mask_match_the_tile_by_tile_sweep():
    for seed in range(3):
        grad = gradient_with_a_boundary(seed)
        region = np.ones(grad.shape, bool)
        region[:, :13] = False                      # a partly filled column of tiles
        grad[~region] = 0.0
        ts = tiled_sweep(grad, region, 32, SCALES, BINS, contrast=3.0)
        traces, blurred = reference_traces(grad, region, 32)
        np.testing.assert_allclose(ts.thresholds, traces, rtol=1e-12, equal_nan=True)
        rising = np.flatnonzero(ts.index >= 0)
        assert rising.size >= 2
        mask = np.zeros(grad.shape, bool)
        for tile in rising:
            x, y, bw, bh = ts.boxes[tile]
            k = ts.index[tile]
            mask[y:y + bh, x:x + bw] = blurred[k][y:y + bh, x:x + bw] > traces[tile, k]
        np.testing.assert_array_equal(ts.mask, mask & region)
        assert ts.mask[60:64, 70:110].mean() > 0.9


def test_touched_components_are_those_the_labelling_finds():
    # Flood fills (few touched components) and the labelling (many) add the same pixels.
    import cv2

    from watercraft_vision.core.tiled_sweep import add_touched
    rng = np.random.default_rng(9)
    for trial in range(120):
        h, w = rng.integers(1, 90, size=2)
        low = (rng.random((h, w)) < rng.uniform(0.05, 0.7)).astype(np.uint8)
        sub = rng.random((h, w)) < (0.0 if trial % 6 == 0 else rng.uniform(0, 0.03))
        count, labels = cv2.connectedComponents(low, connectivity=8)
        touched = np.zeros(count, bool)
        touched[labels[sub & (low > 0)]] = True
        touched[0] = False
        expected = sub | touched[labels]
        add_touched(sub, low)
        assert np.array_equal(sub, expected)
