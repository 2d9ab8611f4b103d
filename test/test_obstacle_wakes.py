"""A boat merged with its wake is cut to its hull; a long ship and a compact boat are not."""

import json

from conftest import shared_data_or_skip
import cv2
import numpy as np
import pytest

from watercraft_vision.core.horizon import horizon_from_points
from watercraft_vision.core.obstacles import ObstacleDetector
from watercraft_vision.core.obstacles.wakes import hull_of_wake
from watercraft_vision.core.pipeline import Pipeline
from watercraft_vision.evaluation.boxes import evaluate_image


def _box_of(mask):
    rows, cols = np.nonzero(mask)
    return (int(cols.min()), int(rows.min()), int(np.ptp(cols)) + 1, int(np.ptp(rows)) + 1,
            int(mask.sum()))


def _outline(mask, y0, y1, x0, x1):
    mask[y0, x0:x1] = mask[y1 - 1, x0:x1] = True
    mask[y0:y1, x0] = mask[y0:y1, x1 - 1] = True


def test_a_boat_at_the_head_of_its_trail_is_cut_to_its_hull():
    mask = np.zeros((120, 400), bool)
    _outline(mask, 80, 84, 20, 330)          # the trail: 4 rows of foam, 310 columns
    _outline(mask, 62, 86, 330, 370)         # the hull: 24 rows, 40 columns
    x, y, w, h, _ = hull_of_wake(_box_of(mask), mask)
    assert (x, y, w, h) == (330, 62, 40, 24)


def test_a_long_low_ship_and_a_compact_boat_are_left_whole():
    ship = np.zeros((120, 400), bool)
    _outline(ship, 70, 86, 20, 330)          # hull along the whole length
    _outline(ship, 60, 72, 150, 260)         # superstructure over a third of it
    box = _box_of(ship)
    assert hull_of_wake(box, ship) == box    # tall along more than half its width
    boat = np.zeros((120, 400), bool)
    _outline(boat, 60, 86, 100, 180)         # 80 x 26: not wide enough to be a trail
    box = _box_of(boat)
    assert hull_of_wake(box, boat) == box


def _speedboat_scene(seed=4):
    rng = np.random.default_rng(seed)
    grey = np.clip(rng.normal(90, 4, (480, 640)), 0, 255)
    grey[:200] = 170                                      # sky
    grey[302:306, 60:470] = 235                           # the wake's foam
    grey[280:306, 470:530] = 225                          # the white hull
    grey[284:292, 490:515] = 60                           # the cabin's windows
    return cv2.GaussianBlur(grey.astype(np.uint8), (0, 0), 1.0)


def test_the_detector_reports_the_speedboat_not_the_middle_of_its_wake():
    grey = _speedboat_scene()
    horizon = horizon_from_points([(0, 200), (639, 200)], 640, 480)

    def on_hull(detector):
        centres = [(o.bbox[0] + o.bbox[2] / 2, o.bbox[1] + o.bbox[3] / 2)
                   for o in detector.detect(grey, horizon).obstacles]
        return [470 <= x <= 530 and 276 <= y <= 310 for x, y in centres]

    assert any(on_hull(ObstacleDetector()))
    assert not any(on_hull(ObstacleDetector(wake_min_aspect=0.0)))


@pytest.mark.slow
def test_the_speedboat_of_the_sea_set_is_found_apart_from_its_wake():
    # udlm_sea u19 (a development frame): a speedboat with a trail of foam 400 px long.
    folder = shared_data_or_skip('obstacles', 'udlm_sea')
    labels = [json.loads(line) for line in open(folder / 'labels.jsonl', encoding='utf-8')]
    row = next(r for r in labels if r['image'].endswith('/u19.jpg'))
    bgr = cv2.imread(str(folder / row['image']))
    found = {}
    for aspect in (4.0, 0.0):
        pipe = Pipeline({'obstacles': {'wake_min_aspect': aspect}})
        boxes = [list(o.bbox) for o in pipe.process(bgr, 'bgr8').obstacles.obstacles]
        found[aspect] = evaluate_image(boxes, row['boxes'])['found']
    assert found == {4.0: 1, 0.0: 0}
