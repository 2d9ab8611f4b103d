"""The intensity rules of the improved variant: the water's range, dark bodies, glint fields.

The thesis's scope for the boundary test is a foreground whose intensity lies outside the
background's range (Syn18).  These rules use that range directly: per row band the water's
grey levels (``water_range``); compact bodies darker than it and ringed by water are
obstacles (``dark_bodies``); a candidate whose bright class is a field of specks, none
dominant, is sun glitter or foam (``is_glint_field``).
"""

import math

import cv2
import numpy as np

from watercraft_vision.core.components import component_labels
from watercraft_vision.core.components import foreground_pixels
from watercraft_vision.core.components import large_components


def water_range(grey, region, band_px=16, tail=0.05, margin=0.7, min_pixels=32,
                exclude=None):
    """Grey-level range of the water per image row, from its row band's tails.

    Parameters
    ----------
    grey : (H, W) uint8 ndarray
        The PSI.
    region : (H, W) bool ndarray
        The water region.
    band_px : int
        Rows per band (perspective changes the water's look with the row, not the column).
    tail : float
        Quantile of each tail: q_lo = quantile(tail), q_hi = quantile(1 - tail) of the band's
        region pixels (a foreground narrower than ``tail`` of the band does not move them).
    margin : float
        The range is widened beyond each tail quantile by ``margin`` times that tail's own
        spread from the median (at least 2 grey levels): lo = q_lo - margin (med - q_lo),
        hi = q_hi + margin (q_hi - med).  For a Gaussian texture, 0.7 puts the fences at
        2.8 standard deviations: a blurred texture's own dark blobs rarely pass them (0.5,
        2.5 sigma, let some through on rough water; 1.0 widens the range past a buoy on
        the bags' rough sea, whose lower tail is long).
    min_pixels : int
        Bands with fewer region pixels (of every other row and column, where the
        statistics are taken) get the range (-1, 256): nothing is outside it.
    exclude : (H, W) bool ndarray, optional
        Pixels left out of the statistics (the candidate obstacles' boxes: the water's
        range is measured on the water, so that a boat spanning half the row band does not
        widen it); a band left with fewer than ``min_pixels`` keeps all its pixels.

    Returns
    -------
    lo, hi : (H,) float32 ndarray
        Grey levels below ``lo`` or above ``hi`` are outside the water's range at that row.

    Notes
    -----
    The method's scope (thesis chapter 5, Syn18): a foreground is separable from the
    background when its intensity lies outside the background's range.  Over the whole
    water region that range spans the near field's dark water and the far field's bright
    haze, so a dark buoy near the horizon lies inside it; per row band it does not.  The
    tails are measured on a histogram (one ``bincount`` over band x grey level).
    """
    h = grey.shape[0]
    band = max(int(band_px), 1)
    rows = np.arange(h) // band
    n_bands = int(rows[-1]) + 1
    lo = np.full(h, -1.0, np.float32)
    hi = np.full(h, 256.0, np.float32)
    if not region.any():
        return lo, hi
    # Every other row and column: a band's tails are as well measured on ~2500 pixels.
    # Only the region's rows (from an even one, the same sample) hold any.
    held = np.flatnonzero(region.any(axis=1))
    r0, r1 = int(held[0]) & ~1, int(held[-1]) + 1
    region = region[r0:r1:2, ::2]
    keys = rows[r0:r1:2, None] * 256 + grey[r0:r1:2, ::2].astype(np.intp)
    hist = np.bincount(keys[region], minlength=n_bands * 256).reshape(n_bands, 256)
    if exclude is not None:
        left_out = region & exclude[r0:r1:2, ::2]
        if left_out.any():
            kept = hist - np.bincount(keys[left_out],
                                      minlength=n_bands * 256).reshape(n_bands, 256)
            enough = kept.sum(axis=1) >= min_pixels
            hist = np.where(enough[:, None], kept, hist)
    cum = np.cumsum(hist, axis=1)
    total = cum[:, -1]
    ok = total >= min_pixels

    def quantile(q):
        return np.argmax(cum >= np.maximum(q * total, 1)[:, None], axis=1).astype(np.float32)

    q_lo, med, q_hi = quantile(tail), quantile(0.5), quantile(1.0 - tail)
    band_lo = np.where(ok, q_lo - margin * np.maximum(med - q_lo, 2.0), -1.0)
    band_hi = np.where(ok, q_hi + margin * np.maximum(q_hi - med, 2.0), 256.0)
    return band_lo[rows].astype(np.float32), band_hi[rows].astype(np.float32)


def dark_bodies(grey, region, lo, hi, open_px=5, min_area_px=25, ring_px=4, ring_water=0.6,
                min_size_m=0.0, camera_height_m=None, horizon_rows=None):
    """Compact bodies darker than the water's range, standing in the water.

    Parameters
    ----------
    grey : (H, W) uint8 ndarray
    region : (H, W) bool ndarray
        The water region.
    lo, hi : (H,) float arrays
        The water's range per row (``water_range``).
    open_px : int
        Diameter of the opening that makes a body compact: streaks and specks thinner than
        this (wave troughs, seams between wavelets) do not survive it.
    min_area_px : int
        Smallest body (pixels after the opening).
    ring_px : int
        Width of the ring around a body that must be water.
    ring_water : float
        Share of the ring's pixels that must be water (in the region and inside the range;
        pixels off the image count as not water): an obstacle is surrounded by water,
        a shore, quay or the image's dark corner is not.
    min_size_m : float
        Smallest obstacle (m, the larger of its width and height) worth a body, with
        ``camera_height_m`` and ``horizon_rows``: on a flat sea an object of size S whose
        foot lies d rows below the horizon spans about S d / h pixels (range h f / d, size
        f S / R), so a near-field blob of a few pixels is texture, not an obstacle.
        0 (or no camera height / horizon) = no size test.  The improved variant takes
        0.1 m: a swimmer's head is about 0.2 m across, of which the dark cap is a part.
    camera_height_m : float, optional
        Camera height above the water (m).
    horizon_rows : (W,) float array, optional
        The horizon's row at each column.

    Returns
    -------
    boxes : list of (x, y, w, h, area)
        One box per body; ``area`` = pixels of its outline.
    outline : (H, W) bool ndarray
        The bodies' outlines (their boundary with the water, the mask's edges).

    Notes
    -----
    The thesis's scope is a foreground whose intensity lies outside the background's range
    (Syn18).  On rough water the row's texture gradients are as strong as a small buoy's
    boundary, so the tile's Otsu trace does not stand out; its intensity still lies far
    outside the water's range.  Only the dark side is taken: the water's own bright outliers
    (sun glitter, foam) are common, its dark ones beyond the tail (with ``margin``) are not;
    bright obstacles are found by their boundary (the tile sweep) and the glitter test.
    """
    h, w = grey.shape
    outline = np.zeros((h, w), bool)
    dark = np.zeros((h, w), np.uint8)
    held = np.flatnonzero(region.any(axis=1))
    if held.size == 0:
        return [], outline
    r0, r1 = int(held[0]), int(held[-1]) + 1
    in_rows = (grey[r0:r1] < lo[r0:r1, None]) & region[r0:r1]
    dark[r0:r1] = in_rows
    rows = r0 + np.flatnonzero(in_rows.any(axis=1))
    if rows.size == 0:
        return [], outline
    if open_px > 1:
        # Only the rows that hold dark pixels (and the opening's reach) are opened.
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (int(open_px), int(open_px)))
        r0, r1 = max(rows[0] - open_px, 0), min(rows[-1] + open_px + 1, h)
        dark[r0:r1] = cv2.morphologyEx(dark[r0:r1], cv2.MORPH_OPEN, k)
    # Statistics only of the bodies large enough (the opening leaves crumbs); they lie in
    # the opened rows, where their pixels are looked for.
    _, labels, big, big_stats = large_components(dark, min_area_px, (r0, r1))
    boxes = []
    need_size = bool(min_size_m > 0 and camera_height_m and camera_height_m > 0
                     and horizon_rows is not None)
    r = max(int(ring_px), 1)
    ring_k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * r + 1, 2 * r + 1))
    edge_k = np.ones((3, 3), np.uint8)
    for k, stats in zip(big.tolist(), big_stats.tolist()):
        x, y, bw, bh, area = stats
        if need_size:
            depression = y + bh - 1 - float(horizon_rows[min(x + bw // 2, w - 1)])
            if max(bw, bh) < min_size_m * depression / camera_height_m:
                continue
        x0, y0, x1, y1 = x - r, y - r, x + bw + r, y + bh + r
        body = np.zeros((bh + 2 * r, bw + 2 * r), np.uint8)
        body[r:r + bh, r:r + bw] = labels[y:y + bh, x:x + bw] == k
        ring = (cv2.dilate(body, ring_k) > 0) & (body == 0)
        cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        g = np.full(body.shape, -1.0, np.float32)
        inside = np.zeros(body.shape, bool)
        g[cy0 - y0:cy1 - y0, cx0 - x0:cx1 - x0] = grey[cy0:cy1, cx0:cx1]
        inside[cy0 - y0:cy1 - y0, cx0 - x0:cx1 - x0] = region[cy0:cy1, cx0:cx1]
        rows = np.clip(np.arange(y0, y1), 0, h - 1)
        water = inside & (g >= lo[rows][:, None]) & (g <= hi[rows][:, None])
        if float(water[ring].mean()) < ring_water:
            continue
        edge = (body > 0) & (cv2.erode(body, edge_k, borderType=cv2.BORDER_CONSTANT,
                                       borderValue=0) == 0)
        e = edge[r:r + bh, r:r + bw]
        outline[y:y + bh, x:x + bw] |= e
        boxes.append((x, y, bw, bh, int(e.sum())))
    return boxes, outline


def is_glint_field(box, grey, region, hi, max_share=0.7, min_px=50, context_px=0):
    """True when a candidate box holds a field of bright specks (sun glitter, foam).

    Parameters
    ----------
    box : (x, y, w, h, area)
    grey : (H, W) uint8 ndarray
    region : (H, W) bool ndarray
    hi : (H,) float array
        The top of the water's range per row (``water_range``).
    max_share : float
        The box is a glint field when its largest bright speck holds less than this share
        of all its bright pixels.  Bright pixels: above ``hi`` and in the box's bright class
        (Otsu's split of its pixels), 8-connected into specks.
    min_px : int
        A box with fewer bright pixels than this is not judged (kept): a handful of pixels
        cannot tell a field of specks from a small body (a distant white boat breaks up
        into a body and crumbs at that size).
    context_px : int
        The box is judged with this margin around it: one speck of the sun's glitter path
        is a coherent blob in its own box, among its neighbours it is one of a field.

    Returns
    -------
    bool

    Notes
    -----
    Specular glitter is the water's own bright outlier: many small specks, brighter than
    the water, none dominant; its blurred gradient still fills a tile with a strong "edge"
    and the boundary sweep finds it.  An obstacle brighter than the water (a white hull, a
    sail) is one coherent body.  A dark body inside a glint field (a swimmer in the sun's
    path) is found on its own by ``dark_bodies``: the field's box would misplace it.
    """
    x, y, bw, bh = (int(v) for v in box[:4])
    c = max(int(context_px), 0)
    x0, y0 = max(x - c, 0), max(y - c, 0)
    x1, y1 = min(x + bw + c, grey.shape[1]), min(y + bh + c, grey.shape[0])
    sub = grey[y0:y1, x0:x1]
    reg = region[y0:y1, x0:x1]
    bright = reg & (sub > hi[y0:y1, None])
    if int(bright.sum()) < min_px:
        return False
    # The specks are the box's bright class: the water's range alone would let dense
    # glitter merge into blobs where it spans the whole row band.
    level, _ = cv2.threshold(sub[reg].reshape(1, -1), 0, 255,
                             cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    bright &= sub > level
    total = int(bright.sum())
    if total < min_px:
        return False
    # Only the specks' areas are needed: counted off the labels.
    count, labels = component_labels(bright, connectivity=8)
    areas = np.bincount(foreground_pixels(bright, labels)[1], minlength=count)
    return float(areas[1:].max()) < max_share * total


def is_faint(box, gradient, region, min_grey, quantile=0.95):
    """True when a candidate's strongest edges are weaker than ``min_grey`` grey levels/px.

    Parameters
    ----------
    box : (x, y, w, h, area)
    gradient : (H, W) float ndarray
        The Sobel magnitude of the grey image (``scalespace.sobel_magnitude``: grey levels
        per pixel, a unit ramp gives 1), not normalised by the row's texture.
    region : (H, W) bool ndarray
        The water region; only its pixels in the box are judged.
    min_grey : float
        Least ``quantile`` of the box's gradient.  The Sobel magnitude of a step of A grey
        levels peaks at A / 2, so ``min_grey`` g asks for a boundary step of about 2 g.
    quantile : float

    Returns
    -------
    bool

    Notes
    -----
    The boundary test works on the gradient in units of its row's water texture, which
    makes the obstacle's edge "strong" relative to the texture wherever it stands.  Where
    the water has almost no texture (haze towards the horizon, a glassy sea) that unit is a
    grey level or less, and the grey image's own noise (the PSI amplifies compression
    blocks) becomes rare and strong in it.  An obstacle's boundary is a real step in
    intensity as well: this floor keeps the thesis's "rare and strong" in absolute terms.
    """
    x, y, bw, bh = (int(v) for v in box[:4])
    inside = region[y:y + bh, x:x + bw]
    n = int(np.count_nonzero(inside))
    if n == 0:
        return False
    patch = gradient[y:y + bh, x:x + bw]
    # The quantile is never computed when counts decide: ``np.quantile`` partitions the
    # whole box, a count of the values below the floor is one comparison per pixel.
    floor = np.float64(min_grey)
    below = int(np.count_nonzero((patch < floor) & inside))
    not_below = int(np.count_nonzero((patch >= floor) & inside))
    verdict = None if below + not_below != n else quantile_below(below, n, quantile)
    if verdict is None:
        return float(np.quantile(patch[inside], quantile)) < float(min_grey)
    return verdict


def quantile_below(below, n, quantile):
    """Whether the (linear) quantile of n values is below a floor that ``below`` are under.

    That quantile interpolates between the sorted values at floor(q (n - 1)) and the next
    one and never leaves them: it is below the floor when both are (more than the upper
    index's count of values below it), not below when neither is.  None when the floor
    lies between the two (the interpolation decides); the indices are taken with a margin
    for the rounding of q (n - 1).
    """
    position = float(quantile) * (n - 1)
    lower = math.floor(position - 1e-6)
    upper = math.floor(position + 1e-6) + 1
    if below >= upper + 1:
        return True
    if below <= lower:
        return False
    return None
