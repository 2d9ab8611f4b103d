"""``watercraft detect`` and ``watercraft eval`` end to end (in process, no ROS graph)."""

import json
import math
import os

import cv2
import numpy as np
import pytest

from watercraft_vision.scenes import make_scene
from watercraft_vision.scenes import ObstacleSpec
from watercraft_vision.tools.cli import main

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def write_frames(folder, rows=(90, 100, 110), width=160, height=120):
    folder.mkdir(parents=True, exist_ok=True)
    names = []
    for i, row in enumerate(rows):
        bgr = np.zeros((height, width, 3), np.uint8)
        bgr[:row] = (230, 170, 120)
        bgr[row:] = (90, 60, 30)
        bgr += np.random.default_rng(i).integers(0, 3, bgr.shape, dtype=np.uint8)
        name = f'frame_{i:02d}.png'
        cv2.imwrite(str(folder / name), bgr)
        names.append(name)
    (folder / 'notes.txt').write_text('not an image')
    return names


def read_lines(path):
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def test_detect_folder_and_file(tmp_path, capsys):
    names = write_frames(tmp_path / 'images')
    out = tmp_path / 'pred.jsonl'
    overlay = tmp_path / 'overlay'
    status = main(['detect', str(tmp_path / 'images'), str(tmp_path / 'images' / names[0]),
                   '--out', str(out), '--overlay', str(overlay), '--no-obstacles'])
    assert status == 0
    records = read_lines(out)
    assert len(records) == 4                       # the folder's 3 images, then the file
    assert [os.path.basename(r['image']) for r in records] == names + [names[0]]
    for record, row in zip(records, (90, 100, 110, 90)):
        assert set(record) >= {'image', 'width', 'height', 'horizon', 'water_edge', 'ms'}
        assert (record['width'], record['height']) == (160, 120)
        mid = np.interp(80, *np.asarray(record['horizon']).T)
        assert abs(mid - row) < 1.0
        assert {'psi', 'horizon'} <= set(record['ms'])
    pictures = sorted(os.listdir(overlay))
    assert pictures == sorted(n for n in names)
    assert cv2.imread(str(overlay / pictures[0])).shape == (120, 160, 3)


def test_detect_then_eval(tmp_path, capsys):
    names = write_frames(tmp_path / 'images')
    labels = [{'image': f'images/{n}', 'width': 160, 'height': 120,
               'horizon': [[0, row], [159, row]]} for n, row in zip(names, (90, 100, 110))]
    (tmp_path / 'labels.jsonl').write_text(''.join(json.dumps(x) + '\n' for x in labels))
    out = tmp_path / 'pred.jsonl'
    assert main(['detect', str(tmp_path / 'images'), '--out', str(out), '--no-obstacles',
                 '--quiet']) == 0
    capsys.readouterr()
    assert main(['eval', str(tmp_path), str(out), '--json', str(tmp_path / 'r.json')]) == 0
    text = capsys.readouterr().out
    assert 'success rate' in text and '100.0 %' in text
    report = json.loads((tmp_path / 'r.json').read_text())
    assert report['success_rate'] == 1.0 and report['detected'] == 3


def test_eval_dispatches_box_datasets(tmp_path, capsys):
    labels = [{'image': 'images/a.png', 'width': 100, 'height': 80,
               'boxes': [{'class': 'watercraft', 'bbox': [10.0, 20.0, 8.0, 6.0]}]}]
    (tmp_path / 'labels.jsonl').write_text(json.dumps(labels[0]) + '\n')
    pred = {'image': 'images/a.png', 'width': 100, 'height': 80, 'horizon': [],
            'water_edge': [], 'obstacles': [{'bbox': [10, 20, 8, 6], 'bearing_rad': 0.0,
                                             'range_m': None},
                                            {'bbox': [60, 50, 5, 5], 'bearing_rad': -0.2,
                                             'range_m': None}]}
    (tmp_path / 'p.jsonl').write_text(json.dumps(pred) + '\n')
    report_path = tmp_path / 'boxes.json'
    assert main(['eval', str(tmp_path), str(tmp_path / 'p.jsonl'), '--json',
                 str(report_path)]) == 0
    text = capsys.readouterr().out
    assert 'watercraft: 1 labelled, 1 found' in text
    report = json.loads(report_path.read_text())
    assert (report['targets'], report['found'], report['false_positives']) == (1, 1, 1)
    assert report['recall'] == 1.0 and report['precision'] == 0.5


def boat_and_buoy_scene(tmp_path):
    """A rendered scene with a boat and a buoy, written as a PNG: (scene, path)."""
    scene = make_scene(2, 320, 240, k1=0.0, sun_glint=0.0, camera_height_m=1.5, obstacles=[
        ObstacleSpec('boat', math.radians(8.0), 35.0),
        ObstacleSpec('buoy', math.radians(-10.0), 20.0)])
    image = tmp_path / 'scene.png'
    cv2.imwrite(str(image), scene.image_rgb[:, :, ::-1])
    return scene, image


def test_detect_json_against_a_synthetic_scene(tmp_path):
    scene, image = boat_and_buoy_scene(tmp_path)
    out = tmp_path / 'pred.jsonl'
    assert main(['detect', str(image), '--out', str(out), '--camera-height-m', '1.5',
                 '--horizontal-fov-deg', '60', '--quiet']) == 0
    (record,) = read_lines(out)
    assert set(record) == {'image', 'width', 'height', 'horizon', 'water_edge', 'obstacles',
                           'scale', 'threshold', 'ms'}
    assert record['image'] == str(image) and (record['width'], record['height']) == (320, 240)
    assert set(record['ms']) == {'psi', 'horizon', 'water', 'obstacles'}
    truth = np.asarray(scene.truth['horizon'], float)
    horizon = np.asarray(record['horizon'], float)
    assert horizon[0, 0] == 0 and horizon[-1, 0] == 319
    assert np.abs(np.interp(truth[:, 0], *horizon.T) - truth[:, 1]).max() < 0.5
    assert [c for c, _ in record['water_edge']] == [c for c, _ in scene.truth['water_edge']]
    bearings = sorted(o['bearing_rad'] for o in record['obstacles'])
    expected = sorted(o['bearing_rad'] for o in scene.truth['obstacles'])
    assert np.allclose(bearings, expected, atol=math.radians(0.5))
    for ob in record['obstacles']:
        assert len(ob['bbox']) == 4 and all(isinstance(v, int) for v in ob['bbox'])
        assert 5.0 < ob['range_m'] < 50.0
    assert record['scale'] > 0 and record['threshold'] > 0


def test_detect_obstacles_in_the_water_models_mask(tmp_path):
    scene, image = boat_and_buoy_scene(tmp_path)
    out = tmp_path / 'pred.jsonl'
    assert main(['detect', str(image), '--out', str(out), '--camera-height-m', '1.5',
                 '--obstacles-in-water', '--quiet']) == 0
    (record,) = read_lines(out)
    bearings = sorted(o['bearing_rad'] for o in record['obstacles'])
    expected = sorted(o['bearing_rad'] for o in scene.truth['obstacles'])
    assert np.allclose(bearings, expected, atol=math.radians(0.5))


def test_detect_bag_camera_topic(tmp_path):
    bag = os.path.join(REPO, 'bags', 'calm_clear')
    if not os.path.isdir(bag):
        pytest.skip('bags/calm_clear is not in this checkout')
    truth = json.load(open(bag + '.truth.json'))
    out = tmp_path / 'bag.jsonl'
    assert main(['detect', bag, '--out', str(out), '--no-obstacles', '--quiet']) == 0
    records = read_lines(out)
    assert len(records) == len(truth['frames'])
    for record, frame in zip(records, truth['frames']):
        assert '#/watercraft/camera/image_raw@' in record['image']
        assert abs(np.interp(319.5, *np.asarray(record['horizon']).T)
                   - frame['horizon_row_center']) < 1.5


def test_user_errors(tmp_path, capsys):
    assert main(['detect', str(tmp_path / 'missing.png'), '--out', str(tmp_path / 'o')]) == 2
    assert 'no such file' in capsys.readouterr().err
    empty = tmp_path / 'empty'
    empty.mkdir()
    assert main(['detect', str(empty), '--out', str(tmp_path / 'o')]) == 2
    bad = tmp_path / 'bad.png'
    bad.write_bytes(b'not a png')
    assert main(['detect', str(bad), '--out', str(tmp_path / 'o')]) == 2
    assert 'cannot read' in capsys.readouterr().err
    assert main(['eval', str(tmp_path), str(tmp_path / 'nothing.jsonl')]) == 2


def test_detect_water_variants_and_eval_by_half(tmp_path, capsys):
    names = write_frames(tmp_path / 'images')
    labels, rows = [], (90, 100, 110)
    (tmp_path / 'masks').mkdir()
    for n, row in zip(names, rows):
        mask = np.zeros((120, 160), np.uint8)
        mask[row:] = 1
        cv2.imwrite(str(tmp_path / 'masks' / n), mask)
        labels.append({'image': f'images/{n}', 'mask': f'masks/{n}', 'width': 160,
                       'height': 120})
    (tmp_path / 'labels.jsonl').write_text(''.join(json.dumps(x) + '\n' for x in labels))
    (tmp_path / 'halves.json').write_text(json.dumps(
        {'rule': 'test', 'a': [f'images/{names[0]}'], 'b': [f'images/{n}' for n in names[1:]]}))
    edges = {}
    for variant in ('improved', 'faithful', 'thesis'):
        out = tmp_path / f'{variant}.jsonl'
        assert main(['detect', str(tmp_path / 'images'), '--out', str(out), '--no-obstacles',
                     '--quiet', '--water-variant', variant]) == 0
        records = read_lines(out)
        edges[variant] = [np.asarray(r['water_edge'], float) for r in records]
        assert ('water' in records[0]['ms']) == (variant != 'thesis')
    # The thesis chain is the horizon (no obstacles); the faithful model's edge moves in
    # whole grid cells (120 / 48 = 2.5 px).
    for edge, row in zip(edges['thesis'], rows):
        assert np.allclose(edge[:, 1], row, atol=1.0)
    cells = edges['faithful'][0][:, 1] / 2.5
    assert np.allclose(cells, np.round(cells))
    capsys.readouterr()
    assert main(['eval', str(tmp_path), str(tmp_path / 'improved.jsonl'), '--half', 'b',
                 '--json', str(tmp_path / 'r.json')]) == 0
    report = json.loads((tmp_path / 'r.json').read_text())
    assert report['images'] == 2 and 'half b' in report['dataset']
    assert report['rmse_pct']['median'] < 5.0
    assert 'IoU' in capsys.readouterr().out


def test_detect_skips_unreadable_images_and_ends_with_a_summary(tmp_path, capsys):
    names = write_frames(tmp_path / 'images')
    (tmp_path / 'images' / 'frame_01b.png').write_bytes(b'truncated')   # between two good
    out = tmp_path / 'pred.jsonl'
    assert main(['detect', str(tmp_path / 'images'), '--out', str(out), '--quiet']) == 0
    assert [os.path.basename(r['image']) for r in read_lines(out)] == names
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0] == (f'watercraft detect: skipping {tmp_path / "images" / "frame_01b.png"}: '
                      'cannot read as an image')
    assert err[-1].startswith(f'watercraft detect: 3 images -> {out} (1 skipped); '
                              'horizon found in 3; ')
    assert err[-1].endswith(' obstacles')


@pytest.mark.parametrize('kind', ['horizon', 'boxes'])
def test_eval_refuses_predictions_that_match_no_image(tmp_path, capsys, kind):
    label = {'image': 'images/a.png', 'width': 100, 'height': 80}
    label.update({'horizon': [[0, 40], [99, 40]]} if kind == 'horizon' else
                 {'boxes': [{'class': 'watercraft', 'bbox': [10.0, 20.0, 8.0, 6.0]}]})
    (tmp_path / 'labels.jsonl').write_text(json.dumps(label) + '\n')
    pred = {'image': 'elsewhere/b.png', 'width': 100, 'height': 80,
            'horizon': [[0, 40], [99, 40]], 'water_edge': [], 'obstacles': []}
    (tmp_path / 'p.jsonl').write_text(json.dumps(pred) + '\n')
    assert main(['eval', str(tmp_path), str(tmp_path / 'p.jsonl')]) == 2
    captured = capsys.readouterr()
    assert captured.out == ''
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and 'no prediction matches an image' in lines[0], lines
