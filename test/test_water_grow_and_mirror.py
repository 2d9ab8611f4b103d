"""Far water continued through gradual change; a shore's reflection found by its symmetry."""

import cv2
import numpy as np
import pytest
from test_water_model import draw_scene

from watercraft_vision.core.water import WaterModel
from watercraft_vision.core.water import WaterParams
from watercraft_vision.core.water.grow import grow_water
from watercraft_vision.core.water.grow import reached_upward
from watercraft_vision.core.water.reflection import band_sums
from watercraft_vision.core.water.reflection import reflection_axis

ROWS, COLS = 48, 64


def far_water_column():
    """Sky (rows 0-9), far water brightening gradually towards it (10-29), near water."""
    values = np.empty(ROWS)
    values[:10] = 0.95
    values[10:30] = np.linspace(0.70, 0.42, 20)       # steps of 0.015
    values[30:] = 0.40
    return np.repeat(values[:, None], COLS, axis=1)[:, :, None]


def test_growth_reaches_the_far_water_up_to_the_barrier_only():
    colour = far_water_column()
    water = np.zeros((ROWS, COLS), bool)
    water[30:] = True                                 # what the mixture called water
    grown = grow_water(colour, water, np.full(COLS, 10.0), 0.05)
    assert grown[10:].all() and not grown[:10].any()
    lower = grow_water(colour, water, np.full(COLS, 18.0), 0.05)
    assert lower[18:].all() and not lower[:18].any()  # never above the barrier


def test_growth_stops_at_a_step():
    colour = far_water_column()
    colour[:20] += 0.2                                # a hull or a shore: a step at row 20
    water = np.zeros((ROWS, COLS), bool)
    water[30:] = True
    grown = grow_water(colour, water, np.zeros(COLS), 0.05)
    assert grown[20:].all() and not grown[:20].any()


def test_growth_does_not_leak_along_a_sloping_shoreline():
    """The cells straddling a sloping shoreline change little from one column to the next;
    a fill that moves sideways walks along them into the shore."""
    shore, water_value = 0.95, 0.40
    boundary = 20.0 + np.arange(COLS) / 24.0          # the shoreline, in cells
    rows = np.arange(ROWS)[:, None]
    # each cell's share of shore: 1 above the line, 0 below, the straddling cell between
    share = np.clip(boundary[None, :] - rows, 0.0, 1.0)
    colour = (water_value + (shore - water_value) * share)[:, :, None]
    water = share == 0
    grown = grow_water(colour, water, np.zeros(COLS), 0.05)
    assert not (grown & (share >= 0.5)).any()
    # the sideways fill this module avoids does leak (the reason for the rule)
    mask = np.zeros((ROWS + 2, COLS + 2), np.uint8)
    seed = (COLS - 1, ROWS - 1)
    cv2.floodFill(colour[:, :, 0].astype(np.float32), mask, seed, 0, 0.05, 0.05,
                  4 | cv2.FLOODFILL_MASK_ONLY | (255 << 8))
    assert ((mask[1:-1, 1:-1] == 255) & (share >= 0.5)).any()


def mirrored_river(line=110, width=320, height=240, seed=0):
    """Overcast sky, trees down to the water line, their reflection (darker) under it."""
    rng = np.random.default_rng(seed)
    sky = np.array([235, 225, 215], np.float64)
    img = np.zeros((height, width, 3)) + sky
    trees = np.clip(rng.normal(0, 35, (line - 40, width, 1)) + np.array([50, 90, 40]), 0, 255)
    trees = cv2.GaussianBlur(trees.astype(np.float32), (0, 0), 1.5)
    img[40:line] = trees
    depth = height - line
    n = min(line - 40, depth)
    reflection = np.zeros((depth, width, 3)) + 0.75 * sky
    reflection[:n] = 0.7 * trees[::-1][:n] + np.array([5, 10, 15])
    img[line:] = reflection + rng.normal(0, 3, (depth, width, 1))
    return np.clip(img, 0, 255).astype(np.uint8)


def test_mirror_axis_of_a_reflected_shore():
    img = mirrored_river()
    rows, score = reflection_axis(img.mean(axis=2))
    assert rows.shape == (320,)
    assert np.median(np.abs(rows - 110)) <= 3
    assert score > 0.8


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_a_scene_without_a_mirror_scores_under_the_default(seed):
    _, score = reflection_axis(draw_scene(seed=seed).mean(axis=2))
    assert score < WaterParams().reflection_min_score


def test_too_small_for_a_mirror():
    rows, score = reflection_axis(np.zeros((8, 8), np.uint8))
    assert rows is None and score == 0.0


def test_the_edge_stays_at_the_water_line_over_a_reflection():
    img = mirrored_river()
    edge = WaterModel().segment(img).edge_rows
    assert np.median(np.abs(edge - 110)) <= 4
    # without the mirror the reflected trees are shore and the edge drops to their foot
    blind = WaterModel(WaterParams.improved(reflection_min_score=0.0)).segment(img).edge_rows
    assert np.median(blind - 110) > 40


def test_reached_upward_is_the_row_by_row_walk():
    rng = np.random.default_rng(5)
    for _ in range(500):
        rows, cols = int(rng.integers(2, 12)), int(rng.integers(1, 6))
        water = rng.random((rows, cols)) < rng.random()
        smooth = rng.random((rows - 1, cols)) < rng.random()
        walked = water.copy()
        for r in range(rows - 2, -1, -1):
            walked[r] |= walked[r + 1] & smooth[r]
        assert np.array_equal(reached_upward(water, smooth), walked)


@pytest.mark.parametrize('band', [8, 5])
def test_band_sums_are_numpys_sums_to_the_bit(band):
    rng = np.random.default_rng(6)
    for scale in (1e-3, 1.0, 1e4):
        values = (rng.normal(size=(97, 20 * band)) * scale).astype(np.float32)
        for v in (values, values * values):
            expected = v.reshape(97, 20, band).sum(axis=2)
            got = band_sums(v, band)
            assert got.dtype == expected.dtype and np.array_equal(got, expected)
