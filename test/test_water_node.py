"""water_node in process: mask and edge with the frame's header, the horizon prior, bad frames."""

import numpy as np
import pytest

pytestmark = pytest.mark.graph


def lake(width=160, height=120):
    """Sky, a textured shore band down to row 60, water below."""
    rng = np.random.default_rng(0)
    rgb = np.zeros((height, width, 3), np.uint8)
    rgb[:35] = (170, 200, 235)
    rgb[35:60] = np.clip(rng.normal(0, 28, (25, width, 1)) + (60, 95, 45), 0, 255)
    rgb[60:] = (70, 95, 120)
    return rgb + rng.integers(0, 4, rgb.shape, dtype=np.uint8)


@pytest.fixture
def graph(ros_context, executor):
    from geometry_msgs.msg import PolygonStamped
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from watercraft_msgs_py import topics
    from watercraft_msgs_py.qos import IMAGE_QOS
    from watercraft_vision.nodes.water_node import WaterNode

    node = WaterNode(context=ros_context)
    probe = Node('probe', context=ros_context)
    got = {'mask': [], 'edge': []}
    probe.create_subscription(Image, topics.WATER_MASK, got['mask'].append, 10)
    probe.create_subscription(PolygonStamped, topics.WATER_EDGE, got['edge'].append, 10)
    pubs = {'image': probe.create_publisher(Image, topics.CAMERA_IMAGE, IMAGE_QOS),
            'horizon': probe.create_publisher(PolygonStamped, topics.HORIZON, 10)}
    for n in (node, probe):
        executor.add_node(n)
    return node, pubs, got


def publish_until(executor, pub, msg, predicate, timeout_s=10.0):
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        pub.publish(msg)
        executor.spin_once(timeout_sec=0.05)
        for _ in range(5):
            executor.spin_once(timeout_sec=0.0)
        if predicate():
            return True
    return False


def image_msg(array, encoding, stamp_sec=7):
    from watercraft_msgs_py.image import array_to_image

    msg = array_to_image(array, encoding)
    msg.header.stamp.sec = stamp_sec
    msg.header.frame_id = 'camera_optical'
    return msg


def test_mask_and_edge_of_a_colour_frame(graph, executor):
    from watercraft_msgs_py.image import image_to_array

    node, pubs, got = graph
    assert publish_until(executor, pubs['image'], image_msg(lake(), 'rgb8'),
                         lambda: got['mask'] and got['edge'])
    mask_msg, edge_msg = got['mask'][0], got['edge'][0]
    assert mask_msg.encoding == 'mono8' and mask_msg.header.stamp.sec == 7
    assert mask_msg.header.frame_id == 'camera_optical'
    assert edge_msg.header.stamp.sec == 7
    mask = image_to_array(mask_msg)
    assert mask.shape == (120, 160) and set(np.unique(mask)) <= {0, 255}
    assert mask[110].all() and not mask[10].any()
    xs = [p.x for p in edge_msg.polygon.points]
    rows = np.array([p.y for p in edge_msg.polygon.points])
    assert xs[0] == 0 and xs[-1] == 159 and all(b - a <= 8 for a, b in zip(xs, xs[1:]))
    assert np.median(np.abs(rows - 60)) <= 3
    report = node.health()
    assert report.values['processed'] >= 1 and report.values['without_horizon'] >= 1


def test_frames_wait_for_their_horizon_once_one_is_seen(graph, executor):
    from geometry_msgs.msg import Point32
    from geometry_msgs.msg import PolygonStamped

    node, pubs, got = graph
    horizon = PolygonStamped()
    horizon.header.stamp.sec = 3
    horizon.polygon.points = [Point32(x=0.0, y=35.0), Point32(x=159.0, y=35.0)]
    assert publish_until(executor, pubs['horizon'], horizon,
                         lambda: node._last_horizon_s is not None)
    processed = node.processed
    frame = image_msg(lake(), 'rgb8', stamp_sec=8)
    assert publish_until(executor, pubs['image'], frame, lambda: node._frames)
    assert node.processed == processed          # waiting for the horizon of stamp 8
    horizon.header.stamp.sec = 8
    assert publish_until(executor, pubs['horizon'], horizon,
                         lambda: node.processed > processed)
    assert got['edge'][-1].header.stamp.sec == 8


def test_grey_frames_work_and_bad_frames_are_counted(graph, executor):
    node, pubs, got = graph
    grey = lake().mean(axis=2).astype(np.uint8)
    assert publish_until(executor, pubs['image'], image_msg(grey, 'mono8'),
                         lambda: got['mask'])
    tiny = image_msg(np.zeros((4, 4, 3), np.uint8), 'rgb8', stamp_sec=9)
    assert publish_until(executor, pubs['image'], tiny, lambda: node.errors.total)
    report = node.health()
    assert report.level >= 1 and 'bad frame' in report.message
