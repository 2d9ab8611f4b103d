"""Obstacles in water: boundary edges by Otsu's threshold across scale-space (chapter 5/6).

Pure core (numpy and OpenCV, no rclpy).  Image coordinates: x = column, y = row, origin
top-left.  Bearings are REP 103 (camera body frame, left of the optical axis positive).
"""

from dataclasses import dataclass
from dataclasses import field

import cv2
import numpy as np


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
        Otsu threshold at that scale (gradient-magnitude units); None with ``scale``.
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
    scales=tuple(np.round(np.arange(0.5, 8.01, 0.5), 6)),
    bins=255,
    max_width=1280,
    horizon_margin_px=3.0,
    normalise='row',
    row_band_px=16,
    min_rise_bins=1.0,
    min_area_px=6,
    merge_px=3,
    persistence_k=1,
    persistence_n=1,
    rethreshold=True,
    hysteresis=True,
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


def _otsu_rows(hist):
    """Otsu split index per row of a (T, B) histogram array (-1 where undefined)."""
    h = hist.astype(np.float64)
    total = h.sum(axis=1, keepdims=True)
    occupied = np.count_nonzero(h, axis=1)
    with np.errstate(divide='ignore', invalid='ignore'):
        p = h / total
        centres = np.arange(h.shape[1], dtype=np.float64)
        omega = np.cumsum(p, axis=1)[:, :-1]
        mu = np.cumsum(p * centres, axis=1)[:, :-1]
        mu_t = (p * centres).sum(axis=1, keepdims=True)
        between = (mu_t * omega - mu) ** 2 / (omega * (1.0 - omega))
    between[~np.isfinite(between)] = -1.0
    k = np.argmax(between, axis=1)
    k[(occupied < 2) | (total[:, 0] <= 0)] = -1
    return k


def _unused_inflections(traces, min_rise):
    """upper_inflection for every row of a (T, K) trace array."""
    from watercraft_vision.scalespace import upper_inflection
    return [upper_inflection(row, min_rise=min_rise) for row in traces]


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
        ``'faithful'``: Algorithm 3 as written (raw Sobel magnitude, t = 0.1 .. 12 step 0.1,
        255 bins over 0 .. max, any rise counts, the mask is every pixel over the OT at the
        upper inflection).  ``'improved'``: the changes measured on ../shared/data (issue
        note): row-normalised gradient, a coarser scale grid, a rise of at least
        ``min_rise_bins`` bins, hysteresis across scales and re-thresholding, size filter,
        k-of-n persistence.
    **params
        Overrides of ``IMPROVED_DEFAULTS`` / ``FAITHFUL_DEFAULTS``:
        ``scales`` (variances t in full working-resolution pixels^2), ``bins``,
        ``value_range`` ((lo, hi) of the histogram; default 0 .. max in the region),
        ``max_width`` (working width in px; larger images are reduced), ``horizon_margin_px``,
        ``normalise`` ('none' or 'row'), ``row_band_px``, ``min_rise_bins``,
        ``min_area_px`` (at working resolution), ``merge_px``, ``persistence_k``,
        ``persistence_n``, ``rethreshold``, ``hysteresis``, ``hysteresis_factor``,
        ``horizontal_fov_deg`` (when no camera is given).
    """

    def __init__(self, variant='improved', **params):
        if variant not in VARIANTS:
            raise ValueError(f'variant must be one of {VARIANTS}, got {variant!r}')
        defaults = dict(IMPROVED_DEFAULTS if variant == 'improved' else FAITHFUL_DEFAULTS)
        defaults.update(value_range=None, hysteresis_factor=2.0, horizontal_fov_deg=60.0)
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
        from watercraft_vision import scalespace as ss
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
        sweep = ss.fast_sweep(grad, region, scales=p['scales'], bins=bins, value_range=rng,
                              min_rise=min_rise)
        if not sweep.rose:
            return np.zeros(grey.shape, bool), sweep, None
        values = ss.blurred_at(grad, sweep.scale)
        mask = (values > sweep.threshold) & region
        if p['hysteresis'] or p['rethreshold']:
            mask = self._clean(mask, values, grad, sweep, region)
        return mask, sweep, values

    def _clean(self, mask, values, grad, sweep, region):
        from watercraft_vision import scalespace as ss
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
            t2 = ss.otsu_threshold(values[mask], bins=int(p['bins']))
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
        mask, sweep, _ = self.boundary_mask(small, region_s)
        boxes = self._components(mask)
        boxes = self._persistent(mask, boxes)
        if camera is None:
            from watercraft_msgs_py.camera import CameraModel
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
        count, labels, stats, _ = cv2.connectedComponentsWithStats(src, connectivity=8)
        areas = np.bincount(labels[mask], minlength=count)
        boxes = []
        for k in range(1, count):
            if areas[k] < p['min_area_px']:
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
        grown = cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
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
        from watercraft_msgs_py.camera import horizon_distance_m
        from watercraft_msgs_py.camera import range_on_flat_sea
        x, y, bw, bh, area = box
        inv = 1.0 / f
        fx0, fy0 = int(round(x * inv)), int(round(y * inv))
        fx1 = min(int(round((x + bw) * inv)), width)
        fy1 = min(int(round((y + bh) * inv)), height)
        bbox = (fx0, fy0, max(fx1 - fx0, 1), max(fy1 - fy0, 1))
        foot = float(fy1 - 1)
        u = fx0 + bbox[2] / 2.0
        bearing = float(camera.bearing_of_column(u, foot))
        range_m = None
        if horizon is not None and getattr(horizon, 'found', False) and camera_height_m > 0:
            v_h = float(np.asarray(horizon.row_at(np.array([u])))[0])
            dep = float(camera.depression_rad(foot, v_h))
            if dep > 0:
                range_m = float(range_on_flat_sea(dep, camera_height_m,
                                                  horizon_distance_m(camera_height_m)))
        return Obstacle(bbox, foot, bearing, range_m, int(round(area * inv * inv)))
