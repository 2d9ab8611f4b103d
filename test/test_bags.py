"""The committed sample bags: readable by rosbags and the mcap library, as the sidecars say."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
BAGS_DIR = REPO / 'bags'
NAMES = ('calm_clear', 'rough_clear', 'calm_obstacles', 'rough_obstacles', 'turn_crossing')
CLEAR = ('calm_clear', 'rough_clear')


def _make_bags_module():
    spec = importlib.util.spec_from_file_location('make_bags', REPO / 'tools' / 'make_bags.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _sidecar(name):
    with open(BAGS_DIR / f'{name}.truth.json') as f:
        return json.load(f)


def test_the_recipes_are_the_committed_bags():
    assert tuple(_make_bags_module().BAGS) == NAMES
    for name in NAMES:
        assert (BAGS_DIR / name / 'metadata.yaml').is_file()
        assert (BAGS_DIR / name / f'{name}.mcap').is_file()


def test_total_size_is_a_few_megabytes():
    total = sum(p.stat().st_size for p in BAGS_DIR.rglob('*') if p.is_file())
    assert total < 10e6, f'bags/ holds {total / 1e6:.1f} MB'


@pytest.mark.parametrize('name', NAMES)
def test_metadata_is_rosbag2_version_9_mcap_with_offered_qos(name):
    import yaml

    with open(BAGS_DIR / name / 'metadata.yaml') as f:
        meta = yaml.safe_load(f)['rosbag2_bagfile_information']
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    assert meta['relative_file_paths'] == [f'{name}.mcap']
    sidecar = _sidecar(name)
    listed = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    assert set(listed) == set(sidecar['topics'])
    for topic, entry in listed.items():
        md = entry['topic_metadata']
        assert md['type'] == sidecar['topics'][topic]['type']
        assert entry['message_count'] == sidecar['topics'][topic]['count']
        assert md['serialization_format'] == 'cdr'
        assert md['type_description_hash'].startswith('RIHS01_')
        assert len(md['offered_qos_profiles']) == 1
    image_qos = listed['/watercraft/camera/image_raw']['topic_metadata']
    assert image_qos['offered_qos_profiles'][0]['reliability'] == 'reliable'
    info_qos = listed['/watercraft/camera/camera_info']['topic_metadata']
    assert info_qos['offered_qos_profiles'][0]['durability'] == 'transient_local'


@pytest.mark.parametrize('name', NAMES)
def test_mcap_library_reads_topics_types_and_counts(name):
    from mcap.reader import make_reader

    sidecar = _sidecar(name)
    counts = {}
    with open(BAGS_DIR / name / f'{name}.mcap', 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        assert header.profile == 'ros2'
        last = -1
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            assert schema.name == sidecar['topics'][channel.topic]['type']
            assert message.log_time >= last
            last = message.log_time
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts == {t: v['count'] for t, v in sidecar['topics'].items()}


@pytest.mark.parametrize('name', NAMES)
def test_rosbags_reads_messages_that_match_the_sidecar(name):
    from rosbags.rosbag2 import Reader

    from watercraft_msgs_py.bag import read_messages
    from watercraft_msgs_py.image import image_to_array

    sidecar = _sidecar(name)
    with Reader(BAGS_DIR / name) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {
            t: v['type'] for t, v in sidecar['topics'].items()}
    frames = {f['stamp_ns']: f for f in sidecar['frames']}
    headings = {c['stamp_ns']: c['heading_deg'] for c in sidecar['compass']}
    seen_images, seen_headings = [], 0
    for topic, msgtype, ns, msg in read_messages(BAGS_DIR / name):
        if topic.endswith('camera/image_raw'):
            stamp = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
            assert stamp == ns and ns in frames
            pixels = image_to_array(msg)
            assert msg.encoding == 'rgb8' and pixels.shape == (sidecar['height'],
                                                               sidecar['width'], 3)
            assert pixels.std() > 10            # a picture, not a blank
            seen_images.append(ns)
        elif topic.endswith('camera/camera_info'):
            assert list(msg.k) == pytest.approx(sidecar['camera']['K'])
            assert (msg.width, msg.height) == (sidecar['width'], sidecar['height'])
        elif topic.endswith('compass/heading_deg'):
            assert msg.data == pytest.approx(headings[ns])
            seen_headings += 1
    assert seen_images == sorted(frames)
    assert seen_headings == len(headings)


@pytest.mark.parametrize('name', NAMES)
def test_sidecar_truth_is_consistent(name):
    sidecar = _sidecar(name)
    w, h = sidecar['width'], sidecar['height']
    for frame in sidecar['frames']:
        xs = [p[0] for p in frame['horizon']]
        assert xs[0] == 0 and xs[-1] == w - 1
        assert all(0 < p[1] < h for p in frame['horizon'])
        if name in CLEAR:
            assert frame['obstacles'] == []
        else:
            assert frame['obstacles']
        for ob in frame['obstacles']:
            x, y, bw, bh = ob['bbox']
            assert 0 <= x and x + bw <= w and 0 <= y and y + bh <= h
            assert bw >= 10 and bh >= 8 and not ob['truncated']
    assert sidecar['has_obstacles'] == (name not in CLEAR)


def test_turn_bag_heading_turns_and_obstacle_crosses():
    sidecar = _sidecar('turn_crossing')
    headings = [c['heading_deg'] for c in sidecar['compass']]
    assert headings[-1] - headings[0] == pytest.approx(20.0, abs=0.01)
    assert np.all(np.diff(headings) >= -1e-9)
    bearings = [f['obstacles'][0]['bearing_rad'] for f in sidecar['frames']]
    assert bearings[0] < 0 < bearings[-1]
    yaw_rates = [c['angular_z'] for c in sidecar['cmd_vel']]
    assert min(yaw_rates) < -0.05     # turning to starboard is negative ENU yaw rate


@pytest.mark.slow
@pytest.mark.parametrize('name', ['calm_obstacles', 'turn_crossing'])
def test_regenerating_gives_identical_messages(name, tmp_path):
    from watercraft_msgs_py.bag import read_messages

    make_bags = _make_bags_module()
    make_bags.write_bag(name, tmp_path)
    committed = list(read_messages(BAGS_DIR / name, deserialize=False))
    fresh = list(read_messages(tmp_path / name, deserialize=False))
    assert len(fresh) == len(committed)
    for a, b in zip(committed, fresh):
        assert a[:3] == b[:3]
        assert a[3] == b[3], f'{a[0]} at {a[2]} differs'
    assert json.loads((tmp_path / f'{name}.truth.json').read_text()) == _sidecar(name)
    # padding is zeroed (make_bags.canonical_cdr), so even the files are the same
    for rel in (f'{name}/{name}.mcap', f'{name}/metadata.yaml', f'{name}.truth.json'):
        assert (tmp_path / rel).read_bytes() == (BAGS_DIR / rel).read_bytes(), rel
