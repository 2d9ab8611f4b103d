"""The obstacle step on ../shared/data: regression guards for the figures of the issue note.

Skipped with a message where ../shared/data is absent.  Images are reduced to 1280 px wide
(the improved variant's working width) to keep the suite fast.
"""

import json

from conftest import shared_data_or_skip
import cv2
import numpy as np
import pytest

from watercraft_vision.core.horizon import detect_horizon
from watercraft_vision.core.horizon import horizon_from_points
from watercraft_vision.core.obstacles import ObstacleDetector
from watercraft_vision.evaluation.baselines import plain_otsu_obstacles
from watercraft_vision.evaluation.boxes import evaluate_image

pytestmark = pytest.mark.slow


def _rows(folder):
    with open(folder / 'labels.jsonl', encoding='utf-8') as handle:
        return [json.loads(line) for line in handle if line.strip()]


def test_infrared_sea_without_obstacles_gives_no_alarm():
    folder = shared_data_or_skip('horizon', 'infml_hdd_ir')
    rows = _rows(folder)[:40]
    det = ObstacleDetector(persistence_k=2, persistence_n=3)
    faithful = ObstacleDetector('faithful')
    alarms = faithful_alarms = 0
    for row in rows:
        grey = cv2.imread(str(folder / row['image']), cv2.IMREAD_GRAYSCALE)
        h, w = grey.shape
        horizon = horizon_from_points(row['horizon'], w, h)
        alarms += bool(det.detect(grey, horizon).obstacles)
        faithful_alarms += bool(faithful.detect(grey, horizon).obstacles)
    # Measured over all 233 frames (python -m watercraft_vision.obstacle_study): 2 frames
    # (improved, 2 of 3 frames; 9 single frames), the faithful variant 3.
    assert alarms <= 1
    assert alarms <= faithful_alarms


def test_shore_livecams_improved_against_faithful_and_plain_otsu():
    folder = shared_data_or_skip('obstacles', 'shore_livecams')
    rows = _rows(folder)[::6]
    dets = {'improved': ObstacleDetector(), 'faithful': ObstacleDetector('faithful')}
    totals = {name: dict(found=0, fp=0) for name in ('improved', 'faithful', 'plain')}
    for row in rows:
        bgr = cv2.imread(str(folder / row['image']))
        grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        f = min(1.0, 1280.0 / grey.shape[1])
        small = cv2.resize(grey, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
        horizon = detect_horizon(small)
        results = {name: det.detect(small, horizon) for name, det in dets.items()}
        results['plain'] = plain_otsu_obstacles(small, horizon)
        for name, result in results.items():
            boxes = [[v / f for v in o.bbox] for o in result.obstacles]
            c = evaluate_image(boxes, row['boxes'])
            totals[name]['found'] += c['found']
            totals[name]['fp'] += c['false_positives']
    n = len(rows)
    imp, faithful, plain = totals['improved'], totals['faithful'], totals['plain']
    # Measured on all 62 images (obstacle_study): improved recall 0.04, precision 0.11,
    # 3.0 false positives per image; faithful finds nothing; plain Otsu 1444 per image.
    assert imp['found'] > faithful['found']
    assert imp['fp'] / n <= 10.0
    assert plain['fp'] / n >= 100.0 * max(imp['fp'] / n, 1.0)


def test_fast_sweep_matches_the_reference_on_real_water():
    from watercraft_vision.core import scalespace as ss
    folder = shared_data_or_skip('horizon', 'infml_hdd_ir')
    for row in _rows(folder)[::60]:
        grey = cv2.imread(str(folder / row['image']), cv2.IMREAD_GRAYSCALE)
        h, w = grey.shape
        horizon = horizon_from_points(row['horizon'], w, h)
        below = np.arange(h)[:, None] > horizon.row_at(np.arange(w))[None, :] + 3
        grad = ss.sobel_magnitude(grey)
        grad[~below] = 0
        ref = ss.reference_sweep(grad, below)
        fast = ss.fast_sweep(grad, below)
        assert fast.rose == ref.rose
        if ref.rose:
            assert fast.scale == pytest.approx(ref.scale)
            assert abs(fast.threshold - ref.threshold) <= ref.bin_width + 1e-9
