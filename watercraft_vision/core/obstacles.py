"""Obstacles in water: boundary edges by Otsu's threshold across scale-space (chapter 5/6).

Pure core (numpy and OpenCV, no rclpy).  Image coordinates: x = column, y = row, origin
top-left.  Bearings are REP 103 (camera body frame, left of the optical axis positive).
The scale-space sweeps themselves (Theorems 1 to 5, Algorithm 3) are in ``scalespace``.
"""

from dataclasses import dataclass
from dataclasses import field
import math

import cv2
import numpy as np

from watercraft_vision.core.components import component_stats
from watercraft_vision.core.otsu import threshold_otsu


@dataclass
class Obstacle:
    """One obstacle standing on (or in) the water.

    Attributes
    ----------
    bbox : tuple of int
        ``(x, y, w, h)`` pixel box, origin top-left.
    foot_row : float
        Image row where the obstacle meets the water (bottom of its boundary edges).
    bearing_rad : float
        Bearing of the box centre column, REP 103 (left positive), undistorted.
    range_m : float or None
        Distance on a flat sea from the depression of ``foot_row`` below the horizon;
        None when it cannot be estimated (foot at or above the horizon, no horizon).
    area_px : int
        Boundary-edge pixels in the component(s) of this obstacle.
    """

    bbox: tuple
    foot_row: float
    bearing_rad: float
    range_m: float | None
    area_px: int


@dataclass
class ObstacleResult:
    """Output of one obstacle step.

    Attributes
    ----------
    obstacles : list of Obstacle
    mask : (H, W) uint8 ndarray
        255 = boundary edge between an obstacle and the water, 0 elsewhere.
    scale : float or None
        Scale (variance t, pixels^2) chosen at the upper point of inflection; None when the
        trace never rose ("no discontinuity").
    threshold : float or None
        Otsu threshold at that scale; None with ``scale``.  Units: grey levels per pixel
        (``sobel_magnitude``) for the faithful variant; multiples of the row's mean water
        texture gradient (``row_normalised``) for the improved one, whose scale and
        threshold are those of the deciding tile with the strongest boundary.
    trace_scales, trace_thresholds : (K,) float ndarray
        The OT trace (scale, threshold) that the decision was taken on.
    """

    obstacles: list = field(default_factory=list)
    mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.uint8))
    scale: float | None = None
    threshold: float | None = None
    trace_scales: np.ndarray = field(default_factory=lambda: np.zeros(0))
    trace_thresholds: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @classmethod
    def empty(cls, width, height):
        """No obstacle, an all-zero mask of the image size."""
        return cls(mask=np.zeros((int(height), int(width)), np.uint8))


VARIANTS = ('improved', 'faithful')

# Defaults of the improved variant (chosen on ../shared/data, see the issue note).
IMPROVED_DEFAULTS = dict(
    scales=(1.0, 2.0, 4.0, 6.0, 8.0),
    bins=128,
    max_width=1280,
    horizon_margin_px=3.0,
    normalise='row',
    row_band_px=16,
    min_rise_bins=1.0,
    min_area_px=40,
    merge_px=8,
    persistence_k=1,
    persistence_n=1,
    rethreshold=False,
    hysteresis=False,
    tile_px=32,
    tile_contrast=3.0,
    tile_grow_contrast=2.5,
    dark_bodies=True,
    glint_max_share=0.7,
    glint_context_px=32,
    persistence_of='candidates',
)

# Parameters both variants accept; the variants' own defaults override them.
COMMON_DEFAULTS = dict(
    value_range=None, hysteresis_factor=2.0, horizontal_fov_deg=60.0,
    tile_px=None, tile_min_fill=0.25, tile_min_rise_rel=0.0, tile_min_threshold=0.0,
    tile_contrast=None, tile_background_rows=1, tile_decision_min_scale=0.0,
    tile_contrast_large=None, tile_grow_contrast=None, tile_background_quantile=0.5,
    tile_max_share=1.0,
    water='none', water_block_px=8, water_max_step=6.0, water_texture_factor=3.0,
    water_erode_blocks=1, water_like_seed=False, water_close_blocks=3,
    foot_on_water=False, foot_px=6, foot_tolerance=2.0, min_largest_share=0.0,
    outside_share=0.0, outside_percentiles=(1.0, 99.0),
    range_band_px=16, range_tail=0.05, range_margin=0.7,
    dark_bodies=False, body_open_px=5, body_min_area_px=25, body_ring_px=4,
    body_ring_water=0.6, body_min_size_m=0.1,
    glint_max_share=0.0, glint_min_px=50, glint_context_px=0, persistence_of='mask',
)

FAITHFUL_DEFAULTS = dict(
    scales=tuple(np.round(np.arange(1, 121) * 0.1, 10)),
    bins=255,
    max_width=None,
    horizon_margin_px=2.0,
    normalise='none',
    row_band_px=16,
    min_rise_bins=0.0,
    min_area_px=1,
    merge_px=0,
    persistence_k=1,
    persistence_n=1,
    rethreshold=False,
    hysteresis=False,
)


def water_mask_below(horizon, width, height, margin_px=2.0):
    """Pixels below the horizon (by more than ``margin_px`` rows): the water region.

    Parameters
    ----------
    horizon : HorizonResult or None
        Anything with ``found`` and ``row_at(x)``; None or not found gives the whole image.
    width, height : int
    margin_px : float
        Rows skipped under the horizon so that its own edge is not taken for an obstacle.

    Returns
    -------
    (H, W) bool ndarray
    """
    if horizon is None or not getattr(horizon, 'found', False):
        return np.ones((height, width), bool)
    rows = np.asarray(horizon.row_at(np.arange(width, dtype=float)), dtype=float)
    rows = np.where(np.isfinite(rows), rows, height)
    return np.arange(height, dtype=float)[:, None] > rows[None, :] + margin_px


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
    sums = (gradient * region).sum(axis=1, dtype=np.float64)
    counts = region.sum(axis=1).astype(np.float64)
    k = np.ones(max(int(band_px), 1)) / max(int(band_px), 1)
    sums_s = np.convolve(sums, k, mode='same')
    counts_s = np.convolve(counts, k, mode='same')
    with np.errstate(divide='ignore', invalid='ignore'):
        mean = np.where(counts_s > 0, sums_s / np.maximum(counts_s, 1e-9), 1.0)
    mean = np.maximum(mean, floor).astype(np.float32)
    return gradient / mean[:, None]


class ObstacleDetector:
    """Obstacles in water by Otsu's threshold across scale-space (Algorithm 3 and beyond).

    Parameters
    ----------
    variant : {'improved', 'faithful'}
        ``'faithful'``: Algorithm 3 as written over the whole water region (raw Sobel
        magnitude, t = 0.1 .. 12 step 0.1, 255 bins over 0 .. max, the first rise followed
        to its maximum; the mask is every pixel over the OT at that scale), computed by
        ``fast_sweep`` (same decision as ``reference_sweep``).
        ``'improved'`` (measured on ../shared/data, see the issue note): the gradient in
        units of its row's mean water texture (``row_normalised``); the region cut into
        32 px tiles, one OT trace per tile (``tiled_sweep``: the boundary is rare in a tile
        while it is lost among all the water's and shore's edges over the whole region);
        a tile holds an interface when its trace reaches ``tile_contrast`` (3) times the
        background trace (median trace of the tiles of its row band) at some scale of
        t = 1, 2, 4, 6, 8 (a scale-normalised trace: a strong boundary is split off by Otsu
        at the first scale already, so its own trace only falls and the faithful "rise"
        misses it; against the texture's trace it stands out); hysteresis in space from
        those tiles (``tile_grow_contrast`` 2.5); components merged within 8 px and of at
        least 40 edge pixels.  Then two intensity rules (the method's scope: a foreground
        whose intensity lies outside the background's range, Syn18), against the water's
        range per 16-row band (``water_range``: 5 % tails widened by 0.7 of their spread,
        measured without the candidates' boxes): a candidate whose bright class is a field
        of specks, none holding 70 % of it, judged with a tile's margin around it, is sun
        glitter or foam and dropped (``is_glint_field``); compact bodies darker than the
        range and ringed by water are obstacles (``dark_bodies``: a buoy on rough water,
        whose boundary is no stronger than the texture's, a swimmer in the glitter), merged
        with the boxes they overlap.
        Optional k-of-n persistence of those candidates (``persistence_of`` 'candidates';
        'mask', any boundary pixel in the box, as the faithful variant).
    **params
        Overrides of ``IMPROVED_DEFAULTS`` / ``FAITHFUL_DEFAULTS`` / ``COMMON_DEFAULTS``:
        ``scales`` (variances t in working-resolution pixels^2), ``bins`` (the error bound
        of Theorem 5 is the bin width, range / bins), ``value_range`` ((lo, hi); default
        0 .. max in the region, per tile in the tiled sweep), ``max_width`` (working width
        in px; larger images are reduced), ``horizon_margin_px``, ``normalise`` ('none' or
        'row'), ``row_band_px``, ``min_rise_bins``, ``min_area_px``, ``merge_px``,
        ``persistence_k``, ``persistence_n``, ``tile_*`` (see ``tiled_sweep``),
        ``water`` ('none' or 'grow': also restrict the search to ``water_region``; measured
        worse on shore_livecams, kept for study), ``hysteresis``, ``rethreshold`` (noise
        remedies of the global sweep), ``horizontal_fov_deg`` (when no camera is given),
        ``range_band_px``, ``range_tail``, ``range_margin`` (``water_range``),
        ``dark_bodies`` (bool), ``body_open_px``, ``body_min_area_px``, ``body_ring_px``,
        ``body_ring_water``, ``body_min_size_m`` (``dark_bodies``; the size test uses
        ``camera_height_m`` of ``detect``), ``glint_max_share`` (0 = off) and
        ``glint_min_px``, ``glint_context_px`` (``is_glint_field``), ``persistence_of``
        ('mask' or 'candidates').  The faithful variant has neither rule.
    """

    def __init__(self, variant='improved', **params):
        if variant not in VARIANTS:
            raise ValueError(f'variant must be one of {VARIANTS}, got {variant!r}')
        defaults = dict(COMMON_DEFAULTS)
        defaults.update(IMPROVED_DEFAULTS if variant == 'improved' else FAITHFUL_DEFAULTS)
        unknown = set(params) - set(defaults)
        if unknown:
            raise ValueError(f'unknown obstacle parameters: {", ".join(sorted(unknown))}')
        defaults.update(params)
        p = defaults
        p['scales'] = tuple(float(t) for t in p['scales'])
        if not p['scales'] or any(t <= 0 for t in p['scales']) or \
                any(b <= a for a, b in zip(p['scales'], p['scales'][1:])):
            raise ValueError('scales must be positive and increasing')
        if not 2 <= int(p['bins']) <= 4096:
            raise ValueError(f'bins must be in 2..4096, got {p["bins"]}')
        if p['normalise'] not in ('none', 'row'):
            raise ValueError(f'normalise must be none or row, got {p["normalise"]!r}')
        k, n = int(p['persistence_k']), int(p['persistence_n'])
        if not 1 <= k <= n:
            raise ValueError(f'persistence needs 1 <= k <= n, got k={k} n={n}')
        if p['persistence_of'] not in ('mask', 'candidates'):
            raise ValueError('persistence_of must be mask or candidates, '
                             f'got {p["persistence_of"]!r}')
        self.variant = variant
        self.params = p
        self._history = []

    def reset(self):
        """Forget the frames kept for persistence."""
        self._history = []

    # -- the steps -------------------------------------------------------------------------

    def _working(self, grey, region):
        h, w = grey.shape
        max_width = self.params['max_width']
        if max_width and w > max_width:
            f = max_width / float(w)
            size = (int(round(w * f)), max(int(round(h * f)), 1))
            grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
            region = cv2.resize(region.astype(np.uint8), size,
                                interpolation=cv2.INTER_NEAREST).astype(bool)
            return grey, region, f
        return grey, region, 1.0

    def boundary_mask(self, grey, region):
        """Boundary mask at working resolution and the sweep it came from.

        Returns
        -------
        mask : (h, w) bool ndarray
        sweep : SweepResult
        values : (h, w) float32 ndarray or None
            The blurred (normalised) gradient at the chosen scale.
        """
        from watercraft_vision.core import scalespace as ss
        p = self.params
        grad = ss.sobel_magnitude(grey)
        grad[~region] = 0.0
        if p['normalise'] == 'row':
            grad = row_normalised(grad, region, p['row_band_px'])
        bins = int(p['bins'])
        rng = p['value_range']
        if rng is None:
            hi = float(grad[region].max()) if region.any() else 0.0
            if not hi > 0:
                return np.zeros(grey.shape, bool), ss.SweepResult.flat(bins=bins), None
            rng = (0.0, hi)
        bin_width = (rng[1] - rng[0]) / bins
        min_rise = max(float(p['min_rise_bins']) - 0.5, 0.0) * bin_width
        if p['tile_px']:
            return self._tiled(grad, region)
        sweep = ss.fast_sweep(grad, region, scales=p['scales'], bins=bins, value_range=rng,
                              min_rise=min_rise)
        if not sweep.rose:
            return np.zeros(grey.shape, bool), sweep, None
        values = ss.blurred_at(grad, sweep.scale)
        mask = (values > sweep.threshold) & region
        if p['hysteresis'] or p['rethreshold']:
            mask = self._clean(mask, values, grad, sweep, region)
        return mask, sweep, values

    def _tiled(self, grad, region):
        from watercraft_vision.core import scalespace as ss
        p = self.params
        ts = ss.tiled_sweep(grad, region, int(p['tile_px']), p['scales'], int(p['bins']),
                            float(p['min_rise_bins']), float(p['tile_min_fill']),
                            float(p['tile_min_rise_rel']), float(p['tile_min_threshold']),
                            p['tile_contrast'], int(p['tile_background_rows']),
                            float(p['tile_decision_min_scale']), p['tile_contrast_large'],
                            p['tile_grow_contrast'], float(p['tile_background_quantile']),
                            float(p['tile_max_share']))
        scales = np.asarray(ts.scales)
        rising = np.flatnonzero(ts.index >= 0)
        if rising.size == 0:
            finite = np.isfinite(ts.thresholds).all(axis=1)
            trace = np.nanmedian(ts.thresholds[finite], axis=0) if finite.any() else \
                np.zeros(scales.size)
            return np.zeros(grad.shape, bool), ss.SweepResult(
                scales, trace, False, None, None, None, float('nan'), (0.0, 0.0)), None
        # Report the tile whose inflection is highest in threshold (the strongest edge).
        best = rising[np.argmax(ts.thresholds[rising, ts.index[rising]])]
        k = int(ts.index[best])
        sweep = ss.SweepResult(scales, ts.thresholds[best], True, k, float(scales[k]),
                               float(ts.thresholds[best, k]), float(ts.bin_width[best]),
                               (0.0, float(ts.bin_width[best] * int(p['bins']))))
        return ts.mask & region, sweep, None

    def _clean(self, mask, values, grad, sweep, region):
        from watercraft_vision.core import scalespace as ss
        p = self.params
        count, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
        if count <= 1:
            return mask
        keep = np.ones(count, bool)
        keep[0] = False
        if p['hysteresis']:
            # An interface survives more blur than texture and glints (its scale life,
            # Theorem 5, grows with the step height squared): keep only components that
            # still exceed the threshold at a larger scale.
            coarse = ss.blurred_at(grad, sweep.scale * float(p['hysteresis_factor']))
            seeds = (coarse > sweep.threshold) & mask
            seeded = np.zeros(count, bool)
            seeded[np.unique(labels[seeds])] = True
            keep &= seeded
        if p['rethreshold']:
            # Threshold the interface edges again: Otsu over the mask's own values.
            t2 = threshold_otsu(values[mask], int(p['bins']))
            if t2 is not None:
                peak = np.zeros(count, np.float32)
                np.maximum.at(peak, labels[mask], values[mask])
                keep &= peak > t2
        return keep[labels] & mask

    def detect(self, grey, horizon=None, camera=None, camera_height_m=1.0, water_mask=None):
        """Find the obstacles below the horizon in one frame.

        Parameters
        ----------
        grey : (H, W) uint8 (or float) ndarray
            The PSI (mono8).  NaN / inf are treated as 0.
        horizon : HorizonResult or None
            The water region is below it; None or not found: the whole image.
        camera : CameraModel or None
            For bearings; None: an ideal camera of ``horizontal_fov_deg``.
        camera_height_m : float
            Camera height above the water (m), for ranges on a flat sea.
        water_mask : (H, W) bool ndarray, optional
            Further restricts the region (e.g. a water segmentation).

        Returns
        -------
        ObstacleResult
            Boxes at full resolution, the boundary mask (255 = edge), the chosen scale
            (variance t in working-resolution pixels^2) and threshold, and the trace.

        Raises
        ------
        ValueError
            When ``grey`` is not a 2-D image.
        """
        grey = np.asarray(grey)
        if grey.ndim == 3 and grey.shape[2] == 1:
            grey = grey[:, :, 0]
        if grey.ndim != 2:
            raise ValueError(f'obstacle detection needs a grey (H, W) image, got {grey.shape}')
        h, w = grey.shape
        if h < 8 or w < 8:
            return ObstacleResult.empty(w, h)
        if grey.dtype != np.uint8:
            grey = np.nan_to_num(grey.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        p = self.params
        region = water_mask_below(horizon, w, h, p['horizon_margin_px'])
        if water_mask is not None:
            wm = np.asarray(water_mask).astype(bool)
            if wm.shape != region.shape:
                raise ValueError(f'water_mask shape {wm.shape} != image shape {region.shape}')
            region &= wm
        small, region_s, f = self._working(grey, region)
        if p['water'] == 'grow':
            region_s = water_region(small, region_s, p['water_block_px'], p['water_max_step'],
                                    p['water_texture_factor'],
                                    erode_blocks=p['water_erode_blocks'],
                                    like_seed=p['water_like_seed'],
                                    close_blocks=int(p['water_close_blocks']))
        mask, sweep, _ = self.boundary_mask(small, region_s)
        boxes = self._components(mask)
        if p['glint_max_share'] > 0 or p['dark_bodies']:
            grey_u8 = small if small.dtype == np.uint8 else \
                np.clip(np.round(small), 0, 255).astype(np.uint8)
            candidates = np.zeros(region_s.shape, bool)
            for x, y, bw, bh, _ in boxes:
                candidates[y:y + bh, x:x + bw] = True
            lo, hi = water_range(grey_u8, region_s, p['range_band_px'], p['range_tail'],
                                 p['range_margin'], exclude=candidates)
            if p['glint_max_share'] > 0 and boxes:
                boxes = [b for b in boxes if not is_glint_field(
                    b, grey_u8, region_s, hi, p['glint_max_share'], p['glint_min_px'],
                    p['glint_context_px'])]
            if p['dark_bodies']:
                horizon_rows = None
                if horizon is not None and getattr(horizon, 'found', False):
                    cols = np.arange(region_s.shape[1], dtype=float) / f
                    horizon_rows = np.asarray(horizon.row_at(cols), dtype=float) * f
                bodies, outline = dark_bodies(grey_u8, region_s, lo, hi, p['body_open_px'],
                                              p['body_min_area_px'], p['body_ring_px'],
                                              p['body_ring_water'], p['body_min_size_m'],
                                              camera_height_m, horizon_rows)
                if bodies:
                    boxes = merge_boxes(boxes, bodies, int(p['merge_px']))
                    mask = mask | outline
        if p['outside_share'] > 0 and boxes:
            boxes = outside_water_range(boxes, small, region_s, p['outside_share'],
                                        p['outside_percentiles'])
        if p['foot_on_water'] and boxes:
            boxes = feet_on_water(boxes, small, region_s, p['foot_px'], p['foot_tolerance'])
        boxes = self._persistent(mask, boxes)
        if camera is None:
            from watercraft_vision.core.camera import CameraModel
            camera = CameraModel.from_fov(w, h, p['horizontal_fov_deg'])
        obstacles = [self._locate(b, f, horizon, camera, camera_height_m, w, h)
                     for b in boxes]
        kept = np.zeros(mask.shape, bool)
        for x, y, bw, bh, _ in boxes:
            kept[y:y + bh, x:x + bw] |= mask[y:y + bh, x:x + bw]
        full = kept.astype(np.uint8) * 255
        if f != 1.0:
            full = cv2.resize(full, (w, h), interpolation=cv2.INTER_NEAREST)
        return ObstacleResult(obstacles, full, sweep.scale, sweep.threshold,
                              sweep.scales, sweep.thresholds)

    def _components(self, mask):
        p = self.params
        if not mask.any():
            return []
        grow = int(p['merge_px'])
        src = mask.astype(np.uint8)
        if grow > 0:
            src = cv2.dilate(src, cv2.getStructuringElement(
                cv2.MORPH_RECT, (2 * grow + 1, 2 * grow + 1)))
        count, labels, stats = component_stats(src, connectivity=8)
        areas = np.bincount(labels[mask], minlength=count)
        largest = None
        if p['min_largest_share'] > 0 and grow > 0:
            # Sun glitter and wave crests: many small specks merged into one cluster; an
            # obstacle's boundary is one or a few long pieces.
            n_pieces, pieces, piece_stats = component_stats(mask, connectivity=8)
            owner = np.zeros(n_pieces, np.int64)
            flat_p, flat_l = pieces[mask], labels[mask]
            owner[flat_p] = flat_l
            largest = np.zeros(count)
            np.maximum.at(largest, owner[1:], piece_stats[1:, cv2.CC_STAT_AREA])
        boxes = []
        for k in range(1, count):
            if areas[k] < p['min_area_px']:
                continue
            if largest is not None and largest[k] < p['min_largest_share'] * areas[k]:
                continue
            x, y, bw, bh = (int(v) for v in stats[k, :4])
            # Shrink the box back to the edge pixels it was grown from.
            ys, xs = np.nonzero((labels[y:y + bh, x:x + bw] == k) & mask[y:y + bh, x:x + bw])
            boxes.append((x + int(xs.min()), y + int(ys.min()), int(np.ptp(xs)) + 1,
                          int(np.ptp(ys)) + 1, int(areas[k])))
        return boxes

    def _persistent(self, mask, boxes):
        k, n = int(self.params['persistence_k']), int(self.params['persistence_n'])
        if n <= 1:
            return boxes
        seen = mask
        if self.params['persistence_of'] == 'candidates':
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

    def _locate(self, box, f, horizon, camera, camera_height_m, width, height):
        x, y, bw, bh, area = box
        inv = 1.0 / f
        fx0, fy0 = int(round(x * inv)), int(round(y * inv))
        fx1 = min(int(round((x + bw) * inv)), width)
        fy1 = min(int(round((y + bh) * inv)), height)
        bbox = (fx0, fy0, max(fx1 - fx0, 1), max(fy1 - fy0, 1))
        bearing, range_m, foot = locate_box(bbox, horizon, camera, camera_height_m)
        return Obstacle(bbox, foot, bearing, range_m, int(round(area * inv * inv)))


def locate_box(bbox, horizon, camera, camera_height_m):
    """Bearing, range and foot row of an obstacle's pixel box.

    Parameters
    ----------
    bbox : (x, y, w, h)
        Pixel box, origin top-left.
    horizon : HorizonResult or None
    camera : CameraModel
    camera_height_m : float
        Height of the camera above the water (m).

    Returns
    -------
    bearing_rad : float
        Of the box's centre column at its foot row: undistorted, REP 103 (left positive),
        ``-atan((u - cx) / fx)`` (interfaces.md).
    range_m : float or None
        On a flat sea: ``h / tan(depression)`` with the depression ``atan((v - v_h) / fy)``
        of the foot row v below the horizon row v_h at that column, capped at the distance
        of the horizon for that height, ``sqrt(2 R h + h^2)``.  None without a horizon, at or
        above it, or for a height <= 0.
    foot_row : float
        The box's bottom row (where it meets the water).
    """
    from watercraft_vision.core.camera import horizon_distance_m
    from watercraft_vision.core.camera import range_on_flat_sea
    x, y, w, h = (float(v) for v in bbox)
    foot = y + h - 1.0
    u = x + w / 2.0
    bearing = float(camera.bearing_of_column(u, foot))
    range_m = None
    if horizon is not None and getattr(horizon, 'found', False) and camera_height_m > 0:
        v_h = float(np.asarray(horizon.row_at(np.array([u])))[0])
        dep = float(camera.depression_rad(foot, v_h))
        if dep > 0 and math.isfinite(dep):
            range_m = float(range_on_flat_sea(dep, camera_height_m,
                                              horizon_distance_m(camera_height_m)))
    return bearing, range_m, foot


def water_region(grey, below, block_px=8, max_step=6.0, texture_factor=3.0, seed_blocks=2,
                 close_blocks=3, erode_blocks=1, like_seed=False, min_blocks=40):
    """Water by elimination: the smooth, continuous surface that starts under the horizon.

    Parameters
    ----------
    grey : (H, W) uint8 ndarray
        The PSI.
    below : (H, W) bool ndarray
        Pixels below the horizon (``water_mask_below``).
    block_px : int
        Side of the blocks the surface is followed on (px).
    max_step : float
        Largest change of mean grey level between neighbouring water blocks: water's
        intensity changes gradually, a shoreline, beach or quay wall changes it at once.
    texture_factor : float
        A block whose mean gradient exceeds this many times the median of the seed blocks
        is not water (vegetation, buildings, beach chairs).
    seed_blocks : int
        Block rows under the horizon taken as water to start from.
    close_blocks : int
        Closing (in blocks) of the grown surface, so that obstacles standing in the water
        or at its edge (holes and notches in the surface) are inside the region.
    like_seed : bool
        Also take as water the large smooth areas (at least ``min_blocks`` blocks) whose
        mean intensity lies within the seed water's range, even when the growth from the
        horizon does not reach them (a harbour basin behind a dike).
    min_blocks : int
        See ``like_seed``.
    erode_blocks : int
        The outer boundary (shoreline, quay) is then moved into the water by this many
        blocks, so that the water edge itself is not taken for an obstacle.

    Returns
    -------
    (H, W) bool ndarray
        The water region, holes (obstacles) included, within ``below``.

    Notes
    -----
    The thesis's scene model: below the horizon there is water and what is not water, and
    the interface between them is what matters.  Land below the horizon (beaches, quays,
    grass in the foreground of a shore camera) has interfaces of its own that are not
    obstacle/water boundaries; growing the water surface from the horizon down keeps them
    out of the sweep.
    """
    h, w = grey.shape
    b = max(int(block_px), 1)
    bh, bw = max(h // b, 1), max(w // b, 1)
    g = grey.astype(np.float32)
    mean = cv2.resize(g, (bw, bh), interpolation=cv2.INTER_AREA)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
    tex = cv2.resize(cv2.magnitude(gx, gy) * 0.125, (bw, bh), interpolation=cv2.INTER_AREA)
    inside = cv2.resize(below.astype(np.uint8), (bw, bh), interpolation=cv2.INTER_AREA) > 0
    full = cv2.resize(below.astype(np.float32), (bw, bh), interpolation=cv2.INTER_AREA) > 0.99
    if not full.any():
        return np.zeros((h, w), bool)
    # Seeds: the first complete block rows under the horizon in each block column.
    first = np.argmax(full, axis=0)
    has = full.any(axis=0)
    seeds = np.zeros_like(full)
    for c in np.flatnonzero(has):
        seeds[first[c]:first[c] + seed_blocks, c] = True
    seeds &= full
    tex_ref = float(np.median(tex[seeds])) if seeds.any() else float(np.median(tex[full]))
    ok = full & (tex <= texture_factor * max(tex_ref, 0.25))
    seeds &= ok
    surface = np.where(ok, mean, np.float32(-1e4)).astype(np.float32)
    fill = np.zeros((bh + 2, bw + 2), np.uint8)
    flags = 4 | cv2.FLOODFILL_MASK_ONLY | (1 << 8)
    for r, c in zip(*np.nonzero(seeds)):
        if fill[r + 1, c + 1]:
            continue
        cv2.floodFill(surface, fill, (int(c), int(r)), 0, max_step, max_step, flags)
    water = fill[1:-1, 1:-1] > 0
    if like_seed:
        # Water cut off from the horizon by a dike, pier or breakwater (a harbour basin):
        # large smooth areas whose intensity lies within the seed water's.
        lo, hi = np.percentile(mean[seeds], [2, 98]) if seeds.any() else (0.0, -1.0)
        alike = ok & (mean >= lo - max_step) & (mean <= hi + max_step) & ~water
        count, labels, stats, _ = cv2.connectedComponentsWithStats(alike.astype(np.uint8),
                                                                   connectivity=4)
        for k in range(1, count):
            if stats[k, cv2.CC_STAT_AREA] >= min_blocks:
                water |= labels == k
    if close_blocks > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_blocks + 1,) * 2)
        water = cv2.morphologyEx(water.astype(np.uint8), cv2.MORPH_CLOSE, k) > 0
    # Fill holes: obstacles surrounded by water.
    holes = (~water).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(holes, connectivity=4)
    for k in range(1, count):
        x, y, ww, hh, _ = stats[k]
        if x > 0 and y > 0 and x + ww < bw and y + hh < bh:
            water[labels == k] = True
    water &= inside
    if erode_blocks > 0:
        k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * erode_blocks + 1,) * 2)
        water = cv2.erode(water.astype(np.uint8), k, borderType=cv2.BORDER_REPLICATE) > 0
    big = cv2.resize(water.astype(np.uint8), (bw * b, bh * b), interpolation=cv2.INTER_NEAREST)
    out = np.zeros((h, w), np.uint8)
    out[:bh * b, :bw * b] = big
    return (out > 0) & below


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
    keys = rows[::2, None] * 256 + grey[::2, ::2].astype(np.intp)
    region = region[::2, ::2]
    hist = np.bincount(keys[region], minlength=n_bands * 256).reshape(n_bands, 256)
    if exclude is not None:
        left_out = region & exclude[::2, ::2]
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
    dark = ((grey < lo[:, None]) & region).astype(np.uint8)
    rows = np.flatnonzero(dark.any(axis=1))
    if rows.size == 0:
        return [], outline
    if open_px > 1:
        # Only the rows that hold dark pixels (and the opening's reach) are opened.
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (int(open_px), int(open_px)))
        r0, r1 = max(rows[0] - open_px, 0), min(rows[-1] + open_px + 1, h)
        dark[r0:r1] = cv2.morphologyEx(dark[r0:r1], cv2.MORPH_OPEN, k)
    count, labels, stats = component_stats(dark, connectivity=8)
    boxes = []
    need_size = bool(min_size_m > 0 and camera_height_m and camera_height_m > 0
                     and horizon_rows is not None)
    r = max(int(ring_px), 1)
    ring_k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * r + 1, 2 * r + 1))
    edge_k = np.ones((3, 3), np.uint8)
    for k in range(1, count):
        x, y, bw, bh, area = (int(v) for v in stats[k])
        if area < min_area_px:
            continue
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
    _, _, stats = component_stats(bright, connectivity=8)
    return float(stats[1:, cv2.CC_STAT_AREA].max()) < max_share * total


def merge_boxes(boxes, extra, gap_px=0):
    """Boxes of ``extra`` merged into ``boxes`` where they overlap (within ``gap_px``).

    Each (x, y, w, h, area); a merged box is the union of the two, areas added.
    """
    out = [tuple(b) for b in boxes]
    for e in extra:
        ex, ey, ew, eh, ea = e
        for i, b in enumerate(out):
            x, y, bw, bh, a = b
            if ex - gap_px < x + bw and x < ex + ew + gap_px and \
                    ey - gap_px < y + bh and y < ey + eh + gap_px:
                x0, y0 = min(x, ex), min(y, ey)
                x1, y1 = max(x + bw, ex + ew), max(y + bh, ey + eh)
                out[i] = (x0, y0, x1 - x0, y1 - y0, a + ea)
                break
        else:
            out.append(tuple(e))
    return out


def outside_water_range(boxes, grey, region, min_share=0.03, percentiles=(1.0, 99.0)):
    """Keep the boxes whose pixels partly lie outside the water's grey-level range.

    Parameters
    ----------
    boxes : list of (x, y, w, h, area)
    grey : (H, W) uint8 ndarray
    region : (H, W) bool ndarray
        The water region.
    min_share : float
        Share of a box's pixels that must lie outside the range.
    percentiles : (lo, hi)
        Percentiles of the region's grey levels that bound the water's range.

    Returns
    -------
    list
        The boxes kept.

    Notes
    -----
    The method's own scope (thesis chapter 5, Syn18): a foreground is found when its
    intensity lies outside the background's range.  Sun glitter and foam are bright parts of
    the water itself: their grey levels lie inside the range the water spans.
    """
    if not region.any():
        return boxes
    lo, hi = np.percentile(grey[region], percentiles)
    kept = []
    for box in boxes:
        x, y, bw, bh, _ = box
        patch = grey[y:y + bh, x:x + bw]
        if patch.size and float(((patch < lo) | (patch > hi)).mean()) >= min_share:
            kept.append(box)
    return kept


def feet_on_water(boxes, grey, region, foot_px=6, tolerance=2.0, band_px=None):
    """Keep the boxes that stand on water: the strip under each box looks like the water.

    Parameters
    ----------
    boxes : list of (x, y, w, h, area)
        Candidate boxes (working resolution).
    grey : (H, W) uint8 ndarray
    region : (H, W) bool ndarray
        The water region (below the horizon).
    foot_px : int
        Height of the strip under a box's foot that is compared with the water.
    tolerance : float
        The strip's median grey level must lie within ``tolerance`` interquartile ranges
        of the reference water's median.
    band_px : int, optional
        Height of the reference band right under the horizon (default 4 % of the image
        height, at least 8 px).

    Returns
    -------
    list
        The boxes kept.

    Notes
    -----
    The thesis's obstacle is what stands between the boat and free water: its boundary is
    with water.  Beach furniture, quays and vegetation in a shore camera's foreground stand
    on sand, stone or grass, whose grey level differs from the water's.
    """
    h, w = grey.shape
    band = int(band_px) if band_px else max(8, int(0.04 * h))
    first = np.where(region.any(axis=0), np.argmax(region, axis=0), h)
    rows = np.arange(h)[:, None]
    ref = region & (rows < first[None, :] + band)
    if ref.sum() < 50:
        return boxes
    q1, med, q3 = np.percentile(grey[ref], [25, 50, 75])
    spread = max(q3 - q1, 2.0)
    kept = []
    for box in boxes:
        x, y, bw, bh, _ = box
        y0 = y + bh
        strip = grey[y0:min(y0 + foot_px, h), x:x + bw]
        inside = region[y0:min(y0 + foot_px, h), x:x + bw]
        if strip.size == 0 or not inside.any():
            kept.append(box)          # at the image's bottom edge: cannot tell, keep it
            continue
        if abs(float(np.median(strip[inside])) - med) <= tolerance * spread:
            kept.append(box)
    return kept


def scan_angles(camera, n_beams):
    """Beam angles (rad, REP 103, increasing from right to left) across the field of view.

    Returns ``(angle_min, angle_increment, angles)``: the bearings of the image's right and
    left edges (undistorted, at the principal point's row) and ``n_beams`` evenly spaced
    angles between them.
    """
    n = max(int(n_beams), 2)
    right = float(camera.bearing_of_column(camera.width - 0.5))
    left = float(camera.bearing_of_column(-0.5))
    increment = (left - right) / (n - 1)
    return right, increment, right + increment * np.arange(n)


def obstacle_scan_ranges(obstacles, camera, n_beams=181, unknown_range_m=np.inf):
    """Nearest obstacle range per bearing across the field of view (a LaserScan's ranges).

    Parameters
    ----------
    obstacles : list of Obstacle
    camera : CameraModel
    n_beams : int
        Beams from the right edge of the image (angle_min) to the left edge (angle_max).
    unknown_range_m : float
        Range written for an obstacle whose range is unknown (foot at or above the
        horizon: as far as the horizon, e.g. ``horizon_distance_m``).

    Returns
    -------
    angle_min, angle_increment : float
        Radians, REP 103 (left positive).
    ranges : (n_beams,) float32 ndarray
        Metres; +inf where no obstacle is seen.

    Notes
    -----
    A beam is blocked when its bearing lies within the obstacle's box, whose columns map to
    bearings through the (undistorted) camera model at the foot row.
    """
    angle_min, increment, angles = scan_angles(camera, n_beams)
    ranges = np.full(angles.shape, np.inf, np.float32)
    half = abs(increment) / 2.0
    for ob in obstacles:
        x, _, w, _ = ob.bbox
        b_left = float(camera.bearing_of_column(x - 0.5, ob.foot_row))
        b_right = float(camera.bearing_of_column(x + w - 0.5, ob.foot_row))
        lo, hi = min(b_left, b_right) - half, max(b_left, b_right) + half
        r = ob.range_m if ob.range_m is not None else unknown_range_m
        hit = (angles >= lo) & (angles <= hi)
        ranges[hit] = np.minimum(ranges[hit], np.float32(r))
    return angle_min, increment, ranges


def obstacle_position(obstacle, camera_height_m):
    """Position (x forward, y left, z up; m) of an obstacle in the camera body frame.

    On the water plane (z = -camera_height_m) at its range along its bearing when the range
    is known; at unit distance along the bearing (z = 0) otherwise (interfaces.md).
    """
    b = obstacle.bearing_rad
    if obstacle.range_m is None or not np.isfinite(obstacle.range_m):
        return float(np.cos(b)), float(np.sin(b)), 0.0
    r = float(obstacle.range_m)
    return r * float(np.cos(b)), r * float(np.sin(b)), -float(camera_height_m)
