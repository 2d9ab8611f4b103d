"""ObstacleDetector: presence/absence on synthetic scenes, geometry, persistence, bad input."""

import math

import cv2
import numpy as np
import pytest

from watercraft_vision.core.camera import CameraModel
from watercraft_vision.core.camera import horizon_distance_m
from watercraft_vision.core.horizon import horizon_from_points
from watercraft_vision.core.obstacles import boxes_of_mask
from watercraft_vision.core.obstacles import component_stats
from watercraft_vision.core.obstacles import locate_box
from watercraft_vision.core.obstacles import Obstacle
from watercraft_vision.core.obstacles import obstacle_position
from watercraft_vision.core.obstacles import obstacle_scan_ranges
from watercraft_vision.core.obstacles import ObstacleDetector
from watercraft_vision.core.obstacles import ObstacleParams
from watercraft_vision.core.obstacles import water_mask_below
from watercraft_vision.evaluation.boxes import iou_matrix

W, H, HORIZON_ROW = 640, 480, 200.0


def flat_horizon(row=HORIZON_ROW, width=W, height=H):
    return horizon_from_points([[0, row], [width - 1, row]], width, height)


def sea(seed, width=W, height=H, horizon_row=int(HORIZON_ROW), clouds=False):
    """Smooth sky over a continuous water texture whose grain shrinks towards the horizon."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width), np.float32)
    img[:horizon_row] = np.linspace(215, 190, horizon_row)[:, None]
    noise = rng.normal(0, 1, (height - horizon_row, width)).astype(np.float32)
    fine = cv2.GaussianBlur(noise, (0, 0), 1.0)
    coarse = cv2.GaussianBlur(noise, (0, 0), 2.5)
    depth = np.linspace(0, 1, height - horizon_row)[:, None]
    tex = (1 - depth) * fine / fine.std() + depth * coarse / coarse.std()
    img[horizon_row:] = 95 + 7 * tex
    if clouds:
        for _ in range(6):
            cx, cy = rng.integers(40, width - 40), rng.integers(20, horizon_row - 40)
            cv2.ellipse(img, (int(cx), int(cy)), (int(rng.integers(30, 70)), 18), 0, 0, 360,
                        255, -1)
    return img


def with_boat(img, x, y, w, h, value=25.0):
    out = img.copy()
    out[y:y + h, x:x + w] = value
    return out


def as_u8(img):
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def iou(a, b):
    """IoU of two [x, y, w, h] boxes, by the evaluation's own function."""
    return float(iou_matrix([a], [b])[0, 0])


CAMERA = CameraModel.from_fov(W, H, 60.0)


# --- presence and absence ---------------------------------------------------------------------


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_water_texture_alone_has_no_obstacle(seed):
    grey = as_u8(sea(seed))
    result = ObstacleDetector().detect(grey, flat_horizon(), CAMERA, 1.5)
    assert result.obstacles == []
    assert result.mask.shape == (H, W) and result.mask.dtype == np.uint8
    assert not result.mask.any()


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_one_percent_foreground_is_found(seed):
    # 1 % of the water area: 640 x 280 px of water, a 50 x 36 px boat.
    box = (150 + 60 * seed, 300, 50, 36)
    grey = as_u8(with_boat(sea(seed), *box))
    result = ObstacleDetector().detect(grey, flat_horizon(), CAMERA, 1.5)
    assert len(result.obstacles) == 1
    assert iou(result.obstacles[0].bbox, box) > 0.4
    assert result.scale is not None and result.threshold is not None
    assert len(result.trace_scales) == len(result.trace_thresholds) > 0


@pytest.mark.parametrize('seed', [3, 11, 12])
def test_small_boat_far_away_is_found(seed):
    # 20 x 10 px, 80 grey levels darker than water of std 7, just under the horizon.
    box = (400, 215, 20, 10)
    grey = as_u8(with_boat(sea(seed), *box, value=15.0))
    result = ObstacleDetector().detect(grey, flat_horizon(), CAMERA, 1.5)
    assert len(result.obstacles) == 1
    assert iou(result.obstacles[0].bbox, box) > 0.5


def test_small_weak_boat_is_below_the_tile_contrast_limit_but_found_as_a_dark_body():
    # The tile sweep's documented limit: the tile's OT must reach 3 times the background's
    # (tile_contrast); a 14 x 8 px boat 70 grey levels darker does not.  Its intensity lies
    # far outside the water's range, so the dark-body test finds it.
    box = (400, 215, 14, 8)
    grey = as_u8(with_boat(sea(3), *box, value=25.0))
    assert ObstacleDetector(dark_bodies=False).detect(grey, flat_horizon(),
                                                      CAMERA).obstacles == []
    assert len(ObstacleDetector(dark_bodies=False, tile_contrast=2.5).detect(
        grey, flat_horizon(), CAMERA).obstacles) == 1
    found = ObstacleDetector().detect(grey, flat_horizon(), CAMERA).obstacles
    assert len(found) == 1 and iou(found[0].bbox, box) > 0.5


def test_faithful_variant_finds_the_foreground_and_not_the_texture():
    det = ObstacleDetector('faithful')
    plain = det.detect(as_u8(sea(4)), flat_horizon(), CAMERA)
    assert plain.scale is None and plain.obstacles == []
    # Algorithm 3's own case: a 1 % foreground outside the texture's range.  (Darker or
    # only slightly brighter boats are split off at the first scale already, so the trace
    # only falls: the faithful variant misses them, as it misses real boats.)
    grey = as_u8(with_boat(sea(4), 200, 300, 50, 36, value=200.0))
    result = det.detect(grey, flat_horizon(), CAMERA)
    assert result.scale is not None
    assert len(result.trace_scales) <= 120
    assert any(iou(o.bbox, (200, 300, 50, 36)) > 0.3 for o in result.obstacles)


def test_clouds_above_the_horizon_are_not_obstacles():
    grey = as_u8(sea(5, clouds=True))
    assert ObstacleDetector().detect(grey, flat_horizon(), CAMERA).obstacles == []
    # Without the horizon the sky is searched too, and the clouds' edges are found:
    # the horizon is what bounds the search.
    assert ObstacleDetector().detect(grey, None, CAMERA).obstacles != []


def test_intensity_inside_the_background_range_is_missed_as_predicted():
    # The method's own limit (Syn18): a foreground at the water's own grey level has no
    # boundary stronger than the texture; far outside the range it is found.
    box = (250, 320, 50, 36)
    inside = as_u8(with_boat(sea(6), *box, value=95.0))
    outside = as_u8(with_boat(sea(6), *box, value=20.0))
    det = ObstacleDetector()
    assert det.detect(inside, flat_horizon(), CAMERA).obstacles == []
    assert len(det.detect(outside, flat_horizon(), CAMERA).obstacles) == 1


# --- where they are -----------------------------------------------------------------------


def test_bearing_and_range_on_a_synthetic_camera():
    height_m = 2.0
    box = (120, 260, 40, 30)   # left of centre, foot at row 289
    grey = as_u8(with_boat(sea(7), *box))
    result = ObstacleDetector().detect(grey, flat_horizon(), CAMERA, height_m)
    assert len(result.obstacles) == 1
    ob = result.obstacles[0]
    u = ob.bbox[0] + ob.bbox[2] / 2.0
    assert ob.bearing_rad > 0                            # left is positive (REP 103)
    assert ob.bearing_rad == pytest.approx(-math.atan((u - CAMERA.cx) / CAMERA.fx), abs=1e-9)
    assert ob.bearing_rad == pytest.approx(-math.atan((140 - CAMERA.cx) / CAMERA.fx),
                                           abs=0.01)
    assert ob.foot_row == pytest.approx(289, abs=3)
    expected = height_m / math.tan(math.atan((ob.foot_row - HORIZON_ROW) / CAMERA.fy))
    assert ob.range_m == pytest.approx(expected, rel=1e-6)
    assert ob.range_m == pytest.approx(height_m * CAMERA.fy / 89.0, rel=0.05)


def test_locate_box_geometry_and_horizon_cap():
    cam = CameraModel.from_fov(W, H, 1.0)          # a telephoto: 1 px = 36 km at 1 m
    bearing, rng, foot = locate_box((300, 200, 40, 2), flat_horizon(), cam, 1.0)
    assert foot == 201.0
    assert rng == pytest.approx(horizon_distance_m(1.0))
    # At or above the horizon: no range; without a horizon: no range; bearing still known.
    assert locate_box((300, 150, 40, 50), flat_horizon(), CAMERA, 1.0)[1] is None
    bearing, rng, _ = locate_box((600, 300, 20, 20), None, CAMERA, 1.0)
    assert rng is None and bearing < 0                  # right of centre


def test_bearing_undistorts_with_the_camera_model():
    k = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    cam = CameraModel(W, H, k, np.array([-0.3, 0.1, 0, 0, 0]), 'plumb_bob')
    bearing, _, _ = locate_box((600, 300, 20, 20), None, cam, 1.0)
    ideal = cam.undistort_points([[610.0, 319.0]])[0, 0]
    assert bearing == pytest.approx(-math.atan((ideal - 320) / 500.0), abs=1e-6)
    assert abs(bearing) > abs(math.atan((610 - 320) / 500.0))   # barrel: pushed outwards


def test_scan_ranges_and_positions():
    left = Obstacle((100, 250, 40, 20), 269.0, 0.4, 25.0, 100)
    right = Obstacle((500, 260, 30, 20), 279.0, -0.3, None, 80)
    angle_min, inc, ranges = obstacle_scan_ranges([left, right], CAMERA, 181,
                                                  unknown_range_m=1000.0)
    angles = angle_min + inc * np.arange(181)
    assert angle_min == pytest.approx(-CAMERA.horizontal_fov_rad / 2, abs=0.01)
    assert angles[-1] == pytest.approx(CAMERA.horizontal_fov_rad / 2, abs=0.01)
    b_left = [CAMERA.bearing_of_column(c) for c in (100, 140)]
    in_left = (angles > min(b_left) + inc) & (angles < max(b_left) - inc)
    assert in_left.any() and np.all(ranges[in_left] == 25.0)
    b_right = [CAMERA.bearing_of_column(c) for c in (500, 530)]
    in_right = (angles > min(b_right) + inc) & (angles < max(b_right) - inc)
    assert in_right.any() and np.all(ranges[in_right] == 1000.0)
    free = (angles > 0.05) & (angles < 0.2)
    assert np.all(np.isinf(ranges[free]))
    assert obstacle_position(left, 2.0) == pytest.approx(
        (25 * math.cos(0.4), 25 * math.sin(0.4), -2.0))
    assert obstacle_position(right, 2.0) == pytest.approx((math.cos(-0.3), math.sin(-0.3), 0))


# --- persistence ----------------------------------------------------------------------------


def test_persistence_k_of_n_rejects_a_one_frame_glint():
    det = ObstacleDetector(persistence_k=2, persistence_n=3)
    box = (300, 320, 50, 36)
    boat = as_u8(with_boat(sea(8), *box))
    water = as_u8(sea(8))
    assert det.detect(boat, flat_horizon(), CAMERA).obstacles == []      # seen 1 of 3
    assert len(det.detect(boat, flat_horizon(), CAMERA).obstacles) == 1  # seen 2 of 3
    det.reset()
    glint = as_u8(with_boat(sea(9), 100, 400, 50, 36, value=250.0))
    assert det.detect(glint, flat_horizon(), CAMERA).obstacles == []
    assert det.detect(water, flat_horizon(), CAMERA).obstacles == []
    assert det.detect(water, flat_horizon(), CAMERA).obstacles == []


# --- bad inputs -----------------------------------------------------------------------------


def test_bad_inputs():
    det = ObstacleDetector()
    with pytest.raises(ValueError):
        det.detect(np.zeros((10, 10, 3), np.uint8), None)
    for shape in ((1, 1), (4, 7), (7, 200)):
        r = det.detect(np.zeros(shape, np.uint8), None)
        assert r.obstacles == [] and r.mask.shape == shape
    flat = det.detect(np.full((H, W), 90, np.uint8), flat_horizon(), CAMERA)
    assert flat.obstacles == [] and flat.scale is None
    noisy = sea(10)
    noisy[300:310, 300:310] = np.nan
    noisy[0, 0] = np.inf
    r = det.detect(noisy, flat_horizon(), CAMERA)
    assert r.mask.shape == (H, W)
    # Horizon at the bottom: no water, nothing to find.
    assert det.detect(as_u8(sea(1)), flat_horizon(H - 1.0), CAMERA).obstacles == []
    with pytest.raises(ValueError):
        ObstacleDetector('clever')
    with pytest.raises(ValueError):
        ObstacleDetector(no_such_parameter=1)
    with pytest.raises(ValueError):
        ObstacleDetector(persistence_k=3, persistence_n=2)
    with pytest.raises(ValueError):
        ObstacleDetector(ObstacleParams.faithful(), bins=1)
    with pytest.raises(ValueError):
        det.detect(as_u8(sea(1)), None, water_mask=np.ones((5, 5), bool))


def test_water_mask_below_follows_a_tilted_horizon():
    hz = horizon_from_points([[0, 100], [W - 1, 200]], W, H)
    m = water_mask_below(hz, W, H, margin_px=2)
    assert not m[102, 0] and m[103, 0]
    assert not m[202, W - 1] and m[203, W - 1]
    assert water_mask_below(None, W, H).all()


class _RowsHorizon:
    found = True

    def __init__(self, rows):
        self.rows = np.asarray(rows, float)

    def row_at(self, x):
        return self.rows[np.asarray(x, int)]


@pytest.mark.parametrize('margin', [0.0, 2.0, 2.5, -1.0, np.inf, np.nan])
def test_water_mask_below_is_the_float_comparison(margin):
    cols = np.arange(W)
    rows = np.where(cols % 7 == 0, np.round(150 + 0.3 * cols), 150.25 + 0.3 * cols)
    rows[::50] = [np.nan, np.inf, -np.inf, -40.0, H + 10.0, H - 1.0, 0.0, 3.5, 7.0, 9.0,
                  1e12, -1e12, 60.0][:rows[::50].size]
    hz = _RowsHorizon(rows)
    finite = np.where(np.isfinite(rows), rows, H)
    expected = np.arange(H, dtype=float)[:, None] > finite[None, :] + margin
    got = water_mask_below(hz, W, H, margin)
    assert got.dtype == bool and np.array_equal(got, expected)


def test_presets_are_frozen_and_the_faithful_one_is_the_thesis_sweep():
    faithful = ObstacleParams.faithful()
    assert faithful.variant == 'faithful' and faithful.bins == 255
    assert faithful.scales[0] == pytest.approx(0.1) and faithful.scales[-1] == pytest.approx(12)
    assert len(faithful.scales) == 120
    with pytest.raises(AttributeError):
        faithful.bins = 128
    assert ObstacleDetector(faithful).variant == 'faithful'
    assert ObstacleDetector('improved', merge_px=4).params == ObstacleParams.improved(merge_px=4)


def test_region_gradient_and_row_normalised_equal_the_whole_image_formulas():
    from watercraft_vision.core.obstacles.detector import region_gradient
    from watercraft_vision.core.obstacles.detector import row_normalised
    from watercraft_vision.core.scalespace import sobel_magnitude
    grey = sea(5)
    for row in (0.5, 200.0, 478.5):
        region = water_mask_below(flat_horizon(row), W, H, 3.0)
        whole = sobel_magnitude(grey)
        whole[~region] = 0.0
        grad = region_gradient(grey, region)
        # Equal up to the last bit (OpenCV's vector loops may end a short row differently).
        np.testing.assert_allclose(grad, whole, rtol=1e-6, atol=1e-6)
        assert not grad[~region].any()
        sums = whole.sum(axis=1, dtype=np.float64)
        counts = region.sum(axis=1).astype(np.float64)
        k = np.ones(16) / 16
        with np.errstate(divide='ignore', invalid='ignore'):
            mean = np.where(np.convolve(counts, k, 'same') > 0,
                            np.convolve(sums, k, 'same') / np.convolve(counts, k, 'same'), 1.0)
        expected = whole / np.maximum(mean, 1e-3).astype(np.float32)[:, None]
        np.testing.assert_allclose(row_normalised(grad, region, 16), expected, rtol=1e-6)
    empty = np.zeros((H, W), bool)
    assert not region_gradient(grey, empty).any()
    assert not row_normalised(region_gradient(grey, empty), empty).any()


def glassy_sea(seed):
    """A flat sky over nearly textureless water (std below one grey level)."""
    rng = np.random.default_rng(seed)
    img = np.zeros((H, W), np.float32)
    img[:int(HORIZON_ROW)] = 200.0
    noise = rng.normal(0, 1, (H - int(HORIZON_ROW), W)).astype(np.float32)
    img[int(HORIZON_ROW):] = 120.0 + 0.8 * cv2.GaussianBlur(noise, (0, 0), 1.5)
    return img


@pytest.mark.parametrize('seed', [0, 1, 3])
def test_glassy_water_has_no_obstacle_and_a_hull_on_it_is_found(seed):
    # In units of the row's texture (a fraction of a grey level) the water's own blobs are
    # rare and strong; in grey levels they are not, and the edge-strength floor drops them.
    grey = as_u8(glassy_sea(seed))
    assert ObstacleDetector(min_edge_grey=0.0).detect(grey, flat_horizon(), CAMERA,
                                                       1.5).obstacles != []
    assert ObstacleDetector().detect(grey, flat_horizon(), CAMERA, 1.5).obstacles == []
    box = (400, 300, 40, 16)
    hull = as_u8(with_boat(glassy_sea(seed), *box, value=60.0))
    found = ObstacleDetector().detect(hull, flat_horizon(), CAMERA, 1.5).obstacles
    assert len(found) == 1 and iou(found[0].bbox, box) > 0.5


def test_is_faint_asks_for_a_step_of_about_twice_the_floor():
    from watercraft_vision.core.obstacles import is_faint
    from watercraft_vision.core.scalespace import sobel_magnitude
    region = np.ones((60, 80), bool)
    for step, faint in ((10.0, True), (40.0, True), (60.0, False)):
        img = np.full((60, 80), 100.0, np.float32)
        img[20:40, 30:50] -= step
        grad = sobel_magnitude(img)
        assert is_faint((25, 15, 30, 30, 0), grad, region, 25.0) is faint
    assert not is_faint((25, 15, 30, 30, 0), grad, np.zeros((60, 80), bool), 25.0)


def test_is_faint_decides_as_the_quantile_of_the_box_does():
    # Counting the values below the floor decides as np.quantile would, floors on and
    # between the values themselves included (the interpolated case falls back to it).
    from watercraft_vision.core.obstacles import is_faint
    rng = np.random.default_rng(5)
    for trial in range(200):
        h, w = rng.integers(1, 12, size=2)
        grad = np.round(rng.gamma(1.5, 8.0, (h, w)), int(trial % 3)).astype(np.float32)
        region = rng.random((h, w)) < 0.8
        if trial % 7 == 0:
            grad[rng.random((h, w)) < 0.1] = np.nan
        values = grad[region]
        floors = [15.0, 0.0, 1e9] + ([float(rng.choice(values))] if values.size else [])
        for floor in floors:
            for q in (0.95, 0.5, 1.0, 0.0):
                expected = bool(values.size) and float(np.quantile(values, q)) < floor
                assert is_faint((0, 0, w, h, 0), grad, region, floor, q) is expected


def _boxes_by_stats(mask, merge_px, min_area_px):
    """boxes_of_mask spelled out: each group's box cut to the edge pixels inside it."""
    src = mask.astype(np.uint8)
    if merge_px:
        src = cv2.dilate(src, np.ones((2 * merge_px + 1,) * 2, np.uint8))
    count, labels, stats = component_stats(src)
    boxes = []
    for k in range(1, count):
        x, y, bw, bh = (int(v) for v in stats[k, :4])
        ys, xs = np.nonzero((labels[y:y + bh, x:x + bw] == k) & mask[y:y + bh, x:x + bw])
        if ys.size >= min_area_px:
            boxes.append((x + int(xs.min()), y + int(ys.min()), int(np.ptp(xs)) + 1,
                          int(np.ptp(ys)) + 1, int(ys.size)))
    return boxes


@pytest.mark.parametrize('merge_px, min_area_px', [(0, 1), (3, 5), (8, 40)])
def test_boxes_of_mask_are_the_groups_cut_to_their_edge_pixels(merge_px, min_area_px):
    rng = np.random.default_rng(merge_px)
    mask = rng.random((120, 160)) < 0.01
    mask[30:60, 40:44] = True
    mask[80, 10:150] = True
    assert boxes_of_mask(mask, merge_px, min_area_px) == \
        _boxes_by_stats(mask, merge_px, min_area_px)
