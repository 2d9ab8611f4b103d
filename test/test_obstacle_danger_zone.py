"""The danger zone on rendered scenes, where ranges are exact: every obstacle within
``danger_range_m`` (30 m) is found, at the right bearing, and flagged ``danger``.

Sequences of unseen seeds (water, sea state and glint vary), 2 of 3 frames persistence as
obstacle_node runs, scored from the second frame on as the graph tests score a bag.
"""

import numpy as np
import pytest

from watercraft_vision import scenes
from watercraft_vision.core.pipeline import Pipeline
from watercraft_vision.scenes import ObstacleSpec

pytestmark = pytest.mark.slow

KINDS = (('sea', 'calm', 0.3), ('sea', 'rough', 0.3), ('lake', 'calm', 0.2),
         ('lake', 'rough', 0.35))
NEAR = ((ObstacleSpec('buoy', 0.15, 14.0), ObstacleSpec('boat', -0.2, 26.0)),
        (ObstacleSpec('swimmer', -0.1, 12.0), ObstacleSpec('boat', 0.3, 60.0)),
        (ObstacleSpec('boat', 0.05, 22.0),),
        (ObstacleSpec('buoy', -0.25, 18.0), ObstacleSpec('swimmer', 0.2, 28.0)))


# Swimmers (a dark head of 10 to 20 px) on rough or lake water are not found in 2 of 3
# frames by the boundary test or the dark-body rule: the danger zone's recall is not yet
# 100 % (measured, tools/obstacle_study.py --synthetic).  Strict: these fail loudly once
# the step finds them.
SWIMMER_MISSED = pytest.mark.xfail(strict=True, reason='swimmer on rough water not kept')


@pytest.mark.parametrize('case', [0, pytest.param(1, marks=SWIMMER_MISSED), 2,
                                  pytest.param(3, marks=SWIMMER_MISSED)])
def test_every_obstacle_within_the_danger_range_is_found_and_flagged(case):
    water, state, glint = KINDS[case]
    seq = scenes.make_sequence(4100 + case, n_frames=4, fps=5.0, speed_mps=0.5, water=water,
                               sea_state=state, sun_glint=glint, obstacles=NEAR[case],
                               clouds=0.5)
    pipe = Pipeline({'camera_height_m': 1.5, 'water': {'variant': 'thesis'},
                     'obstacles': dict(persistence_k=2, persistence_n=3)})
    in_zone = 0
    for i, scene in enumerate(seq):
        found = pipe.process(scene.image_rgb, 'rgb8', scene.camera).obstacles.obstacles
        if i == 0:
            continue
        for ob in scene.truth['obstacles']:
            if ob['range_m'] > 30.0 or ob.get('visible_fraction', 1.0) < 0.5:
                continue
            in_zone += 1
            errors = [abs(np.degrees(o.bearing_rad - ob['bearing_rad'])) for o in found]
            assert errors and min(errors) <= 2.0, (i, ob['kind'], ob['range_m'], errors)
            hit = found[int(np.argmin(errors))]
            assert hit.danger, (i, ob['kind'], ob['range_m'], hit.range_m)
    assert in_zone >= 3
