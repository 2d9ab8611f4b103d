"""Otsu's threshold across scale-space per tile: a boundary that is rare in the frame is not
rare in the tile that holds it.

One sweep over the scales of ``scalespace`` (the same discrete Gaussian, blurred once per
scale step for the whole region) gives the Otsu trace (OT) of every tile; each tile's upper
point of inflection decides whether it holds an interface, and its background threshold can
be compared with its row band's (``contrast``).  Pure core (numpy and OpenCV).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import cv2
import numpy as np
from numpy.typing import ArrayLike

from watercraft_vision.core.otsu import otsu_split_rows
from watercraft_vision.core.scalespace import gaussian_blur
from watercraft_vision.core.scalespace import prepare_gradient
from watercraft_vision.core.scalespace import THESIS_BINS
from watercraft_vision.core.scalespace import THESIS_SCALES
from watercraft_vision.core.scalespace import upper_inflection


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
    grad, m = prepare_gradient(gradient, mask)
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

    def per_pixel(per_tile, stride=1):
        """A per-tile value at each pixel of the crop (every ``stride``-th row and column).

        Cheaper than indexing by a per-pixel tile id: the tile grid repeated (whole crop)
        or indexed by the sampled rows' and columns' tiles (strided).
        """
        grid = np.asarray(per_tile).reshape(nty, ntx)
        if stride == 1:
            full = np.repeat(np.repeat(grid[a0 // tile_px:a1 // tile_px], tile_px, axis=0),
                             tile_px, axis=1)
            return full[r0 - a0:r1 - a0, :w]
        return grid[np.arange(r0, r1, stride) // tile_px][:, np.arange(0, w, stride) // tile_px]

    # Pixel sets for the histograms: every pixel at small scales, every other row and
    # column once sigma >= 1 (t >= 1), every fourth from sigma 2.8 (t >= 8): the blurred
    # image then has no detail at that stride, and its histogram hardly changes.
    # Taken on strided views of the crop (row-major, as a flat index of the crop would).
    samples = {}
    ids_grid = np.arange(ntiles)

    def sample(stride):
        if stride not in samples:
            sel = cm[::stride, ::stride] & per_pixel(active, stride)
            t_of = per_pixel(ids_grid, stride)[sel]
            samples[stride] = (sel, (t_of * bins).astype(np.intp),
                               inv_w[t_of].astype(np.float32))
        return samples[stride]

    active_ids = np.flatnonzero(active)
    hists, splits = [], []
    blurred = []
    current = crop
    t_prev = 0.0
    for t in scales:
        current = gaussian_blur(current, t - t_prev) if t > t_prev else current
        t_prev = float(t)
        blurred.append(current)
        stride = 4 if t >= 8.0 else 2 if t >= 1.0 else 1
        sel, offsets, scale_px = sample(stride)
        q = np.minimum((current[::stride, ::stride][sel] * scale_px).astype(np.intp),
                       bins - 1)
        hist = np.bincount(offsets + q, minlength=ntiles * bins).reshape(ntiles, bins)
        hists.append(hist[active_ids])
        # One scale at a time: a (tiles, bins) block stays in cache, all scales at once not.
        splits.append(otsu_split_rows(hists[-1]))
    k_all = np.full((ntiles, scales.size), -1)
    k_all[active_ids] = np.stack(splits, axis=1)
    traces = np.where(k_all >= 0, (k_all + 1) / np.maximum(inv_w, 1e-300)[:, None], np.nan)
    upper_share = None
    if max_share < 1.0:
        # Share of each tile's pixels above its OT: only needed when it takes part in the
        # decision (every share is <= 1, so max_share >= 1 never rejects a tile).
        upper_share = np.ones((ntiles, scales.size))
        for j, (sub_hist, k_act) in enumerate(zip(hists, splits)):
            cum = np.cumsum(sub_hist, axis=1)
            total = np.maximum(cum[:, -1], 1)
            upper_share[active_ids, j] = np.where(
                k_act >= 0, 1.0 - cum[np.arange(k_act.size), np.maximum(k_act, 0)] / total,
                1.0)
    bin_width = np.where(active, tile_hi / bins, np.nan)
    index = np.full(ntiles, -1)
    if contrast is not None:
        ok = active & np.isfinite(traces).all(axis=1)
        if ok.sum() >= 1:
            # The background trace of each tile: the median trace of the tiles in its row
            # band (perspective changes the texture with the row, not with the column).
            tile_rows = np.arange(ntiles) // ntx
            overall = column_quantile(traces[ok], background_quantile)
            background = np.empty_like(traces)
            background[:] = overall
            if background_rows is not None and background_rows >= 0:
                # Only rows holding active tiles: the others' background is never read.
                for row in np.unique(tile_rows[active]):
                    near = ok & (np.abs(tile_rows - row) <= background_rows)
                    if near.sum() >= 3:
                        background[tile_rows == row] = column_quantile(traces[near],
                                                                       background_quantile)
            ratio = traces / np.maximum(background, 1e-12)
            ratio[~ok] = 0.0
            persists = ratio[:, -1] >= (contrast_large if contrast_large else 0.0)
            ratio[:, scales < decision_min_scale] = 0.0
            best = np.argmax(ratio, axis=1)
            hit = ok & persists & (ratio[np.arange(ntiles), best] >= contrast)
            # Rare as well as strong (Theorems 2 to 4): the class above the OT must be a
            # small share of the tile; sun glitter and foam fill their tiles.
            if upper_share is not None:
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
        sub = np.zeros((ch, w), bool)
        # Tile by tile: the deciding tiles are few, a per-pixel map of them is not cheap.
        for tile in np.flatnonzero(rising):
            k = int(index[tile])
            x, y, bw, bh = (int(v) for v in boxes[tile])
            ys = slice(y - r0, y + bh - r0)
            sub[ys, x:x + bw] = (blurred[k][ys, x:x + bw] > traces[tile, k]) & \
                cm[ys, x:x + bw]
        if contrast is not None and grow_contrast is not None:
            # Hysteresis in space: the boundary goes on, in the neighbouring tiles, where
            # the blurred gradient stays above grow_contrast times their background OT.
            k0 = int(index[rising].min())
            low_thr = per_pixel(grow_contrast * background[:, k0])
            low = (blurred[k0] > low_thr) & cm & per_pixel(active)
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
