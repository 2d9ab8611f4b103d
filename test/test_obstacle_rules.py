"""The improved variant's intensity rules: dark bodies outside the water's range, glint fields.

Synthetic scenes drawn here: a continuous water texture under a flat horizon, with sun
glitter (many small bright specks), a white hull, a dark buoy on rough water, a dark shore
strip and a thin dark streak.
"""

import cv2
import numpy as np
import pytest

from watercraft_vision.core.camera import CameraModel
from watercraft_vision.core.horizon import horizon_from_points
from watercraft_vision.core.obstacles import component_stats
from watercraft_vision.core.obstacles import dark_bodies
from watercraft_vision.core.obstacles import is_glint_field
from watercraft_vision.core.obstacles import merge_boxes
from watercraft_vision.core.obstacles import ObstacleDetector
from watercraft_vision.core.obstacles import water_range
from watercraft_vision.evaluation.boxes import iou_matrix

W, H, HORIZON_ROW = 640, 480, 200
CAMERA = CameraModel.from_fov(W, H, 60.0)


def flat_horizon(row=HORIZON_ROW):
    return horizon_from_points([[0, row], [W - 1, row]], W, H)


def sea(seed, level=95.0, amplitude=7.0):
    """Smooth sky over a continuous water texture whose grain grows towards the camera."""
    rng = np.random.default_rng(seed)
    img = np.zeros((H, W), np.float32)
    img[:HORIZON_ROW] = np.linspace(215, 190, HORIZON_ROW)[:, None]
    noise = rng.normal(0, 1, (H - HORIZON_ROW, W)).astype(np.float32)
    fine = cv2.GaussianBlur(noise, (0, 0), 1.0)
    coarse = cv2.GaussianBlur(noise, (0, 0), 2.5)
    depth = np.linspace(0, 1, H - HORIZON_ROW)[:, None]
    tex = (1 - depth) * fine / fine.std() + depth * coarse / coarse.std()
    img[HORIZON_ROW:] = level + amplitude * tex
    return img


def glitter(img, seed, x0=260, y0=360, w=140, h=100, count=70, value=235.0):
    """Sun glitter: many small bright specks (1 to 3 rows, 2 to 6 columns) in a patch."""
    rng = np.random.default_rng(seed)
    out = img.copy()
    for _ in range(count):
        x = int(rng.integers(x0, x0 + w - 6))
        y = int(rng.integers(y0, y0 + h - 3))
        out[y:y + int(rng.integers(1, 4)), x:x + int(rng.integers(2, 7))] = value
    return out


def as_u8(img):
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def iou(a, b):
    """IoU of two [x, y, w, h] boxes, by the evaluation's own function."""
    return float(iou_matrix([a], [b])[0, 0])


# --- sun glitter ------------------------------------------------------------------------------


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_a_glitter_field_is_rejected(seed):
    grey = as_u8(glitter(sea(seed), seed))
    # The boundary sweep alone takes the glitter for an obstacle (its blurred gradient
    # fills the tiles) ...
    without = ObstacleDetector(glint_max_share=0.0).detect(grey, flat_horizon(), CAMERA)
    assert without.obstacles != []
    # ... the glint test sees a field of specks, none dominant, and drops it.
    assert ObstacleDetector().detect(grey, flat_horizon(), CAMERA).obstacles == []


def test_a_white_hull_is_one_body_and_kept():
    box = (300, 330, 60, 14)
    img = sea(3)
    x, y, w, h = box
    img[y:y + h, x:x + w] = 235.0
    found = ObstacleDetector().detect(as_u8(img), flat_horizon(), CAMERA).obstacles
    assert len(found) == 1 and iou(found[0].bbox, box) > 0.5


def test_a_swimmer_in_the_glitter_is_found_on_its_own():
    swimmer = (320, 400, 20, 10)    # 0.15 m wide at 200 rows under the horizon, h = 1.5 m
    img = glitter(sea(4), 4)
    x, y, w, h = swimmer
    img[y:y + h, x:x + w] = 10.0
    found = ObstacleDetector().detect(as_u8(img), flat_horizon(), CAMERA, 1.5).obstacles
    assert len(found) == 1
    assert iou(found[0].bbox, swimmer) > 0.5


def test_glint_field_judges_only_fields_with_enough_bright_pixels():
    grey = np.full((40, 60), 90, np.uint8)
    region = np.ones(grey.shape, bool)
    hi = np.full(40, 120.0, np.float32)
    specks = grey.copy()
    for k in range(12):          # 12 specks of 2 x 3 px: a field
        specks[3 * (k % 6) + 2:3 * (k % 6) + 4, 5 * k:5 * k + 3] = 230
    assert is_glint_field((0, 0, 60, 40, 0), specks, region, hi)
    body = grey.copy()
    body[10:22, 10:40] = 230     # one coherent bright body with two crumbs
    body[30, 50:52] = 230
    body[35, 5:7] = 230
    assert not is_glint_field((0, 0, 60, 40, 0), body, region, hi)
    few = grey.copy()
    few[5:7, 5:8] = 230          # three specks, 18 px: too few to call it a field
    few[15:17, 20:23] = 230
    few[25:27, 40:43] = 230
    assert not is_glint_field((0, 0, 60, 40, 0), few, region, hi)


def test_one_speck_of_the_glitter_path_is_judged_among_its_neighbours():
    grey = np.full((100, 120), 90, np.uint8)
    region = np.ones(grey.shape, bool)
    hi = np.full(100, 120.0, np.float32)
    grey[47:53, 55:65] = 230                      # the speck the sweep boxed: 60 px
    for k in range(12):                           # its neighbours in the sun's path
        y, x = 30 + 4 * (k % 4) + 20 * (k // 8), 30 + 12 * (k % 6)
        if not (44 <= y <= 55 and 52 <= x <= 67):
            grey[y:y + 2, x:x + 3] = 230
    box = (55, 47, 10, 6, 60)
    assert not is_glint_field(box, grey, region, hi, context_px=0)
    assert is_glint_field(box, grey, region, hi, context_px=32)


def test_persistence_counts_candidates_not_every_edge_pixel():
    # Frame 1: a glitter field (dropped by the glint test, yet its tiles hold edges);
    # frames 2 and 3: one white blob where the field was.  Seen in 2 of 3 frames as a
    # candidate only from frame 3 on.
    blob = (300, 400, 24, 9)
    field = as_u8(glitter(sea(12), 12))
    img = sea(12)
    x, y, w, h = blob
    img[y:y + h, x:x + w] = 235.0
    single = as_u8(img)
    by_candidates = ObstacleDetector(persistence_k=2, persistence_n=3)
    by_mask = ObstacleDetector(persistence_k=2, persistence_n=3, persistence_of='mask')
    for det in (by_candidates, by_mask):
        assert det.detect(field, flat_horizon(), CAMERA, 1.5).obstacles == []
    assert by_candidates.detect(single, flat_horizon(), CAMERA, 1.5).obstacles == []
    assert len(by_mask.detect(single, flat_horizon(), CAMERA, 1.5).obstacles) == 1
    third = by_candidates.detect(single, flat_horizon(), CAMERA, 1.5).obstacles
    assert len(third) == 1 and iou(third[0].bbox, blob) > 0.5


# --- dark bodies ------------------------------------------------------------------------------


@pytest.mark.parametrize('seed', [5, 6, 7])
def test_a_dark_buoy_on_rough_water_is_found(seed):
    # Rough water: texture gradients as strong as a small buoy's boundary, so the tile's
    # Otsu trace does not reach 3 times its row's (the boundary sweep misses it); the
    # buoy's grey level lies far outside the water's range in its row band.
    buoy = (420, 250, 12, 18)
    img = sea(seed, level=110.0, amplitude=30.0)
    x, y, w, h = buoy
    img[y:y + h, x:x + w] = 5.0
    grey = as_u8(img)
    assert ObstacleDetector(dark_bodies=False).detect(grey, flat_horizon(),
                                                      CAMERA).obstacles == []
    found = ObstacleDetector().detect(grey, flat_horizon(), CAMERA).obstacles
    assert any(iou(o.bbox, buoy) > 0.5 for o in found)
    assert len(found) == 1


def test_rough_water_alone_gives_no_dark_body():
    for seed in (5, 6, 7):
        grey = as_u8(sea(seed, level=110.0, amplitude=30.0))
        assert ObstacleDetector().detect(grey, flat_horizon(), CAMERA).obstacles == []


def test_dark_shore_and_thin_streaks_are_not_bodies():
    img = sea(8)
    img[380:H, 0:150] = 10.0          # a dark shore in the image's corner: not ringed by water
    img[300:302, 250:350] = 10.0      # a thin dark streak: gone after the opening
    img[330:345, 450:470] = 10.0      # a buoy: kept
    grey = as_u8(img)
    region = np.arange(H)[:, None] > HORIZON_ROW + 3
    region = np.broadcast_to(region, (H, W)).copy()
    lo, hi = water_range(grey, region)
    boxes, outline = dark_bodies(grey, region, lo, hi)
    assert [b[:4] for b in boxes] == [(450, 330, 20, 15)]
    # The outline is the body's boundary with the water (255 in the published mask).
    assert outline[330, 455] and outline[344, 460] and not outline[337, 460]


def test_a_small_dark_blob_is_a_body_far_away_but_texture_near_the_camera():
    # 7 x 6 px: at 20 rows under the horizon that is a 0.5 m object (h = 1.5 m), at 250
    # rows a 4 cm one, smaller than any obstacle (min_size_m = 0.1 m).
    far, near = (300, 221, 7, 6), (300, 444, 7, 6)
    img = sea(11)
    for x, y, w, h in (far, near):
        img[y:y + h, x:x + w] = 5.0
    grey = as_u8(img)
    region = np.broadcast_to(np.arange(H)[:, None] > HORIZON_ROW + 3, (H, W)).copy()
    lo, hi = water_range(grey, region)
    rows = np.full(W, float(HORIZON_ROW))
    sized, _ = dark_bodies(grey, region, lo, hi, min_size_m=0.1, camera_height_m=1.5,
                           horizon_rows=rows)
    assert [b[:4] for b in sized] == [far]
    unsized, _ = dark_bodies(grey, region, lo, hi)
    assert sorted(b[:4] for b in unsized) == [far, near]


def test_water_range_per_row_band_ignores_a_narrow_foreground():
    img = sea(9)
    img[260:276, 300:315] = 5.0                          # 2 % of its band's pixels
    img[HORIZON_ROW:] += np.linspace(40, -40, H - HORIZON_ROW)[:, None]  # far bright, near dark
    grey = as_u8(img)
    region = np.broadcast_to(np.arange(H)[:, None] > HORIZON_ROW + 3, (H, W)).copy()
    lo, hi = water_range(grey, region, band_px=16)
    water = grey[256:272, :300]
    assert lo[265] <= np.percentile(water, 1) and hi[265] >= np.percentile(water, 99)
    assert lo[265] > 20.0                                # the buoy at 5 lies outside
    # Per row band: far-field water is brighter than the near-field range allows.
    assert np.percentile(grey[210:220], 50) > hi[470]
    # Left out (a candidate's box), a wide foreground does not widen the range.
    wide = grey.copy()
    wide[340:356, 100:500] = 250
    exclude = np.zeros(grey.shape, bool)
    exclude[330:360, 90:510] = True
    _, hi_wide = water_range(wide, region, band_px=16)
    _, hi_excl = water_range(wide, region, band_px=16, exclude=exclude)
    assert hi_wide[345] > 200 > hi_excl[345]


def test_component_stats_match_opencv():
    rng = np.random.default_rng(10)
    for k in range(10):
        m = (rng.random((50, 70)) > 0.75).astype(np.uint8)
        m[:k * 3] = 0
        n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        n2, labels2, stats2 = component_stats(m, connectivity=8)
        assert n2 == n
        assert np.array_equal(labels2, labels)
        assert np.array_equal(stats2, stats)
    n, _, stats = component_stats(np.zeros((5, 6), np.uint8))
    assert n == 1 and stats[0].tolist() == [0, 0, 6, 5, 30]


def test_merge_boxes_joins_overlapping_boxes_and_keeps_the_rest():
    boxes = [(10, 10, 20, 20, 50)]
    merged = merge_boxes(boxes, [(25, 25, 10, 10, 8), (100, 100, 5, 5, 3)], gap_px=0)
    assert merged == [(10, 10, 25, 25, 58), (100, 100, 5, 5, 3)]
    assert merge_boxes([], [(1, 2, 3, 4, 5)]) == [(1, 2, 3, 4, 5)]


def test_the_faithful_variant_has_neither_rule():
    det = ObstacleDetector('faithful')
    assert det.params.dark_bodies is False and det.params.glint_max_share == 0.0
