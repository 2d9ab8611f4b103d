"""Parameter dataclasses refuse values of the wrong type, naming the field."""

import numpy as np
import pytest

from watercraft_vision.core.horizon import HorizonParams
from watercraft_vision.core.obstacles import ObstacleParams
from watercraft_vision.core.water import WaterParams


@pytest.mark.parametrize('make, field, value', [
    # the string 'false' is truthy: taken as it came it would switch the option on
    (WaterParams.improved, 'line_start', 'false'),
    (WaterParams.improved, 'grid_cols', True),
    (WaterParams.improved, 'grid_cols', 48.0),
    (ObstacleParams.improved, 'tile_px', 32.5),
    (ObstacleParams.improved, 'max_width', '1280'),
    (ObstacleParams.improved, 'glint_max_share', 'none'),
    (ObstacleParams.improved, 'scales', 4.0),
    (HorizonParams.improved, 'two_phase', 1),
    (HorizonParams.improved, 'blur_sigma', None),
])
def test_a_wrong_type_is_refused_with_the_field_named(make, field, value):
    with pytest.raises(TypeError, match=field):
        make(**{field: value})


def test_numbers_of_the_right_kind_are_accepted():
    # an integer for a float (a params file's 1 for 1.0), numpy scalars, None where allowed
    water = WaterParams.improved(warm_blend=1, grid_cols=np.int64(48), line_start=np.bool_(0))
    assert water.warm_blend == 1 and water.grid_cols == 48 and not water.line_start
    assert ObstacleParams.improved(max_width=None, scales=[1.0, 2.0]).max_width is None
    assert HorizonParams.improved(blur_sigma=np.float32(1.5)).blur_sigma == 1.5


def test_the_presets_themselves_pass():
    for make in (WaterParams.improved, WaterParams.faithful, ObstacleParams.improved,
                 ObstacleParams.faithful, HorizonParams.improved, HorizonParams.faithful):
        make()
