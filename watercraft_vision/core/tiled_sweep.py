"""Otsu's threshold across scale-space per tile: a boundary that is rare in the frame is not
rare in the tile that holds it.

One sweep over the scales of ``scalespace`` (the same discrete Gaussian, blurred once per
scale step for the whole region) gives the Otsu trace (OT) of every tile; each tile's upper
point of inflection decides whether it holds an interface, and its background threshold can
be compared with its row band's (``contrast``).  Pure core (numpy and OpenCV).
"""

from __future__ import annotations

from dataclasses import dataclass
import functools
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

    def empty():
        return TiledSweep(scales, np.full((ntiles, scales.size), np.nan), np.full(ntiles, -1),
                          boxes, np.full(ntiles, np.nan), np.zeros((h, w), bool))

    if not m.any() or scales.size == 0:
        return empty()
    # Work on the tile rows that hold the region (plus a margin for the blur).
    rows = np.flatnonzero(m.any(axis=1))
    tr0, tr1 = rows[0] // tile_px, rows[-1] // tile_px + 1
    pad = int(math.ceil(4.0 * math.sqrt(scales[-1]))) + 2
    r0, r1 = max(tr0 * tile_px - pad, 0), min(tr1 * tile_px + pad, h)
    crop = np.ascontiguousarray(grad[r0:r1])
    cm = m[r0:r1]
    ch = r1 - r0
    grid = TileGrid(tile_px, ntx, nty, r0, r1, w)
    # Per-tile pixel counts and maxima by reshaping a tile-aligned copy (no scatter).
    fill = np.zeros(ntiles)
    tile_hi = np.zeros(ntiles)
    fill[grid.tiles] = grid.per_tile(pixel_count(tile_px), grid.aligned(cm).view(np.uint8))
    tile_hi[grid.tiles] = grid.per_tile(np.max, grid.aligned(crop, where=cm))
    size = boxes[:, 2] * boxes[:, 3]
    active = (fill >= min_fill * size) & (tile_hi > 0)
    if not active.any():
        return empty()
    inv_w = np.where(active, bins / np.maximum(tile_hi, 1e-12), 0.0)
    active_ids = np.flatnonzero(active)
    # Pixel sets for the histograms: every pixel at small scales, every other row and
    # column once sigma >= 1 (t >= 1), every fourth from sigma 2.8 (t >= 8): the blurred
    # image then has no detail at that stride, and its histogram hardly changes.
    samples = {}
    n_act = active_ids.size
    # Float32, the type Otsu's sums take the counts in (exact: a tile has < 2^24 pixels).
    hists = np.empty((scales.size * n_act, bins), np.float32)
    blurred = []
    current = crop
    t_prev = 0.0
    for j, t in enumerate(scales):
        current = gaussian_blur(current, t - t_prev) if t > t_prev else current
        t_prev = float(t)
        blurred.append(current)
        stride = 4 if t >= 8.0 else 2 if t >= 1.0 else 1
        if stride not in samples:
            # A coarser stride's pixels are every other one of the finer stride's (both
            # sample from the crop's first row and column): read off its maps.
            finer = [s for s in samples if stride % s == 0]
            samples[stride] = histogram_samples(grid, cm, active, inv_w, stride, bins) \
                if not finer else coarser_samples(samples[max(finer)], stride // max(finer))
        window, offsets, scale_px = samples[stride][:3]
        hists[j * n_act:(j + 1) * n_act] = tile_histograms(current, window, offsets,
                                                           scale_px, n_act, bins)
    # All tiles at all scales in one pass: its cost is in its cumulative sums.
    k_act = otsu_split_rows(hists).reshape(scales.size, n_act)
    k_all = np.full((ntiles, scales.size), -1)
    k_all[active_ids] = k_act.T
    traces = np.where(k_all >= 0, (k_all + 1) / np.maximum(inv_w, 1e-300)[:, None], np.nan)
    upper_share = None
    if max_share < 1.0:
        # Share of each tile's pixels above its OT: only needed when it takes part in the
        # decision (every share is <= 1, so max_share >= 1 never rejects a tile).
        upper_share = np.ones((ntiles, scales.size))
        for j, k_scale in enumerate(k_act):
            cum = np.cumsum(hists[j * n_act:(j + 1) * n_act], axis=1, dtype=np.int64)
            total = np.maximum(cum[:, -1], 1)
            upper_share[active_ids, j] = np.where(
                k_scale >= 0,
                1.0 - cum[np.arange(k_scale.size), np.maximum(k_scale, 0)] / total, 1.0)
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
                # Tiles are numbered row by row, so a band of tile rows is a range of ids.
                band = int(background_rows)
                for row in np.unique(tile_rows[active]):
                    lo, hi = max(row - band, 0) * ntx, (row + band + 1) * ntx
                    near = traces[lo:hi][ok[lo:hi]]
                    if near.shape[0] >= 3:
                        background[row * ntx:(row + 1) * ntx] = column_quantile(
                            near, background_quantile)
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
            grow_from(sub, blurred[k0], cm, grid, grow_contrast * background[:, k0], active)
        out[r0:r1] = sub
    return TiledSweep(scales, traces, index, boxes, bin_width, out, upper_share)


@dataclass(frozen=True)
class TileGrid:
    """Where the sweep's crop (image rows r0 .. r1, all w columns) lies on the tile grid.

    A copy of the crop in a zeroed frame of whole tiles reshapes into (tile row, pixel row,
    tile column, pixel column) blocks: per-tile sums and maxima are then reductions, and
    per-tile values reach the pixels by broadcasting, without a per-pixel map of tile ids.
    """

    tile_px: int
    ntx: int
    nty: int
    r0: int
    r1: int
    w: int

    @property
    def a0(self) -> int:
        """First image row of the aligned frame (a multiple of the tile side)."""
        return (self.r0 // self.tile_px) * self.tile_px

    @property
    def a1(self) -> int:
        """One past the aligned frame's last image row."""
        return -(-self.r1 // self.tile_px) * self.tile_px

    @property
    def tiles(self) -> slice:
        """The ids of the tiles the aligned frame covers (whole tile rows)."""
        return slice(self.a0 // self.tile_px * self.ntx, self.a1 // self.tile_px * self.ntx)

    def aligned(self, image, dtype=None, where=True) -> np.ndarray:
        """``image`` (the crop's shape) in a zeroed aligned frame, where ``where`` holds."""
        out = np.zeros((self.a1 - self.a0, self.ntx * self.tile_px),
                       image.dtype if dtype is None else dtype)
        np.copyto(self.crop_of(out), image, where=where)
        return out

    def tile_view(self, aligned: np.ndarray) -> np.ndarray:
        """The aligned frame as (tile rows, tile_px, ntx, tile_px) blocks (a view)."""
        t = self.tile_px
        return aligned.reshape(aligned.shape[0] // t, t, self.ntx, t)

    def per_tile(self, reduce, aligned: np.ndarray) -> np.ndarray:
        """``reduce`` (np.sum, np.max) over each tile of an aligned frame, tile ids' order.

        First down each tile's column (over contiguous rows, vectorised across the frame's
        width), then along each tile's row: several times faster than one reduction over
        both pixel axes of the blocks.  The same values for the maxima and for sums of
        small integer counts (exact in any order).
        """
        t = self.tile_px
        columns = reduce(self.tile_view(aligned), axis=1)
        return reduce(columns.reshape(-1, self.ntx, t), axis=2).ravel()

    def strided_values(self, per_tile: ArrayLike, tile_row: np.ndarray,
                       stride: int) -> np.ndarray:
        """Per-tile values at every ``stride``-th column of the rows whose tile rows are given.

        Column c lies in tile c // (tile_px / stride) when the stride divides the tile
        side, so each tile's value is repeated over its run of columns rather than
        gathered per pixel; otherwise per pixel.
        """
        rows = np.asarray(per_tile).reshape(self.nty, self.ntx)[tile_row]
        if self.tile_px % stride:
            return rows[:, np.arange(0, self.w, stride) // self.tile_px]
        return np.repeat(rows, self.tile_px // stride, axis=1)[:, :-(-self.w // stride)]

    def crop_of(self, aligned: np.ndarray) -> np.ndarray:
        """The crop's pixels of an aligned frame (a view)."""
        return aligned[self.r0 - self.a0:self.r1 - self.a0, :self.w]


def pixel_count(tile_px: int):
    """The reduction counting a tile's pixels (0 / 1 bytes) along an axis, exactly.

    In uint16 while a tile holds fewer than 2^16 pixels: the narrow type keeps the
    reduction's vectors wide (float32 counts were exact too, at twice the width).
    """
    dtype = np.uint16 if tile_px * tile_px <= np.iinfo(np.uint16).max else np.int64
    return functools.partial(np.add.reduce, dtype=dtype)


def histogram_samples(grid: TileGrid, cm: np.ndarray, active: np.ndarray, inv_w: np.ndarray,
                      stride: int, bins: int):
    """The pixels one scale's tile histograms count: every ``stride``-th row and column.

    Returns the sampled window of the crop (a pair of slices, the strided rows holding a
    counted pixel), and per pixel of that window the first histogram cell of its tile
    (tiles numbered among the active ones) and the tile's bins per gradient unit (float32).
    Pixels not counted (outside the region or in an inactive tile) get the scale 0 and the
    cells of one spare histogram after the active tiles' (``tile_histograms`` drops it), so
    that a scale's values are read straight off the strided window, without a gather.
    Computed once per stride and reused by every scale of that stride.  Then the window's
    mask of counted pixels and the stride, from which ``coarser_samples`` takes a coarser
    stride's.
    """
    n_act = int(np.count_nonzero(active))
    spare = n_act * bins
    tile_row = (np.arange(0, grid.r1 - grid.r0, stride) + grid.r0) // grid.tile_px
    keep = cm[::stride, ::stride] & grid.strided_values(active, tile_row, stride)
    held = np.flatnonzero(keep.any(axis=1))
    i0, i1 = (int(held[0]), int(held[-1]) + 1) if held.size else (0, 0)
    keep = keep[i0:i1]
    tile_row = tile_row[i0:i1]
    # Int32 cells (a frame's tiles hold far fewer than 2^31 cells): the per-scale
    # conversion of the bins from float32 is then a vector instruction, not a loop.
    first_cell = (np.cumsum(active) - 1) * bins
    offsets = np.where(keep, grid.strided_values(first_cell, tile_row, stride),
                       spare).astype(np.int32)
    scale_px = np.where(keep, grid.strided_values(inv_w.astype(np.float32), tile_row, stride),
                        np.float32(0.0))
    window = (slice(i0 * stride, i1 * stride, stride), slice(None, None, stride))
    return window, offsets, scale_px, keep, stride


def coarser_samples(finer, factor: int):
    """``histogram_samples`` at ``factor`` times the stride of ``finer`` (its result).

    The coarser stride's pixels are every ``factor``-th row and column of the finer one's
    (both start at the crop's first row and column), and so are their tiles' cells and
    scales: sliced out of the finer maps instead of spread over the tiles again.  The
    finer window may start at a row the coarser grid skips; the slices start at the first
    finer row that is also a coarser one.
    """
    window, offsets, scale_px, keep, stride = finer
    coarse = stride * factor
    start = window[0].start
    # The first kept finer row on the coarser grid (a multiple of the coarser stride).
    skip = (-(start // stride)) % factor
    rows = slice(skip, None, factor)
    keep = keep[rows, ::factor]
    held = np.flatnonzero(keep.any(axis=1))
    i0, i1 = (int(held[0]), int(held[-1]) + 1) if held.size else (0, 0)
    rows = slice(skip + i0 * factor, skip + i1 * factor, factor)
    first = start + (skip + i0 * factor) * stride
    window = (slice(first, first + (i1 - i0) * coarse, coarse), slice(None, None, coarse))
    return (window, np.ascontiguousarray(offsets[rows, ::factor]),
            np.ascontiguousarray(scale_px[rows, ::factor]), keep[i0:i1], coarse)


def tile_histograms(image: np.ndarray, window, offsets: np.ndarray, scale_px: np.ndarray,
                    n_tiles: int, bins: int) -> np.ndarray:
    """(n_tiles, bins) histograms of the sampled pixels of ``image``, one ``bincount``.

    The bin is clipped before truncation to an integer: for the non-negative values of a
    blurred gradient, min(trunc(v), bins - 1) and trunc(min(v, bins - 1)) agree, and the
    clip then runs on the float32 values in place.  Uncounted pixels (scale 0, and the
    blurred gradient is finite) fall into the spare histogram, cut off here.  The bins are
    truncated to the integer type of ``offsets``.
    """
    values = np.multiply(image[window], scale_px)
    np.minimum(values, bins - 1, out=values)
    cells = values.astype(offsets.dtype)
    cells += offsets
    counts = np.bincount(cells.ravel(), minlength=(n_tiles + 1) * bins)
    return counts[:n_tiles * bins].reshape(n_tiles, bins)


def grow_from(sub: np.ndarray, image: np.ndarray, cm: np.ndarray, grid: TileGrid,
              threshold: np.ndarray, active: np.ndarray) -> None:
    """Hysteresis in space: add to ``sub`` (in place) the components it touches.

    The components are those of the pixels of active tiles where ``image`` exceeds their
    tile's ``threshold`` (8-connected).  The thresholds are spread over their tiles'
    columns once; the crop's whole tile rows are compared in one broadcast (as blocks of
    tile rows), its cut first and last tile rows apart.  An inactive tile's threshold is
    infinite, which no (finite) blurred value exceeds.
    """
    t = grid.tile_px
    limit = np.where(active, float32_below(threshold), np.float32(np.inf)).astype(np.float32)
    spread = np.repeat(limit.reshape(grid.nty, grid.ntx), t, axis=1)[:, :grid.w]
    low = np.empty(image.shape, bool)
    ch, w = low.shape
    # Crop rows fa .. fb are whole tile rows; the rows before and after them are parts.
    fa = min(-grid.r0 % t, ch)
    fb = fa + (ch - fa) // t * t
    if fa > 0:
        np.greater(image[:fa], spread[grid.r0 // t], out=low[:fa])
    if fb > fa:
        n, first = (fb - fa) // t, (grid.r0 + fa) // t
        np.greater(image[fa:fb].reshape(n, t, w), spread[first:first + n, None, :],
                   out=low[fa:fb].reshape(n, t, w))
    if ch > fb:
        np.greater(image[fb:], spread[(grid.r0 + fb) // t], out=low[fb:])
    low &= cm
    add_touched(sub, low.view(np.uint8))


# Components flood-filled one by one before the whole crop is labelled instead.
MAX_FILLS = 32


def add_touched(sub: np.ndarray, low: np.ndarray) -> None:
    """``sub`` |= the 8-connected components of ``low`` it touches.

    ``low``: contiguous uint8 of 0 and 1, overwritten (filled components become 2).

    The touched components are usually few: each is flood-filled (to 2) from one of the
    touching pixels not yet filled, which visits only its own pixels; past ``MAX_FILLS``
    the crop is labelled once and the touched labels looked up, as many components need.
    """
    seeds = np.flatnonzero(sub & (low != 0))
    flat = low.reshape(-1)
    for _ in range(MAX_FILLS):
        if seeds.size == 0:
            np.logical_or(sub, low == 2, out=sub)
            return
        y, x = divmod(int(seeds[0]), low.shape[1])
        cv2.floodFill(low, None, (x, y), 2, flags=8)
        seeds = seeds[flat[seeds] == 1]
    count, labels = cv2.connectedComponents(low, connectivity=8)
    touched = np.zeros(count, bool)
    touched[labels[sub & (low != 0)]] = True
    touched[0] = False
    sub |= np.take(touched, labels)


def float32_below(values: np.ndarray) -> np.ndarray:
    """The largest float32 not above each value.

    A float32 x exceeds it exactly when x exceeds the value itself, so a float32 image is
    compared with float64 thresholds without converting the image.
    """
    values = np.asarray(values, dtype=np.float64)
    single = values.astype(np.float32)
    return np.where(single > values, np.nextafter(single, np.float32(-np.inf)), single)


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
