"""A straight line inside open water is not the water's edge (the sea ahead of a ship).

Pure checks of ``line_inside_water`` on grids, and one real frame of ../shared/data
(skipped with a message where it is absent): a bow camera's sea with ships, whose strongest
line is near the bottom of the frame.
"""

from conftest import shared_data_or_skip
import cv2
import numpy as np
import pytest

from watercraft_vision.core.horizon import HorizonDetector
from watercraft_vision.core.psi import grey_for_vision
from watercraft_vision.core.water import WaterModel
from watercraft_vision.core.water import WaterParams
from watercraft_vision.core.water.model import line_inside_water
from watercraft_vision.evaluation.horizon import read_mask
from watercraft_vision.evaluation.horizon import water_top_rows

ROWS, COLS = 48, 64


def water_from(top):
    return np.arange(ROWS)[:, None] >= np.asarray(top, float)[None, :]


def test_open_water_above_the_line_up_to_the_horizon_drops_the_line():
    water = water_from(np.full(COLS, 14))
    line, horizon = np.full(COLS, 40.0), np.full(COLS, 12.0)
    assert line_inside_water(water, line, horizon, 3.0, 10.0)


def test_a_lake_taken_for_water_over_its_quay_keeps_the_line():
    # The mixture's water reaches above the quay's foot (the line), but stops far under
    # the horizon (the tree line): that is an over-claim the line's pull corrects.
    water = water_from(np.full(COLS, 20))
    line, horizon = np.full(COLS, 30.0), np.full(COLS, 5.0)
    assert not line_inside_water(water, line, horizon, 3.0, 10.0)


def test_water_that_stops_at_the_line_keeps_it():
    water = water_from(np.full(COLS, 31))
    assert not line_inside_water(water, np.full(COLS, 30.0), np.full(COLS, 25.0), 3.0, 10.0)


def test_most_columns_decide_and_no_water_keeps_the_line():
    top = np.full(COLS, 31)
    top[:20] = 14                                   # a third of the columns open to the horizon
    line, horizon = np.full(COLS, 30.0), np.full(COLS, 12.0)
    assert not line_inside_water(water_from(top), line, horizon, 3.0, 10.0)
    top[:40] = 14
    assert line_inside_water(water_from(top), line, horizon, 3.0, 10.0)
    assert not line_inside_water(np.zeros((ROWS, COLS), bool), line, horizon, 3.0, 10.0)


@pytest.mark.slow
def test_the_sea_ahead_of_a_ship_is_water_up_to_the_ships():
    folder = shared_data_or_skip('water', 'oasis_onboard')
    bgr = cv2.imread(str(folder / 'images' / 'type1_007.jpg'), cv2.IMREAD_COLOR)
    height, width = bgr.shape[:2]
    top = water_top_rows(read_mask(str(folder / 'masks' / 'type1_007.png'), width, height), 3)
    grey = grey_for_vision(bgr, 'bgr8')
    horizon = HorizonDetector().detect(grey)
    cols = top >= 0

    def rmse(params):
        rows = WaterModel(params).segment(bgr, encoding='bgr8', psi=grey,
                                          horizon=horizon).edge_rows
        return float(np.sqrt(np.mean((rows[cols] - top[cols]) ** 2))) / height

    # Measured: 3.3 % of the height with the defaults; with the line kept (the old
    # behaviour) the edge followed a line near the bottom of the frame, 16 %.
    assert rmse(WaterParams.improved()) < 0.06
    assert rmse(WaterParams.improved(line_inside_water_cells=0.0)) > 0.10
