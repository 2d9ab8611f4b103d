"""Obstacles in water: boundary edges by Otsu's threshold across scale-space (Algorithm 3).

Pure core (numpy and OpenCV, no rclpy).  The scale-space sweeps themselves (Theorems 1 to
5, Algorithm 3) are in ``scalespace``; the intensity rules in ``rules``; where a box lies
(foot row, bearing, range) in ``geometry``.
"""

import cv2
import numpy as np

from watercraft_vision.core import scalespace as ss
from watercraft_vision.core.camera import CameraModel
from watercraft_vision.core.components import component_stats
from watercraft_vision.core.heap import keep_freed_memory
from watercraft_vision.core.obstacles.boxes import boxes_of_mask
from watercraft_vision.core.obstacles.boxes import merge_boxes
from watercraft_vision.core.obstacles.geometry import obstacle_from_box
from watercraft_vision.core.obstacles.geometry import polygon_mask
from watercraft_vision.core.obstacles.geometry import water_mask_below
from watercraft_vision.core.obstacles.horizon_band import horizon_objects
from watercraft_vision.core.obstacles.params import ObstacleParams
from watercraft_vision.core.obstacles.result import ObstacleResult
from watercraft_vision.core.obstacles.rules import dark_bodies
from watercraft_vision.core.obstacles.rules import is_faint
from watercraft_vision.core.obstacles.rules import is_glint_field
from watercraft_vision.core.obstacles.rules import water_range
from watercraft_vision.core.obstacles.wakes import hull_of_wake
from watercraft_vision.core.tiled_sweep import tiled_sweep


def row_normalised(gradient, region, band_px=16, floor=1e-3):
    """Gradient divided by the mean water-texture gradient of its row band.

    Parameters
    ----------
    gradient : (H, W) float32 ndarray
        Gradient magnitude, zero outside ``region``.
    region : (H, W) bool ndarray
        The water region.
    band_px : int
        Height of the row band (a box filter over rows) the mean is taken over.
    floor : float
        Lower bound of the mean (grey levels per pixel): a flat band does not blow up.

    Returns
    -------
    (H, W) float32 ndarray
        |grad| in units of the local mean texture gradient.

    Notes
    -----
    Perspective shrinks water texture towards the horizon, so its gradient statistics
    change with the row; in units of the row's own mean the texture is (nearly) stationary,
    the continuous texture of Theorem 10, and an obstacle's boundary is the rare, strong
    class of Theorems 2 to 4 wherever it stands.
    """
    h = gradient.shape[0]
    r0, r1 = region_rows(region)
    # Rows without water hold no gradient (zero outside the region): they add nothing to
    # the sums and stay zero, so only the water's rows are summed and divided.
    sums = np.zeros(h, np.float64)
    counts = np.zeros(h, np.float64)
    sums[r0:r1] = gradient[r0:r1].sum(axis=1, dtype=np.float64)
    counts[r0:r1] = np.count_nonzero(region[r0:r1], axis=1)
    k = np.ones(max(int(band_px), 1)) / max(int(band_px), 1)
    sums_s = np.convolve(sums, k, mode='same')
    counts_s = np.convolve(counts, k, mode='same')
    with np.errstate(divide='ignore', invalid='ignore'):
        mean = np.where(counts_s > 0, sums_s / np.maximum(counts_s, 1e-9), 1.0)
    mean = np.maximum(mean, floor).astype(np.float32)
    out = np.zeros(gradient.shape, np.float32)
    np.divide(gradient[r0:r1], mean[r0:r1, None], out=out[r0:r1])
    return out


def region_rows(region):
    """First and one-past-last row holding a region pixel ((0, 0) for an empty region)."""
    rows = np.flatnonzero(region.any(axis=1))
    return (int(rows[0]), int(rows[-1]) + 1) if rows.size else (0, 0)


def region_gradient(grey, region):
    """``sobel_magnitude(grey)`` inside ``region``, zero outside it (float32).

    Only the region's rows (and one row either side, the operator's reach) are filtered:
    below a horizon that is about half the frame, and the values are those of the whole
    image's gradient, the replicated border falling where the image's own does.
    """
    h, w = grey.shape
    r0, r1 = region_rows(region)
    grad = np.zeros((h, w), np.float32)
    if r1 <= r0:
        return grad
    a0, a1 = max(r0 - 1, 0), min(r1 + 1, h)
    part = ss.sobel_magnitude(grey[a0:a1])
    # Copied where the region holds into the zeroed frame: no temporary of the rows.
    np.copyto(grad[r0:r1], part[r0 - a0:r1 - a0], where=region[r0:r1])
    return grad


def _empty_sweep(bins):
    return ss.SweepResult.flat(bins=bins)


def water_with_holes(water):
    """The water mask with the non-water blobs it encloses filled in (bool, same shape).

    An obstacle standing in the water is a hole in the water mask; the boundary test must
    see it and the water around it together.  Holes touching the image border are not
    enclosed and stay out.
    """
    water = np.asarray(water).astype(bool)
    holes = (~water).astype(np.uint8)
    count, labels, stats = component_stats(holes, connectivity=4)
    h, w = water.shape
    out = water.copy()
    for k in range(1, count):
        x, y, bw, bh, _ = (int(v) for v in stats[k])
        if x > 0 and y > 0 and x + bw < w and y + bh < h:
            out[y:y + bh, x:x + bw] |= labels[y:y + bh, x:x + bw] == k
    return out


class ObstacleDetector:
    """Obstacles in water by Otsu's threshold across scale-space (Algorithm 3 and beyond).

    Parameters
    ----------
    variant : {'improved', 'faithful'} or ObstacleParams
        A preset by name (``ObstacleParams.faithful()`` / ``ObstacleParams.improved()``) or
        the parameters themselves.
        ``'faithful'``: Algorithm 3 as written over the whole water region (raw Sobel
        magnitude, t = 0.1 .. 12 step 0.1, 255 bins over 0 .. max, the first rise followed
        to its maximum; the mask is every pixel over the OT at that scale), computed by
        ``fast_sweep`` (same decision as ``reference_sweep``).
        ``'improved'`` (measured on ../shared/data): the gradient in units of its row's
        mean water texture (``row_normalised``); the region cut into 32 px tiles, one OT
        trace per tile (``tiled_sweep``: the boundary is rare in a tile while it is lost
        among all the water's and shore's edges over the whole region); a tile holds an
        interface when its trace reaches ``tile_contrast`` (3) times the background trace
        (median trace of the tiles of its row band) at some scale of t = 1, 2, 4, 6, 8 (a
        strong boundary is split off by Otsu at the first scale already, so its own trace
        only falls and the faithful "rise" misses it; against the texture's trace it stands
        out); hysteresis in space from those tiles (``tile_grow_contrast`` 2.5); components
        merged within 8 px and of at least 40 edge pixels.  Then the intensity rules
        (``rules``): glint fields dropped, dark bodies ringed by water added; k-of-n
        persistence of the candidates that passed them.
    **overrides
        Fields of ``ObstacleParams`` replacing the preset's.

    Raises
    ------
    ValueError
        An unknown variant or parameter, or a bad value.
    """

    def __init__(self, variant='improved', **overrides):
        if isinstance(variant, ObstacleParams):
            self.params = variant.replace(**overrides) if overrides else variant
        else:
            self.params = ObstacleParams.preset(variant, **overrides)
        self._history = []
        # Image-sized temporaries every frame: keep their pages in the process (page
        # faults were about a quarter of this stage's CPU time).
        keep_freed_memory()

    @property
    def variant(self):
        """'improved' or 'faithful'."""
        return self.params.variant

    def reset(self):
        """Forget the frames kept for persistence."""
        self._history = []

    # -- the steps -------------------------------------------------------------------------

    def _working(self, grey, region):
        h, w = grey.shape
        max_width = self.params.max_width
        if max_width and w > max_width:
            f = max_width / float(w)
            size = (int(round(w * f)), max(int(round(h * f)), 1))
            grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
            region = cv2.resize(region.astype(np.uint8), size,
                                interpolation=cv2.INTER_NEAREST).astype(bool)
            return grey, region, f
        return grey, region, 1.0

    def boundary_mask(self, grey, region, gradient=None):
        """Boundary mask at working resolution and the sweep it came from.

        ``gradient``: ``region_gradient(grey, region)`` when already computed.

        Returns
        -------
        mask : (h, w) bool ndarray
        sweep : SweepResult
        """
        p = self.params
        grad = region_gradient(grey, region) if gradient is None else gradient
        if p.variant == 'improved':
            grad = row_normalised(grad, region, p.row_band_px)
        bins = int(p.bins)
        # The gradient is zero outside the region and never negative: its maximum over
        # the frame is the region's, without gathering the region's pixels.
        hi = float(grad.max()) if region.any() else 0.0
        if not hi > 0:
            return np.zeros(grey.shape, bool), _empty_sweep(bins)
        if p.variant == 'improved':
            return self._tiled(grad, region)
        bin_width = hi / bins
        min_rise = max(float(p.min_rise_bins) - 0.5, 0.0) * bin_width
        sweep = ss.fast_sweep(grad, region, scales=p.scales, bins=bins, value_range=(0.0, hi),
                              min_rise=min_rise)
        if not sweep.rose:
            return np.zeros(grey.shape, bool), sweep
        values = ss.blurred_at(grad, sweep.scale)
        return (values > sweep.threshold) & region, sweep

    def _tiled(self, grad, region):
        p = self.params
        ts = tiled_sweep(grad, region, int(p.tile_px), p.scales, int(p.bins),
                            float(p.min_rise_bins), float(p.tile_min_fill),
                            contrast=p.tile_contrast, grow_contrast=p.tile_grow_contrast)
        scales = np.asarray(ts.scales)
        rising = np.flatnonzero(ts.index >= 0)
        if rising.size == 0:
            # The finite traces hold no NaN: their plain median is the NaN-aware one's, at
            # a tenth of its cost (``nanmedian`` goes through masked arrays on small input).
            finite = np.isfinite(ts.thresholds).all(axis=1)
            trace = np.median(ts.thresholds[finite], axis=0) if finite.any() else \
                np.zeros(scales.size)
            return np.zeros(grad.shape, bool), ss.SweepResult(
                scales, trace, False, None, None, None, float('nan'), (0.0, 0.0))
        # Report the tile whose inflection is highest in threshold (the strongest edge).
        best = rising[np.argmax(ts.thresholds[rising, ts.index[rising]])]
        k = int(ts.index[best])
        sweep = ss.SweepResult(scales, ts.thresholds[best], True, k, float(scales[k]),
                               float(ts.thresholds[best, k]), float(ts.bin_width[best]),
                               (0.0, float(ts.bin_width[best] * int(p.bins))))
        return ts.mask & region, sweep

    def _apply_rules(self, small, region, mask, boxes, horizon, f, camera_height_m):
        """Glint fields out, dark bodies in (the improved variant's intensity rules)."""
        p = self.params
        grey_u8 = small if small.dtype == np.uint8 else \
            np.clip(np.round(small), 0, 255).astype(np.uint8)
        candidates = np.zeros(region.shape, bool)
        for x, y, bw, bh, _ in boxes:
            candidates[y:y + bh, x:x + bw] = True
        lo, hi = water_range(grey_u8, region, p.range_band_px, p.range_tail, p.range_margin,
                             exclude=candidates)
        if p.glint_max_share > 0 and boxes:
            boxes = [b for b in boxes if not is_glint_field(
                b, grey_u8, region, hi, p.glint_max_share, p.glint_min_px,
                p.glint_context_px)]
        if p.dark_bodies:
            horizon_rows = None
            if horizon is not None and getattr(horizon, 'found', False):
                cols = np.arange(region.shape[1], dtype=float) / f
                horizon_rows = np.asarray(horizon.row_at(cols), dtype=float) * f
            bodies, outline = dark_bodies(grey_u8, region, lo, hi, p.body_open_px,
                                          p.body_min_area_px, p.body_ring_px,
                                          p.body_ring_water, p.body_min_size_m,
                                          camera_height_m, horizon_rows)
            if bodies:
                boxes = merge_boxes(boxes, bodies, int(p.merge_px))
                mask = mask | outline
        return mask, boxes

    def detect(self, grey, horizon=None, camera=None, camera_height_m=1.0, water_mask=None,
               water_blobs=()):
        """Find the obstacles in the water of one frame.

        Parameters
        ----------
        grey : (H, W) uint8 (or float) ndarray
            The PSI (mono8).  NaN / inf are treated as 0.
        horizon : HorizonResult or None
            Without ``water_mask`` the water region is below it (None or not found: the
            whole image); objects rising above it are searched along it.
        camera : CameraModel or None
            For bearings; None: an ideal camera of ``horizontal_fov_deg``.
        camera_height_m : float
            Camera height above the water (m), for ranges on a flat sea.
        water_mask : (H, W) bool ndarray, optional
            The free water (e.g. a water model's mask, non-zero = water): the boundary
            test searches it and the blobs it encloses instead of everything below the
            horizon.
        water_blobs : sequence of (x, y, w, h), optional
            Non-water blobs inside the water (full-resolution boxes, e.g. a water model's):
            obstacle candidates, judged by the same rules.

        Returns
        -------
        ObstacleResult
            Boxes at full resolution, the boundary mask (255 = edge), the chosen scale
            (variance t in working-resolution pixels^2) and threshold, and the trace.

        Raises
        ------
        ValueError
            When ``grey`` is not a 2-D image, or ``water_mask`` is not of its size.
        """
        grey = np.asarray(grey)
        if grey.ndim == 3 and grey.shape[2] == 1:
            grey = grey[:, :, 0]
        if grey.ndim != 2:
            raise ValueError(f'obstacle detection needs a grey (H, W) image, got {grey.shape}')
        h, w = grey.shape
        if water_mask is not None and np.shape(water_mask) != (h, w):
            raise ValueError(f'water_mask shape {np.shape(water_mask)} != image shape {(h, w)}')
        if h < 8 or w < 8:
            return ObstacleResult.empty(w, h)
        if grey.dtype != np.uint8:
            grey = np.nan_to_num(grey.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        p = self.params
        if water_mask is None:
            region = water_mask_below(horizon, w, h, p.horizon_margin_px)
        else:
            region = water_with_holes(water_mask)
        hull = polygon_mask(p.hull_polygon, w, h) if p.hull_polygon else None
        if hull is not None:
            region &= ~hull
        small, region_s, f = self._working(grey, region)
        raw = region_gradient(small, region_s)
        mask, sweep = self.boundary_mask(small, region_s, raw)
        boxes = boxes_of_mask(mask, p.merge_px, p.min_area_px)
        boxes = merge_boxes(boxes, self._blob_boxes(water_blobs, f, small.shape),
                            int(p.merge_px))
        if p.glint_max_share > 0 or p.dark_bodies:
            mask, boxes = self._apply_rules(small, region_s, mask, boxes, horizon, f,
                                            camera_height_m)
        if p.min_edge_grey > 0 and boxes:
            boxes = [b for b in boxes if not is_faint(b, raw, region_s, p.min_edge_grey)]
        if p.wake_min_aspect > 0 and boxes:
            boxes = [hull_of_wake(b, mask, p.wake_min_aspect, p.wake_tall_share,
                                  p.wake_max_hull_share) for b in boxes]
        if p.horizon_objects and horizon is not None and getattr(horizon, 'found', False):
            mask, boxes = self._add_horizon_objects(small, mask, boxes, horizon, f, hull)
        boxes = self._persistent(mask, boxes)
        if camera is None:
            camera = CameraModel.from_fov(w, h, p.horizontal_fov_deg)
        obstacles = [obstacle_from_box(b, f, horizon, camera, camera_height_m, w, h,
                                       p.danger_range_m) for b in boxes]
        kept = np.zeros(mask.shape, bool)
        for x, y, bw, bh, _ in boxes:
            kept[y:y + bh, x:x + bw] |= mask[y:y + bh, x:x + bw]
        full = kept.view(np.uint8) * np.uint8(255)
        if f != 1.0:
            full = cv2.resize(full, (w, h), interpolation=cv2.INTER_NEAREST)
        return ObstacleResult(obstacles, full, sweep.scale, sweep.threshold,
                              sweep.scales, sweep.thresholds)

    @staticmethod
    def _blob_boxes(blobs, f, shape):
        h, w = shape
        out = []
        for blob in blobs or ():
            x, y, bw, bh = (float(v) for v in blob[:4])
            x0, y0 = max(int(x * f), 0), max(int(y * f), 0)
            x1, y1 = min(int(np.ceil((x + bw) * f)), w), min(int(np.ceil((y + bh) * f)), h)
            if x1 > x0 and y1 > y0:
                out.append((x0, y0, x1 - x0, y1 - y0, 2 * (x1 - x0 + y1 - y0)))
        return out

    def _add_horizon_objects(self, small, mask, boxes, horizon, f, hull):
        p = self.params
        grey_u8 = small if small.dtype == np.uint8 else \
            np.clip(np.round(small), 0, 255).astype(np.uint8)
        cols = np.arange(small.shape[1], dtype=float) / f
        rows = np.asarray(horizon.row_at(cols), dtype=float) * f
        rows = np.where(np.isfinite(rows), rows, -1e6)
        found, on_line = horizon_objects(
            grey_u8, rows, p.band_up, p.band_down, p.band_k_sigma, p.band_min_contrast,
            p.band_window, p.band_foot_above, p.band_max_width, p.band_min_area_px,
            p.band_min_height_px, clutter_max=p.band_clutter_max, merge_px=p.merge_px,
            clutter_count=p.band_clutter_count, min_box_height=p.band_min_box_height)
        if hull is not None and found:
            hull_s = cv2.resize(hull.astype(np.uint8), (small.shape[1], small.shape[0]),
                                interpolation=cv2.INTER_NEAREST) > 0
            found = [b for b in found if not hull_s[b[1] + b[3] // 2, b[0] + b[2] // 2]]
        if not found:
            return mask, boxes
        edges = on_line & ~cv2.erode(on_line.astype(np.uint8), np.ones((3, 3), np.uint8),
                                     borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
        return mask | edges, merge_boxes(boxes, found, int(p.merge_px))

    def _persistent(self, mask, boxes):
        k, n = int(self.params.persistence_k), int(self.params.persistence_n)
        if n <= 1:
            return boxes
        seen = mask
        if self.params.persistence_of == 'candidates':
            # What was seen is what passed the rules, not every edge pixel: a glint speck
            # dropped as part of a field last frame does not confirm one kept now.
            seen = np.zeros(mask.shape, bool)
            for x, y, bw, bh, _ in boxes:
                seen[y:y + bh, x:x + bw] |= mask[y:y + bh, x:x + bw]
        grown = cv2.dilate(seen.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
        history = [m for m in self._history if m.shape == mask.shape][-(n - 1):]
        self._history = history + [grown]
        kept = []
        for box in boxes:
            x, y, bw, bh, _ = box
            seen = 1 + sum(bool(m[y:y + bh, x:x + bw].any()) for m in history)
            if seen >= k:
                kept.append(box)
        return kept
