"""The replay summary, on a hand-made replay bag: frames by stamp, latencies, problems."""

import math

from geometry_msgs.msg import Point32
from geometry_msgs.msg import PolygonStamped
from sensor_msgs.msg import Image

from watercraft_msgs_py.bag import BagWriter
from watercraft_vision.tools.replay_summary import compare_with_truth
from watercraft_vision.tools.replay_summary import summarise

NS = '/watercraft'


def _image(stamp_s):
    msg = Image()
    msg.header.stamp.sec = stamp_s
    return msg


def test_frames_count_by_stamp_and_latency_is_per_stage(tmp_path):
    bag = tmp_path / 'replay'
    with BagWriter(bag) as writer:
        writer.add_topic(f'{NS}/camera/image_raw', 'sensor_msgs/msg/Image')
        writer.add_topic(f'{NS}/vision/psi', 'sensor_msgs/msg/Image')
        # frame 2 was re-sent by the pacer: two messages, one frame
        for i, stamp in enumerate([1, 2, 2, 3]):
            writer.write(f'{NS}/camera/image_raw', stamp * 10**9 + i, _image(stamp))
        for stamp in [1, 2, 3]:
            writer.write(f'{NS}/vision/psi', stamp * 10**9 + 4_000_000, _image(stamp))
    summary = summarise(bag, NS)
    assert summary['frames_in'] == 3
    psi = next(s for s in summary['stages'] if s['topic'] == 'vision/psi')
    assert psi['frames_out'] == 3
    # from the first copy of each frame (4 ms less the few ns of the write offsets)
    assert math.isclose(psi['latency_ms_median'], 4.0, abs_tol=1e-5)
    # the stages that never answered are reported, psi is not
    assert any(p.startswith('horizon_node: 0 of 3') for p in summary['problems'])
    assert not any(p.startswith('psi_node') for p in summary['problems'])


def test_horizon_compared_with_the_truth_at_the_centre_column():
    polygon = PolygonStamped()
    polygon.polygon.points = [Point32(x=0.0, y=100.0), Point32(x=639.0, y=110.0)]
    truth = {'height': 480, 'width': 640, 'frames': [{
        'stamp_ns': 5, 'index': 0, 'horizon_row_center': 105.0 + 4.8,
        'horizon_angle_rad': math.atan(10.0 / 639.0), 'obstacles': []}]}
    figures = compare_with_truth(truth, {5: polygon}, {}, {})
    assert figures['horizon_found'] == 1
    assert math.isclose(figures['horizon_row_error_pct_max'], 1.0)   # 4.8 px of 480
    assert figures['horizon_angle_error_deg_max'] < 1e-9
    assert figures['false_obstacles'] == 0 and figures['obstacles_missed'] == 0


def test_water_edge_compared_with_the_truth_and_reported_missing():
    edge = PolygonStamped()
    edge.polygon.points = [Point32(x=float(x), y=104.8) for x in range(0, 640, 8)] + \
        [Point32(x=639.0, y=104.8)]
    truth = {'height': 480, 'width': 640, 'frames': [{
        'stamp_ns': 5, 'index': 0, 'horizon_row_center': 100.0, 'horizon_angle_rad': 0.0,
        'obstacles': [], 'water_edge': [[0, 100.0], [320, 100.0], [639, 100.0]]}]}
    figures = compare_with_truth(truth, {}, {}, {}, {5: edge})
    assert figures['water_edge_found'] == 1
    assert math.isclose(figures['water_edge_rmse_pct_median'], 1.0)   # 4.8 px of 480
    assert compare_with_truth(truth, {}, {}, {})['water_edge_found'] == 0


def test_water_stages_are_in_the_summary(tmp_path):
    bag = tmp_path / 'replay'
    with BagWriter(bag) as writer:
        writer.add_topic(f'{NS}/camera/image_raw', 'sensor_msgs/msg/Image')
        writer.add_topic(f'{NS}/vision/water_mask', 'sensor_msgs/msg/Image')
        for stamp in [1, 2]:
            writer.write(f'{NS}/camera/image_raw', stamp * 10**9, _image(stamp))
        writer.write(f'{NS}/vision/water_mask', 1 * 10**9 + 3_000_000, _image(1))
    summary = summarise(bag, NS)
    mask = next(s for s in summary['stages'] if s['topic'] == 'vision/water_mask')
    assert mask['frames_out'] == 1 and math.isclose(mask['latency_ms_median'], 3.0)
    assert any(p.startswith('water_node: 1 of 2 frames on vision/water_mask')
               for p in summary['problems'])
    assert any(p.startswith('water_node: 0 of 2 frames on vision/water_edge')
               for p in summary['problems'])
