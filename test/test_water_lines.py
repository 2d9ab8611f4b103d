"""The strongest near-horizontal edge that starts the water model's bands."""

import math

import cv2
import numpy as np

from watercraft_vision.core.water import WaterModel
from watercraft_vision.core.water import WaterParams
from watercraft_vision.core.water.lines import strongest_line
from watercraft_vision.core.water.reduce import reduced_copy


def tilted_step(width=640, height=480, row0=300.0, tilt_deg=5.0, seed=0):
    """Bright above, dark below a tilted line, with noise; the line's rows per column."""
    rng = np.random.default_rng(seed)
    cols = np.arange(width, dtype=float)
    rows = row0 + math.tan(math.radians(tilt_deg)) * (cols - width / 2)
    grid = np.arange(height, dtype=float)[:, None]
    image = np.where(grid < rows[None, :], 170.0, 70.0) + rng.normal(0, 6, (height, width))
    return np.clip(image, 0, 255).astype(np.uint8), rows


def test_the_line_follows_a_tilted_step_at_full_resolution():
    grey, rows = tilted_step()
    found = strongest_line(grey)
    assert found.shape == (640,)
    assert np.abs(found - rows).max() < 3.0


def reeds_and_a_quay(share=0.25, width=640, height=480, row=330, seed=0):
    """Reeds (contrast stripes 55 degrees from horizontal) over the whole frame, except a
    dark quay basin below ``row`` on the left ``share`` of the width."""
    rng = np.random.default_rng(seed)
    y = np.arange(height)[:, None]
    x = np.arange(width)[None, :]
    phase = (x + y / math.tan(math.radians(55))) / 9.0
    image = 150 + 60 * np.sign(np.sin(phase * 2 * math.pi))
    image = np.where((y >= row) & (x < share * width), 40.0, image)
    image = image + rng.normal(0, 4, (height, width))
    return np.clip(image, 0, 255).astype(np.uint8), row


def test_steep_texture_does_not_outvote_a_short_near_horizontal_edge():
    # Every edge pixel votes for every angle; the reeds' edges, far from horizontal, would
    # add up to a tilted line across them with more votes than the quay's foot (a quarter
    # of the width).  Only pixels whose gradient is near vertical vote.
    for seed in range(3):
        grey, row = reeds_and_a_quay(seed=seed)
        found = strongest_line(grey)
        assert found is not None
        assert np.abs(found[:160] - row).max() < 3.0


def test_no_line_in_a_flat_frame_and_none_steeper_than_the_limit():
    assert strongest_line(np.full((240, 320), 128, np.uint8)) is None
    grey, _ = tilted_step(320, 240, 120.0, tilt_deg=45.0)
    assert strongest_line(grey, max_tilt_deg=30.0) is None


def test_the_line_starts_the_water_below_a_shore_far_from_the_default_bands():
    # Sky (flat, bright) in the top 10 %, a textured shore down to 80 %, calm water below:
    # the default bands put the water's start at half the height, far above the shore's
    # foot; started at the frame's strongest edge, the fit finds the foot.
    rng = np.random.default_rng(3)
    height, width = 240, 320
    image = np.zeros((height, width, 3), np.uint8)
    image[:24] = (95, 100, 110)
    shore = rng.integers(40, 160, (168, width // 4, 1)).repeat(4, axis=1)
    image[24:192] = np.clip(shore * np.array([0.6, 0.9, 0.5]), 0, 255).astype(np.uint8)
    image[192:] = (20, 30, 45)
    image[192:] = np.clip(image[192:] + rng.normal(0, 2, (48, width, 3)), 0, 255)
    started = WaterModel(WaterParams.improved()).segment(image, encoding='rgb8')
    assert np.median(np.abs(started.edge_rows - 192)) <= 3.0
    # Without the line (neither the start nor the pull toward it) the fit stays far off.
    banded = WaterModel(WaterParams.improved(line_start=False, line_weight=0.0)).segment(
        image, encoding='rgb8')
    assert np.median(np.abs(banded.edge_rows - 192)) > 10.0


def test_a_float_luminance_gives_the_same_line():
    grey, _ = tilted_step()
    np.testing.assert_array_equal(strongest_line(grey), strongest_line(grey.astype(np.float32)))
    small, _ = tilted_step(200, 150, 90.0)
    np.testing.assert_array_equal(strongest_line(small),
                                  strongest_line(small.astype(np.float32)))


def test_reduced_copy_sizes_and_values():
    rng = np.random.default_rng(3)
    frame = cv2.GaussianBlur(rng.uniform(0, 255, (480, 640)).astype(np.float32), (0, 0), 4)
    small = reduced_copy(frame.astype(np.uint8), 224, 168)
    assert small.shape == (168, 224) and small.dtype == np.float32
    direct = cv2.resize(frame, (224, 168), interpolation=cv2.INTER_AREA)
    assert np.abs(small - direct).mean() < 1.0          # an area average either way
    assert reduced_copy(np.full((480, 640), 77, np.uint8), 160).shape == (120, 160)
    assert np.all(reduced_copy(np.full((480, 640), 77, np.uint8), 160) == 77)
    narrow = np.zeros((40, 100), np.uint8)
    assert reduced_copy(narrow, 160).shape == (40, 100)  # never enlarged
