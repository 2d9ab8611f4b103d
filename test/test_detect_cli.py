"""``watercraft detect`` and ``watercraft eval`` end to end (in process, no ROS graph)."""

import json
import os

import cv2
import numpy as np
import pytest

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
    pytest.importorskip('watercraft_vision.evaluation.boxes')
    labels = [{'image': 'images/a.png', 'width': 100, 'height': 80,
               'boxes': [{'class': 'watercraft', 'bbox': [10.0, 20.0, 8.0, 6.0]}]}]
    (tmp_path / 'labels.jsonl').write_text(json.dumps(labels[0]) + '\n')
    pred = {'image': 'images/a.png', 'width': 100, 'height': 80, 'horizon': [],
            'water_edge': [], 'obstacles': [{'bbox': [10, 20, 8, 6], 'bearing_rad': 0.0,
                                             'range_m': None}]}
    (tmp_path / 'p.jsonl').write_text(json.dumps(pred) + '\n')
    assert main(['eval', str(tmp_path), str(tmp_path / 'p.jsonl')]) == 0
    assert capsys.readouterr().out.strip()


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
