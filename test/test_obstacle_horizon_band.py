"""Objects on the sea horizon, the hull mask, the danger flag and the water-mask input.

Synthetic frames drawn here: a hazy sky over a sea with a horizon at row 200, a distant
ship rising above the line, a bird in the sky, a waterfront of many buildings.
"""

import cv2
import numpy as np
import pytest

from watercraft_vision.core.camera import CameraModel
from watercraft_vision.core.horizon import horizon_from_points
from watercraft_vision.core.obstacles import horizon_objects
from watercraft_vision.core.obstacles import ObstacleDetector
from watercraft_vision.core.obstacles import ObstacleParams
from watercraft_vision.core.obstacles import polygon_mask
from watercraft_vision.core.obstacles.horizon_band import rectified_band
from watercraft_vision.core.stats import row_median

W, H, HORIZON_ROW = 640, 480, 200
CAMERA = CameraModel.from_fov(W, H, 60.0)


def flat_horizon(row=HORIZON_ROW):
    return horizon_from_points([[0, row], [W - 1, row]], W, H)


def hazy_sea(seed):
    """A hazy sky (faint noise) over a water texture, both nearly constant along rows."""
    rng = np.random.default_rng(seed)
    img = np.zeros((H, W), np.float32)
    img[:HORIZON_ROW] = np.linspace(205, 195, HORIZON_ROW)[:, None]
    img[:HORIZON_ROW] += rng.normal(0, 0.8, (HORIZON_ROW, W))
    noise = cv2.GaussianBlur(rng.normal(0, 1, (H - HORIZON_ROW, W)).astype(np.float32),
                             (0, 0), 1.5)
    img[HORIZON_ROW:] = 120 + 6 * noise / noise.std()
    return img


def as_u8(img):
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def ship(img, x, w, hull_h, value=160.0, mast_h=0):
    """A hull standing on the horizon (foot 2 rows under the line), with a mast."""
    out = img.copy()
    out[HORIZON_ROW - hull_h + 2:HORIZON_ROW + 2, x:x + w] = value
    if mast_h:
        out[HORIZON_ROW - hull_h - mast_h:HORIZON_ROW - hull_h + 2, x + w // 2:x + w // 2 + 2] = \
            value
    return out


def test_a_ship_rising_above_the_horizon_is_found_and_the_search_below_misses_it():
    grey = as_u8(ship(hazy_sea(0), 300, 40, 9, mast_h=8))
    below_only = ObstacleDetector(horizon_objects=False).detect(grey, flat_horizon(), CAMERA)
    assert below_only.obstacles == []
    found = ObstacleDetector().detect(grey, flat_horizon(), CAMERA, 1.5).obstacles
    assert len(found) == 1
    x, y, w, h = found[0].bbox
    assert abs(x - 300) <= 2 and abs(x + w - 340) <= 2 and y <= HORIZON_ROW - 9
    # Its foot is at the horizon: far on flat water, never in the danger zone.
    assert found[0].range_m > 500.0 and not found[0].danger


def test_a_hull_above_a_line_placed_at_the_foot_of_the_haze_is_found():
    # Under haze the line is the end of the sky's ramp, and the far sea's edge, on which
    # distant hulls stand, lies above it: 6 % of the height here.
    lift = int(0.06 * H)
    img = hazy_sea(5)
    img[HORIZON_ROW - lift - 12:HORIZON_ROW - lift, 300:340] = 160.0
    grey = as_u8(img)
    found = ObstacleDetector().detect(grey, flat_horizon(), CAMERA).obstacles
    assert [abs(o.bbox[0] - 300) <= 2 for o in found] == [True]
    assert ObstacleDetector(band_foot_above=0.05).detect(grey, flat_horizon(),
                                                         CAMERA).obstacles == []


def test_a_seam_a_few_rows_high_on_the_line_is_not_a_hull():
    img = hazy_sea(6)
    img[HORIZON_ROW - 5:HORIZON_ROW, 200:260] = 150.0        # 5 rows: 1 % of the height
    img[HORIZON_ROW - 12:HORIZON_ROW, 400:440] = 150.0       # 12 rows: a hull
    grey = as_u8(img)
    found = ObstacleDetector().detect(grey, flat_horizon(), CAMERA).obstacles
    assert [abs(o.bbox[0] - 400) <= 2 for o in found] == [True]
    seams_too = ObstacleDetector(band_min_box_height=0.0).detect(grey, flat_horizon(), CAMERA)
    assert sorted(abs(o.bbox[0] - 200) <= 2 for o in seams_too.obstacles) == [False, True]


def test_a_bird_in_the_sky_and_an_empty_horizon_give_nothing():
    img = hazy_sea(1)
    img[120:128, 200:214] = 90.0          # a bird, 70 rows above the horizon
    grey = as_u8(img)
    assert ObstacleDetector().detect(grey, flat_horizon(), CAMERA).obstacles == []
    assert ObstacleDetector().detect(as_u8(hazy_sea(2)), flat_horizon(), CAMERA).obstacles == []


def test_a_coast_on_the_horizon_is_not_a_vessel():
    img = hazy_sea(3)
    img[HORIZON_ROW - 20:HORIZON_ROW + 1, 0:300] = 150.0       # a coast, half the width
    rows = np.full(W, float(HORIZON_ROW))
    boxes, _ = horizon_objects(as_u8(img), rows)
    assert boxes == []


def test_a_row_of_buildings_is_clutter_when_asked():
    img = hazy_sea(4)
    for k in range(8):                                          # eight towers 20 px apart
        img[HORIZON_ROW - 16:HORIZON_ROW + 1, 100 + 20 * k:108 + 20 * k] = 150.0
    rows = np.full(W, float(HORIZON_ROW))
    boxes, _ = horizon_objects(as_u8(img), rows, clutter_max=1.0)
    assert len(boxes) == 8
    boxes, _ = horizon_objects(as_u8(img), rows, clutter_max=1.0, clutter_count=3)
    assert boxes == []


def test_the_band_follows_a_tilted_horizon():
    tilted = horizon_from_points([[0, 180], [W - 1, 220]], W, H)
    rows = tilted.row_at(np.arange(W, dtype=float))
    # Sky over water split along the tilted line, then a hull on it at x = 400.
    rng = np.random.default_rng(5)
    noise = cv2.GaussianBlur(rng.normal(0, 1, (H, W)).astype(np.float32), (0, 0), 1.5)
    water = 120 + 6 * noise / noise.std()
    yy = np.arange(H)[:, None]
    img = np.where(yy < rows[None, :], 200.0 + rng.normal(0, 0.8, (H, W)), water)
    foot = int(round(rows[420]))
    img[foot - 10:foot + 2, 400:440] = 150.0
    boxes, _ = horizon_objects(as_u8(img), rows)
    assert len(boxes) == 1 and abs(boxes[0][0] - 400) <= 2


def test_the_hull_polygon_masks_the_boats_own_bow():
    img = hazy_sea(6)
    img[420:480, 280:360] = 20.0                 # the bow in view at the bottom centre
    grey = as_u8(img)
    assert ObstacleDetector().detect(grey, flat_horizon(), CAMERA).obstacles != []
    hull = ((0.4, 0.85), (0.6, 0.85), (0.6, 1.0), (0.4, 1.0))
    masked = ObstacleDetector(hull_polygon=hull)
    assert masked.detect(grey, flat_horizon(), CAMERA).obstacles == []
    flat = ObstacleDetector(hull_polygon=[0.4, 0.85, 0.6, 0.85, 0.6, 1.0, 0.4, 1.0])
    assert flat.params.hull_polygon == hull
    m = polygon_mask(hull, W, H)
    assert m[450, 320] and not m[450, 200] and not m[300, 320]
    with pytest.raises(ValueError):
        ObstacleParams(hull_polygon=((0.1, 0.1), (0.2, 0.2)))
    with pytest.raises(ValueError):
        ObstacleParams(hull_polygon=((0.1, 0.1), (0.2, 0.2), (1.5, 0.3)))


def test_danger_flag_by_range():
    img = hazy_sea(7)
    img[300:316, 100:124] = 20.0   # foot 115 rows under the horizon: ~7 m at h = 1.5 m
    img[212:220, 500:520] = 20.0   # foot 19 rows under: ~44 m
    grey = as_u8(img)
    found = ObstacleDetector().detect(grey, flat_horizon(), CAMERA, 1.5).obstacles
    by_x = {(o.bbox[0] + 50) // 100: o for o in found}
    assert set(by_x) == {1, 5}
    assert by_x[1].range_m < 30.0 and by_x[1].danger
    assert by_x[5].range_m > 30.0 and not by_x[5].danger
    wide = ObstacleDetector(danger_range_m=60.0).detect(grey, flat_horizon(), CAMERA, 1.5)
    assert all(o.danger for o in wide.obstacles)


def test_a_water_mask_replaces_the_below_horizon_model():
    img = hazy_sea(8)
    img[HORIZON_ROW:300, :] = 60.0                     # a dark shore between sky and water
    img[HORIZON_ROW:300, :] += np.random.default_rng(8).normal(0, 25, (100, W))
    img[360:380, 300:330] = 230.0                      # a white boat in the water
    grey = as_u8(img)
    water = np.zeros((H, W), bool)
    water[300:, :] = True
    water[360:380, 300:330] = False                    # the boat: a hole in the water
    det = ObstacleDetector(horizon_objects=False)
    on_water = det.detect(grey, flat_horizon(), CAMERA, water_mask=water).obstacles
    assert len(on_water) == 1
    x, y, w, h = on_water[0].bbox
    assert 290 <= x <= 302 and 355 <= y <= 362
    blobs = det.detect(grey, flat_horizon(), CAMERA, water_mask=water,
                       water_blobs=[(300, 360, 30, 20)]).obstacles
    assert len(blobs) == 1
    with pytest.raises(ValueError):
        det.detect(grey, flat_horizon(), CAMERA, water_mask=water[:10])


def test_rectified_band_samples_as_the_whole_image_does():
    # Only the rows the band reaches are sampled: the values must be the whole image's.
    rng = np.random.default_rng(4)
    grey = rng.integers(0, 256, (120, 160)).astype(np.uint8)
    for start, end in ((0.3, 40.7), (60.25, 61.9), (-5.0, 30.0), (100.0, 125.5)):
        rows = np.linspace(start, end, 160)
        band, valid, _ = rectified_band(grey, rows, 12, 4)
        offsets = np.arange(-12, 5, dtype=np.float64)
        want = cv2.remap(grey.astype(np.float32),
                         np.broadcast_to(np.arange(160, dtype=np.float32), (17, 160)).copy(),
                         (rows[None, :] + offsets[:, None]).astype(np.float32),
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        np.testing.assert_array_equal(band, want)


@pytest.mark.parametrize('columns', [1, 2, 3, 159, 160])
def test_row_median_is_numpys_to_the_bit(columns):
    rng = np.random.default_rng(columns)
    values = (rng.random((20, columns)) * 255).astype(np.float32)
    values[:, ::3] = np.round(values[:, ::3])       # ties, as grey levels give
    expected = np.median(values, axis=1, keepdims=True)
    got = row_median(values)
    assert got.dtype == expected.dtype and got.shape == expected.shape
    assert got.tobytes() == expected.tobytes()
