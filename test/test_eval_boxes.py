"""Box evaluation of `watercraft eval`: matching rules, neutral classes, totals, files."""

import json

import numpy as np
import pytest

from watercraft_vision.evaluation import boxes as eb


def test_iou_matrix_values():
    iou = eb.iou_matrix([[0, 0, 10, 10], [100, 100, 5, 5]], [[5, 0, 10, 10]])
    assert iou[0, 0] == pytest.approx(50 / 150)
    assert iou[1, 0] == 0.0


def test_match_by_iou_threshold():
    truth = [[0, 0, 100, 10]]
    # Boxes whose centres are outside the grown labelled box: only IoU can match them.
    pred_low = [[-85, 0, 100, 10]]     # overlap 15 wide: 150 / 1850 = 0.081
    assert eb.iou_matrix(pred_low, truth)[0, 0] < 0.15
    pred_ok = [[-73, 0, 100, 10]]      # overlap 27: 270 / 1730 = 0.156
    assert eb.match_matrix(pred_ok, truth)[0, 0]
    assert not eb.match_matrix([[-85, 0, 100, 10]], truth)[0, 0]


def test_match_by_centre_inside_grown_box():
    truth = [[100, 100, 16, 18]]
    # A big box (IoU tiny) whose centre is 4 px left of the labelled box: found.
    assert eb.match_matrix([[-4 + 100 - 200, 50, 400, 120]], truth)[0, 0]
    # 5 px left: not found.
    assert not eb.match_matrix([[-5 + 100 - 200 - 0.01, 50, 400, 120]], truth)[0, 0]


def test_evaluate_image_counts_neutral_and_false():
    labels = [{'class': 'watercraft', 'bbox': [10, 10, 20, 20]},
              {'class': 'watercraft', 'bbox': [100, 10, 20, 20]},
              {'class': 'person', 'bbox': [200, 10, 10, 20]},
              {'class': 'land_vehicle', 'bbox': [300, 10, 30, 15]}]
    preds = [[12, 12, 18, 18],       # on watercraft 1
             [11, 11, 19, 19],       # a second one on the same boat: still true
             [201, 11, 8, 18],       # on a person: neutral
             [305, 12, 20, 10],      # on a vehicle: neutral
             [500, 500, 10, 10]]     # on nothing: false
    c = eb.evaluate_image(preds, labels)
    assert {k: c[k] for k in ('targets', 'found', 'predictions', 'true_predictions', 'neutral',
                              'false_positives')} == {
        'targets': 2, 'found': 1, 'predictions': 5, 'true_predictions': 2, 'neutral': 2,
        'false_positives': 1}
    assert c['false_boxes'] == [[500, 500, 10, 10]]
    assert c['found_by_size'] == {'under_16px': [0, 0], '16_to_64px': [1, 2],
                                  'over_64px': [0, 0]}


def test_prediction_on_watercraft_and_person_counts_as_true():
    labels = [{'class': 'watercraft', 'bbox': [0, 0, 40, 40]},
              {'class': 'person', 'bbox': [10, 10, 10, 10]}]
    c = eb.evaluate_image([[10, 10, 10, 10]], labels)
    assert c['true_predictions'] == 1 and c['neutral'] == 0 and c['found'] == 1


def write_jsonl(path, rows):
    path.write_text(''.join(json.dumps(r) + '\n' for r in rows))
    return path


def test_evaluate_boxes_totals_and_report(tmp_path):
    labels = write_jsonl(tmp_path / 'labels.jsonl', [
        {'image': 'images/a.jpeg', 'width': 100, 'height': 100,
         'boxes': [{'class': 'watercraft', 'bbox': [10, 10, 10, 10]},
                   {'class': 'watercraft', 'bbox': [50, 50, 10, 10]}]},
        {'image': 'images/b.jpeg', 'width': 100, 'height': 100,
         'boxes': [{'class': 'watercraft', 'bbox': [20, 20, 10, 10]}]},
        {'image': 'images/c.jpeg', 'width': 100, 'height': 100, 'boxes': []},
    ])
    preds = write_jsonl(tmp_path / 'pred.jsonl', [
        {'image': '/somewhere/data/images/a.jpeg', 'obstacles': [
            {'bbox': [11, 11, 8, 8], 'bearing_rad': 0.1, 'range_m': None},
            {'bbox': [80, 80, 5, 5], 'bearing_rad': 0.0, 'range_m': 3.0}]},
        {'image': 'b.jpeg', 'obstacles': []},
    ])
    r = eb.evaluate_boxes(tmp_path, preds)          # the dataset folder or its labels file
    assert eb.evaluate_boxes(labels, preds)['found'] == r['found']
    assert r['images'] == 3 and r['missing_predictions'] == 1
    assert r['targets'] == 3 and r['found'] == 1
    assert r['true_predictions'] == 1 and r['false_positives'] == 1
    assert r['recall'] == pytest.approx(1 / 3)
    assert r['precision'] == pytest.approx(0.5)
    assert r['f1'] == pytest.approx(2 * (1 / 3) * 0.5 / (1 / 3 + 0.5))
    assert r['fp_per_image'] == pytest.approx(1 / 3)
    text = eb.format_box_report(r)
    assert 'F1 0.400' in text and 'recall 0.333' in text


def test_no_predictions_gives_zero_scores(tmp_path):
    labels = write_jsonl(tmp_path / 'labels.jsonl', [
        {'image': 'images/a.jpeg', 'boxes': [{'class': 'watercraft', 'bbox': [0, 0, 5, 5]}]}])
    preds = write_jsonl(tmp_path / 'pred.jsonl', [{'image': 'images/a.jpeg', 'obstacles': []}])
    r = eb.evaluate_boxes(labels, preds)
    assert r['recall'] == 0.0 and r['precision'] == 0.0 and r['f1'] == 0.0


def test_bad_files_raise_box_eval_error(tmp_path):
    with pytest.raises(eb.BoxEvalError):
        eb.evaluate_boxes(tmp_path / 'missing.jsonl', tmp_path / 'p.jsonl')
    bad = tmp_path / 'bad.jsonl'
    bad.write_text('{"image": "a"}\nnot json\n')
    with pytest.raises(eb.BoxEvalError, match='line 2'):
        eb.evaluate_boxes(bad, bad)
    masks = write_jsonl(tmp_path / 'masks.jsonl', [{'image': 'images/a.png', 'mask': 'm.png'}])
    with pytest.raises(eb.BoxEvalError, match='not a box dataset'):
        eb.evaluate_boxes(masks, masks)


def test_match_matrix_empty_inputs():
    assert eb.match_matrix([], [[0, 0, 1, 1]]).shape == (0, 1)
    assert eb.match_matrix([[0, 0, 1, 1]], []).shape == (1, 0)
    assert eb.evaluate_image([], [])['false_positives'] == 0
    assert np.all(eb.iou_matrix([[0, 0, 0, 0]], [[0, 0, 0, 0]]) == 0)


def test_recall_by_size_and_false_positives_by_place(tmp_path):
    labels = write_jsonl(tmp_path / 'labels.jsonl', [
        {'image': 'images/a.jpeg', 'width': 400, 'height': 300,
         'boxes': [{'class': 'watercraft', 'bbox': [10, 100, 20, 10]},     # 10 px high
                   {'class': 'watercraft', 'bbox': [100, 100, 40, 30]},    # 30 px
                   {'class': 'watercraft', 'bbox': [200, 150, 90, 80]}]},  # 80 px
        {'image': 'images/b.jpeg', 'width': 400, 'height': 300,
         'boxes': [{'class': 'watercraft', 'bbox': [300, 100, 30, 12]}]},
    ])
    horizon = [[0, 100], [399, 100]]
    edge = [[0, 100], [199, 100], [200, 200], [399, 200]]   # right half: a shore to row 200
    preds = write_jsonl(tmp_path / 'pred.jsonl', [
        {'image': 'images/a.jpeg', 'horizon': horizon, 'water_edge': edge, 'obstacles': [
            {'bbox': [102, 102, 36, 26]},     # on the 30 px boat
            {'bbox': [50, 20, 10, 10]},       # foot at 30, above the horizon: sky
            {'bbox': [330, 140, 20, 20]},     # foot at 160, above the shore's edge: shore
            {'bbox': [20, 250, 20, 20]}]},    # foot at 270, on the water
        {'image': 'images/b.jpeg', 'obstacles': [{'bbox': [10, 10, 5, 5]}]},
    ])
    r = eb.evaluate_boxes(labels, preds)
    assert r['recall_by_size']['under_16px'] == {'found': 0, 'labelled': 2, 'recall': 0.0}
    assert r['recall_by_size']['16_to_64px'] == {'found': 1, 'labelled': 1, 'recall': 1.0}
    assert r['recall_by_size']['over_64px']['labelled'] == 1
    assert r['false_by_place'] == {'sky': 1, 'shore': 1, 'water': 1, 'unknown': 1}
    text = eb.format_box_report(r)
    assert '16_to_64px 1.000 (1/1)' in text and 'shore 1' in text
    half = eb.evaluate_boxes(labels, preds, images=['images/b.jpeg'])
    assert half['images'] == 1 and half['targets'] == 1 and half['false_positives'] == 1
