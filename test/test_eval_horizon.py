"""Horizon and water-edge metrics on hand-made labels, and the real datasets when present."""

import json
import math

from conftest import shared_data_or_skip
import cv2
import numpy as np
import pytest

from watercraft_vision.evaluation import horizon as ev


def write_jsonl(path, rows):
    path.write_text(''.join(json.dumps(r) + '\n' for r in rows))
    return path


def test_horizon_metrics_by_hand(tmp_path):
    labels = [
        {'image': 'images/a.png', 'width': 200, 'height': 100,
         'horizon': [[0, 50], [199, 50]]},
        {'image': 'images/b.png', 'width': 200, 'height': 100,
         'horizon': [[0, 40], [199, 40]]},
        {'image': 'images/c.png', 'width': 200, 'height': 100,
         'horizon': [[0, 30], [199, 30]]},
    ]
    write_jsonl(tmp_path / 'labels.jsonl', labels)
    slope = math.tan(math.radians(2.0))
    preds = [
        # 0.5 px off (0.5 % of height), level: a success.
        {'image': str(tmp_path / 'images/a.png'), 'width': 200, 'height': 100,
         'horizon': [[0, 50.5], [199, 50.5]]},
        # right position at the centre column, but tilted 2 degrees: a failure.
        {'image': 'images/b.png', 'width': 200, 'height': 100,
         'horizon': [[0, 40 - slope * 99.5], [199, 40 + slope * 99.5]]},
        # c: no horizon found.
        {'image': 'images/c.png', 'width': 200, 'height': 100, 'horizon': []},
    ]
    write_jsonl(tmp_path / 'pred.jsonl', preds)
    report = ev.evaluate(str(tmp_path), str(tmp_path / 'pred.jsonl'))
    assert report['kind'] == 'horizon' and report['images'] == 3 and report['matched'] == 3
    assert report['detected'] == 2
    assert report['detection_rate'] == pytest.approx(2 / 3)
    assert report['success_rate'] == pytest.approx(1 / 3)
    per = report['per_image']
    assert per[0]['position_px'] == pytest.approx(0.5) and per[0]['success']
    assert per[1]['position_px'] == pytest.approx(0.0, abs=1e-9)
    assert per[1]['angle_deg'] == pytest.approx(2.0, abs=1e-9) and not per[1]['success']
    assert not per[2]['detected']
    assert report['position_pct']['median'] == pytest.approx(0.25)
    assert report['angle_deg']['mean'] == pytest.approx(1.0)
    text = ev.format_report(report)
    assert 'success rate' in text and '33.3 %' in text


def test_predictions_at_another_size_are_scaled(tmp_path):
    label = {'image': 'x.png', 'width': 400, 'height': 200, 'horizon': [[0, 100], [399, 100]]}
    pred = {'image': 'x.png', 'width': 200, 'height': 100, 'horizon': [[0, 51], [199, 51]]}
    pos, ang = ev.horizon_errors(label, pred)
    assert pos == pytest.approx(2.0) and ang == pytest.approx(0.0)


def test_water_top_rows_and_rmse(tmp_path):
    mask = np.zeros((100, 40), np.uint8)
    mask[60:, :20] = 1
    mask[70:, 20:30] = 1
    # columns 30..39: no water at all (left out)
    (tmp_path / 'masks').mkdir()
    cv2.imwrite(str(tmp_path / 'masks/m.png'), mask)
    top = ev.water_top_rows(mask)
    assert list(top[[0, 19, 20, 29, 30]]) == [60, 60, 70, 70, -1]
    labels = [{'image': 'images/m.png', 'mask': 'masks/m.png', 'width': 40, 'height': 100}]
    write_jsonl(tmp_path / 'labels.jsonl', labels)
    edge = [[x, 60.0] for x in range(0, 40, 8)] + [[39, 60.0]]
    write_jsonl(tmp_path / 'pred.jsonl', [{'image': 'images/m.png', 'width': 40,
                                           'height': 100, 'water_edge': edge}])
    report = ev.evaluate(str(tmp_path), str(tmp_path / 'pred.jsonl'))
    assert report['kind'] == 'water'
    expected = math.sqrt((20 * 0 + 10 * 100) / 30.0)
    assert report['rmse_px']['median'] == pytest.approx(expected)
    assert report['rmse_pct']['median'] == pytest.approx(expected)
    # No prediction at all: the edge counts as row 0.
    write_jsonl(tmp_path / 'none.jsonl', [])
    missing = ev.evaluate(str(tmp_path), str(tmp_path / 'none.jsonl'))
    assert missing['predicted'] == 0
    assert missing['rmse_px']['median'] == pytest.approx(
        math.sqrt((20 * 60 ** 2 + 10 * 70 ** 2) / 30.0))


def test_water_off_share_iou_contact_and_outline_figures(tmp_path):
    # A 100 x 40 frame: smooth bright sky over water on the left (columns 0..19, edge at
    # row 50), a textured shore on the right (columns 20..39, edge at row 70).
    rng = np.random.default_rng(0)
    image = np.full((100, 40), 200, np.uint8)
    image[:70, 20:] = rng.integers(0, 120, (70, 20))
    image[50:, :20] = 60
    image[70:, 20:] = 60
    mask = np.zeros((100, 40), np.uint8)
    mask[50:, :20] = 1
    mask[70:, 20:] = 1
    mask[30, 30:35] = 1          # a 1 px annotation outline above the shore
    (tmp_path / 'masks').mkdir()
    (tmp_path / 'images').mkdir()
    cv2.imwrite(str(tmp_path / 'masks/m.png'), mask)
    cv2.imwrite(str(tmp_path / 'images/m.png'), image)
    top = ev.water_top_rows(mask)
    sky = ev.sky_columns(image, top)
    assert sky[5:15].all() and not sky[25:35].any()
    assert ev.water_top_rows(mask, ev.OUTLINE_RUN_PX)[32] == 70
    labels = [{'image': 'images/m.png', 'mask': 'masks/m.png', 'width': 40, 'height': 100}]
    write_jsonl(tmp_path / 'labels.jsonl', labels)
    # Right at the sky line, 5 rows low along the shore.
    edge = [[x, 50.0 if x < 20 else 75.0] for x in range(40)]
    write_jsonl(tmp_path / 'pred.jsonl', [{'image': 'images/m.png', 'width': 40,
                                           'height': 100, 'water_edge': edge}])
    report = ev.evaluate(str(tmp_path), str(tmp_path / 'pred.jsonl'))
    row = report['per_image'][0]
    assert row['off_share'] == pytest.approx(0.5)          # the 20 shore columns
    # Contact columns: the shore's 20 and up to 4 of the sky's next to it (9-column window).
    n_contact = int((~sky).sum())
    assert 20 <= n_contact <= 24
    assert row['contact_rmse_pct'] == pytest.approx(
        math.sqrt((15 * 25 + 5 * 45 ** 2) / n_contact))
    assert row['outline_free_rmse_pct'] == pytest.approx(math.sqrt(20 * 25 / 40.0))
    claimed = 20 * 50 + 20 * 25
    assert row['iou'] == pytest.approx(claimed / (20 * 50 + 20 * 30 + 5))
    text = ev.format_report(report)
    assert 'obstacles or shore' in text and 'IoU' in text and '> 2 %' in text


def test_mask_resized_with_nearest_neighbour(tmp_path):
    mask = np.zeros((50, 20), np.uint8)
    mask[25:] = 1
    cv2.imwrite(str(tmp_path / 'm.png'), mask)
    big = ev.read_mask(str(tmp_path / 'm.png'), 40, 100)
    assert big.shape == (100, 40) and set(np.unique(big)) == {0, 1}


def test_bad_files(tmp_path):
    (tmp_path / 'labels.jsonl').write_text('{"image": "a.png", "width": 2}\nnot json\n')
    with pytest.raises(ValueError, match='labels.jsonl:2'):
        ev.read_jsonl(tmp_path / 'labels.jsonl')
    write_jsonl(tmp_path / 'boxes.jsonl', [{'image': 'a', 'boxes': []}])
    assert ev.dataset_kind(ev.read_jsonl(tmp_path / 'boxes.jsonl')) == 'boxes'


@pytest.mark.slow
def test_real_infrared_horizon():
    """horizon/infml_hdd_ir as a sequence (the detector's temporal prior on), all frames."""
    folder = shared_data_or_skip('horizon', 'infml_hdd_ir')
    from watercraft_vision.core.horizon import HorizonDetector
    from watercraft_vision.core.psi import grey_for_vision
    from watercraft_vision.tools.detect import read_image

    labels = sorted(ev.read_jsonl(folder / 'labels.jsonl'), key=lambda label: label['image'])
    detector = HorizonDetector()
    preds = []
    for label in labels:
        image, encoding = read_image(str(folder / label['image']))
        r = detector.detect(grey_for_vision(image, encoding))
        preds.append({'image': label['image'], 'width': r.width, 'height': r.height,
                      'horizon': r.points.tolist() if r.found else []})
    report = ev.evaluate_horizon(labels, preds)
    print(f'\ninfml_hdd_ir: success {100 * report["success_rate"]:.1f} %, median position '
          f'{report["position_pct"]["median"]:.2f} %, median angle '
          f'{report["angle_deg"]["median"]:.2f} deg')
    # Measured when written: 97.4 % success, medians 0.23 % of height and 0.24 deg; the
    # targets are 95 %, 0.5 % and 0.3 deg.
    assert report['detection_rate'] == 1.0
    assert report['success_rate'] >= 0.95
    assert report['position_pct']['median'] <= 0.5
    assert report['angle_deg']['median'] <= 0.3


def test_evaluate_one_half_of_the_dataset(tmp_path):
    labels = [{'image': f'images/{i}.png', 'width': 100, 'height': 100,
               'horizon': [[0, 50.0], [99, 50.0]]} for i in range(4)]
    write_jsonl(tmp_path / 'labels.jsonl', labels)
    (tmp_path / 'halves.json').write_text(
        '{"rule": "test", "a": ["images/0.png", "images/1.png"], "b": ["images/2.png"]}')
    preds = [{'image': f'images/{i}.png', 'width': 100, 'height': 100,
              'horizon': [[0, 50.0 + 5 * (i >= 2)], [99, 50.0 + 5 * (i >= 2)]]}
             for i in range(4)]
    write_jsonl(tmp_path / 'pred.jsonl', preds)
    a = ev.evaluate(str(tmp_path), str(tmp_path / 'pred.jsonl'), half='a')
    b = ev.evaluate(str(tmp_path), str(tmp_path / 'pred.jsonl'), half='b')
    assert (a['images'], a['success_rate']) == (2, 1.0)
    assert (b['images'], b['success_rate']) == (1, 0.0)
    assert 'half b' in b['dataset']
    with pytest.raises(ValueError, match='no half'):
        ev.evaluate(str(tmp_path), str(tmp_path / 'pred.jsonl'), half='c')
