"""Objects on the sea horizon: hulls and sails rising above the horizon line from the water.

A distant ship stands on the horizon: its foot is at (or just under) the sea/sky line, its
hull and superstructure above it, often in haze.  The search below the horizon misses it.
Near the horizon both sky and water are nearly constant along a row (parallel to the line),
so a row's own robust background and noise give what is not sky or water there: a column of
pixels that differ from their row by much more than the row's noise.  The band is taken
parallel to the horizon (rectified: one row per offset from the line), so a tilted or
gently curved horizon costs nothing.
"""

import math

import cv2
import numpy as np

from watercraft_vision.core.components import large_components
from watercraft_vision.core.obstacles.boxes import merge_boxes
from watercraft_vision.core.stats import row_median

MAD_TO_SIGMA = 1.4826


def rectified_band(grey, horizon_rows, up_px, down_px):
    """The rows from ``up_px`` above to ``down_px`` below the horizon, one row per offset.

    Sampled with linear interpolation at ``horizon_rows[x] + d``, so that a tilted line
    leaves no staircase of half sky, half sea pixels in the band's rows.

    Returns
    -------
    band : (up_px + down_px + 1, W) float32 ndarray
        ``band[d + up_px, x] = grey(horizon_rows[x] + d, x)``.
    valid : same shape, bool
        Whether that pixel lies inside the image.
    base : (W,) float ndarray
        The horizon row of each column.
    """
    h, w = grey.shape
    base = np.asarray(horizon_rows, dtype=np.float64)
    offsets = np.arange(-int(up_px), int(down_px) + 1, dtype=np.float64)
    rows = (base[None, :] + offsets[:, None]).astype(np.float32)
    cols = np.broadcast_to(np.arange(w, dtype=np.float32)[None, :], rows.shape)
    valid = (rows >= 0) & (rows <= h - 1)
    # Only the rows the band reaches are converted and sampled.  Shifting the float32 rows
    # by a whole row is exact, and so is OpenCV's fixed-point position (row * 32), so the
    # samples are those of the whole image; the replicated border is the image's own.
    finite = bool(np.isfinite(rows).any())
    lo = float(np.nanmin(rows)) if finite else 0.0
    hi = float(np.nanmax(rows)) if finite else h - 1.0
    a0 = int(min(max(math.floor(lo) - 1, 0), h - 1))
    a1 = int(max(min(math.ceil(hi) + 2, h), a0 + 1))
    band = cv2.remap(grey[a0:a1].astype(np.float32), np.ascontiguousarray(cols),
                     rows - np.float32(a0), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)
    return band, valid, base


def row_residual(band, valid, window_px, column_step=4):
    """Each band pixel minus its row's background, and each row's noise (sigma).

    The background is the row's median, refined by a horizontal running mean over
    ``window_px`` of the pixels within 3 sigma of the median (haze and light change slowly
    along the horizon; an object is left out of its own background).  Sigma is the MAD of
    the residual (times 1.4826).  Medians are taken on every ``column_step``-th column.

    Returns
    -------
    residual : float32 ndarray (band's shape)
    sigma : (rows, 1) float32 ndarray
    """
    sub = band[:, ::column_step]
    med = row_median(sub)
    spread = MAD_TO_SIGMA * row_median(np.abs(sub - med)) + 0.5
    inliers = ((np.abs(band - med) < 3.0 * spread + 2.0) & valid).astype(np.float32)
    k = max(int(window_px) | 1, 3)
    num = cv2.blur(band * inliers, (k, 1), borderType=cv2.BORDER_REFLECT)
    den = cv2.blur(inliers, (k, 1), borderType=cv2.BORDER_REFLECT)
    # num / max(den, 1e-6) where den > 0.05, the median elsewhere, in num's buffer.
    filled = den > 0.05
    np.divide(num, np.maximum(den, 1e-6, out=den), out=num)
    np.copyto(num, med, where=~filled)
    residual = band - num
    sigma = MAD_TO_SIGMA * row_median(np.abs(residual[:, ::column_step]))
    return residual.astype(np.float32, copy=False), sigma.astype(np.float32, copy=False)


def judged_components(stats, width, min_area_px, min_height_px, max_width_px, lowest_allowed):
    """Labels (1 ..) of the components worth the clutter test, in label order.

    The size and place tests of ``horizon_objects`` on all components at once: a band
    holds dozens of specks of haze and compression noise, and only a few pass.  A
    component cut by the image's side is not judged: its row background is one-sided
    there, and a camera's border columns (a dark or bright strip) look exactly like a
    mast.  One floating above ``lowest_allowed`` (its lowest band row) is a bird or a cloud.
    """
    x, y, bw, bh, area = (stats[1:, i] for i in range(5))
    keep = (area >= min_area_px) & (bh >= min_height_px) & (bw <= max_width_px)
    keep &= (x != 0) & (x + bw != width)
    keep &= y + bh - 1 >= lowest_allowed
    return (np.flatnonzero(keep) + 1).tolist()


def horizon_objects(grey, horizon_rows, up=0.12, down=0.02, k_sigma=4.0, min_contrast=5.0,
                    window=0.08, foot_above=0.05, max_width=0.3, min_area_px=60,
                    min_height_px=5, clutter_window=0.1, clutter_max=0.05, merge_px=6,
                    clutter_count=0, min_box_height=0.0):
    """Boxes of objects standing on the horizon line (working resolution).

    Parameters
    ----------
    grey : (H, W) uint8 ndarray
    horizon_rows : (W,) float array
        The horizon's row at each column.
    up, down : float
        The band searched: from ``up`` H above the horizon to ``down`` H below it (a ship's
        height in the frame is at most a tenth of it once it is far enough to sit on the
        horizon; nearer ships are below it, the boundary test's business).
    k_sigma, min_contrast : float
        A pixel is not sky or water when it differs from its row's background by more than
        both ``k_sigma`` times the row's noise and ``min_contrast`` grey levels (JPEG blocks
        in a hazy sky are a level or two).
    window : float
        Width of the running background, share of W.
    foot_above : float
        An object's lowest pixel must lie no more than this share of H above the horizon:
        it rises from the water (birds and clouds float).
    max_width : float
        Wider components (share of W) are the shore or a coast on the horizon, not a vessel.
    min_area_px, min_height_px : int
        Smallest object (pixels, rows).  Components touching the image's left or right
        side are not judged.
    clutter_window, clutter_max : float
        A component whose neighbourhood (``clutter_window`` W on each side, the whole band)
        holds more than ``clutter_max`` of other off-background pixels stands in clutter: a
        town, a quay, a bridge on the horizon.
    merge_px : int
        Boxes closer than this are one object (a ship's hull and superstructure).
    clutter_count : int
        After merging, a box with at least this many other boxes within
        ``clutter_window`` W stands in a row of fixed things (lamp posts on a bridge,
        buildings of a waterfront); 0 = no such test.
    min_box_height : float
        After merging, boxes lower than this share of H are dropped: the seams of haze
        layers and strips of compression blocks along the line are a few rows high, a
        hull the camera can tell from them is taller (0 = no such test).

    Returns
    -------
    boxes : list of (x, y, w, h, area)
    mask : (H, W) bool ndarray
        The kept objects' pixels.
    """
    h, w = grey.shape
    up_px, down_px = int(round(up * h)), int(round(down * h))
    mask = np.zeros((h, w), bool)
    if up_px + down_px < 3:
        return [], mask
    band, valid, base = rectified_band(grey, horizon_rows, up_px, down_px)
    residual, sigma = row_residual(band, valid, window * w)
    level = np.maximum(k_sigma * sigma, min_contrast)
    off = ((np.abs(residual) > level) & valid).astype(np.uint8)
    off = cv2.morphologyEx(off, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    count, labels, big, big_stats = large_components(off, min_area_px)
    if count <= 1:
        return [], mask
    # Statistics only of the components large enough to be judged (the band's specks
    # fail on their area): the others keep a zero row, which no test passes.
    stats = np.zeros((count, 5), np.int64)
    stats[big] = big_stats
    per_column = np.concatenate([[0], np.cumsum(off.sum(axis=0, dtype=np.int64))])
    reach = int(clutter_window * w)
    lowest_allowed = up_px - foot_above * h       # band row of the highest allowed foot
    boxes = []
    for k in judged_components(stats, w, min_area_px, min_height_px, max_width * w,
                               lowest_allowed):
        x, y, bw, bh, area = (int(v) for v in stats[k])
        x0, x1 = max(x - reach, 0), min(x + bw + reach, w)
        others = per_column[x1] - per_column[x0] - area
        if others > clutter_max * max((x1 - x0 - bw) * off.shape[0], 1):
            continue
        piece = labels[y:y + bh, x:x + bw] == k
        rr, cc = np.nonzero(piece)
        img_rows = np.round(base[x + cc] + (y + rr - up_px)).astype(int)
        inside = (img_rows >= 0) & (img_rows < h)
        mask[img_rows[inside], x + cc[inside]] = True
        top, bottom = int(img_rows.min()), int(img_rows.max())
        boxes.append((x, max(top, 0), bw, min(bottom, h - 1) - max(top, 0) + 1, area))
    boxes = merge_boxes([], boxes, merge_px)
    if clutter_count > 0 and len(boxes) > clutter_count:
        centres = np.array([b[0] + b[2] / 2.0 for b in boxes])
        near = (np.abs(centres[:, None] - centres[None, :]) <= reach).sum(axis=1) - 1
        boxes = [b for b, n in zip(boxes, near) if n < clutter_count]
    # After the clutter count: a row of small things on a waterfront is still clutter.
    return [b for b in boxes if b[3] >= min_box_height * h], mask
