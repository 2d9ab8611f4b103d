"""psi_node and horizon_node in process: topics, headers, pass-through, bad frames, a bag."""

import json
import os

import numpy as np
import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

pytestmark = pytest.mark.graph


def sky_sea(width=160, height=120, row=50):
    rgb = np.zeros((height, width, 3), np.uint8)
    rgb[:row] = (120, 170, 230)
    rgb[row:] = (30, 60, 90)
    return rgb + np.random.default_rng(0).integers(0, 3, rgb.shape, dtype=np.uint8)


@pytest.fixture
def graph(ros_context, executor):
    """psi_node, horizon_node and a probe node publishing images and recording outputs."""
    from geometry_msgs.msg import PolygonStamped
    from rclpy.node import Node
    from sensor_msgs.msg import Image

    from watercraft_msgs_py import topics
    from watercraft_msgs_py.qos import IMAGE_QOS
    from watercraft_vision.nodes.horizon_node import HorizonNode
    from watercraft_vision.nodes.psi_node import PsiNode

    psi_node = PsiNode(context=ros_context)
    horizon_node = HorizonNode(context=ros_context)
    probe = Node('probe', context=ros_context)
    got = {'psi': [], 'horizon': []}
    probe.create_subscription(Image, topics.PSI, got['psi'].append, 10)
    probe.create_subscription(PolygonStamped, topics.HORIZON, got['horizon'].append, 10)
    pub = probe.create_publisher(Image, topics.CAMERA_IMAGE, IMAGE_QOS)
    for node in (psi_node, horizon_node, probe):
        executor.add_node(node)
    return psi_node, horizon_node, probe, pub, got


def publish_until(executor, pub, msg, predicate, timeout_s=10.0):
    """Publish ``msg`` repeatedly (best effort may drop before discovery) until done."""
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


def image_msg(array, encoding, stamp_sec=7, frame_id='camera_optical'):
    from watercraft_msgs_py.image import array_to_image

    msg = array_to_image(array, encoding)
    msg.header.stamp.sec = stamp_sec
    msg.header.frame_id = frame_id
    return msg


def test_colour_frame_gives_psi_and_horizon(graph, executor):
    from watercraft_msgs_py.image import image_to_array
    from watercraft_vision.core.psi import grey_for_vision

    psi_node, horizon_node, probe, pub, got = graph
    rgb = sky_sea()
    msg = image_msg(rgb, 'rgb8')
    assert publish_until(executor, pub, msg, lambda: got['psi'] and got['horizon'])
    out = got['psi'][0]
    assert out.encoding == 'mono8'
    assert out.header.stamp.sec == 7 and out.header.frame_id == 'camera_optical'
    np.testing.assert_array_equal(image_to_array(out), grey_for_vision(rgb, 'rgb8'))
    poly = got['horizon'][0]
    assert poly.header.stamp.sec == 7
    xs = [p.x for p in poly.polygon.points]
    ys = [p.y for p in poly.polygon.points]
    assert xs[0] == 0.0 and xs[-1] == 159.0 and all(p.z == 0.0 for p in poly.polygon.points)
    assert max(abs(y - 50.0) for y in ys) < 1.0
    assert psi_node.health().level == 0
    assert horizon_node.health().values['found'] >= 1


def test_mono8_passes_through_and_flat_gives_an_empty_polygon(graph, executor):
    from watercraft_msgs_py.image import image_to_array

    psi_node, horizon_node, probe, pub, got = graph
    flat = np.full((60, 80), 77, np.uint8)
    assert publish_until(executor, pub, image_msg(flat, 'mono8'),
                         lambda: got['psi'] and got['horizon'])
    np.testing.assert_array_equal(image_to_array(got['psi'][0]), flat)
    assert len(got['horizon'][0].polygon.points) == 0
    assert horizon_node.health().level == 1          # WARN: no horizon in the last frame


def test_bad_frames_are_counted_and_skipped(graph, executor, capfd):
    from sensor_msgs.msg import Image

    psi_node, horizon_node, probe, pub, got = graph
    bad = Image(height=4, width=4, encoding='yuv422', step=8, data=bytes(32))
    short = Image(height=40, width=40, encoding='rgb8', step=120, data=bytes(10))
    for msg in (bad, bad, short):
        assert publish_until(executor, pub, msg, lambda: psi_node.frames_in >= 1, 5.0)
    assert publish_until(executor, pub, short,
                         lambda: psi_node.errors.counts.get('bad_image', 0) >= 1, 5.0)
    assert publish_until(executor, pub, bad,
                         lambda: psi_node.errors.total >= 3, 5.0)
    assert got['psi'] == []
    report = psi_node.health()
    assert report.level == 1 and report.values['errors'] == psi_node.errors.total
    # Logged once per kind, not once per frame.
    err = capfd.readouterr().err
    assert err.count('counting further ones of this kind') <= 2
    # The node goes on: a good frame still comes through.
    assert publish_until(executor, pub, image_msg(sky_sea(), 'bgr8'), lambda: got['psi'])


def test_parameters(ros_context):
    from rclpy.parameter import Parameter

    from watercraft_vision.nodes.horizon_node import HorizonNode
    from watercraft_vision.nodes.psi_node import PsiNode

    node = PsiNode(context=ros_context,
                   parameter_overrides=[Parameter('wavelength_nm', value=475.0),
                                        Parameter('allow_runtime_changes', value=True)])
    try:
        assert node._wavelength == 475.0
        assert not node.set_parameters([Parameter('wavelength_nm', value=402.0)])[0].successful
        assert node.set_parameters([Parameter('wavelength_nm', value=0.0)])[0].successful
        for name in ('wavelength_nm', 'auto_interval_s', 'stale_after_s'):
            assert node.describe_parameter(name).description
    finally:
        node.destroy_node()
    node = HorizonNode(context=ros_context,
                       parameter_overrides=[Parameter('variant', value='faithful'),
                                            Parameter('allow_runtime_changes', value=True)])
    try:
        assert node.detector.variant == 'faithful'
        assert not node.set_parameters([Parameter('variant', value='magic')])[0].successful
        assert node.set_parameters([Parameter('candidates', value=5)])[0].successful
        assert node.detector.params.candidates == 5
        for name in ('blur_sigma', 'candidates', 'variant', 'temporal'):
            assert node.describe_parameter(name).description
    finally:
        node.destroy_node()


def test_guarded_parameters_are_read_only_unless_allowed(ros_context):
    from rclpy.parameter import Parameter

    from watercraft_vision.nodes.horizon_node import HorizonNode
    from watercraft_vision.nodes.psi_node import PsiNode

    node = PsiNode(context=ros_context)
    try:
        result = node.set_parameters([Parameter('wavelength_nm', value=500.0)])[0]
        assert not result.successful and 'read-only' in result.reason
        assert node.health(now_s=0.0).values['wavelength_nm'] == '415'
        assert node.describe_parameter('allow_runtime_changes').read_only
        # A diagnostics threshold may change any time.
        assert node.set_parameters([Parameter('stale_after_s', value=5.0)])[0].successful
    finally:
        node.destroy_node()
    node = HorizonNode(context=ros_context)
    try:
        assert not node.set_parameters([Parameter('variant', value='faithful')])[0].successful
        assert node.detector.variant == 'improved'
    finally:
        node.destroy_node()


def test_psi_batch_is_applied_whole_or_refused_whole(ros_context):
    from rclpy.parameter import Parameter

    from watercraft_vision.nodes.psi_node import PsiNode

    node = PsiNode(context=ros_context,
                   parameter_overrides=[Parameter('allow_runtime_changes', value=True)])
    try:
        start = node._start_s
        # No frame for 10 s is stale at the shipped stale_after_s of 2 s.
        assert node.health(now_s=start + 10.0).level == 1
        # The first change is valid, the second (not a basis wavelength) is refused: the
        # whole batch must be refused and the first change not applied.
        result = node.set_parameters_atomically([Parameter('stale_after_s', value=1000.0),
                                                 Parameter('wavelength_nm', value=402.0)])
        assert not result.successful
        assert node.health(now_s=start + 10.0).level == 1
        assert node.get_parameter('stale_after_s').value == 2.0
        assert 'wavelength_nm' in result.reason
        result = node.set_parameters_atomically([Parameter('stale_after_s', value=1000.0),
                                                 Parameter('wavelength_nm', value=500.0)])
        assert result.successful
        assert node.health(now_s=start + 10.0).values['wavelength_nm'] == '500'
        assert node.health(now_s=start + 10.0).level == 0
    finally:
        node.destroy_node()


def test_nodes_end_to_end_on_a_small_bag(graph, executor):
    bag = os.path.join(REPO, 'bags', 'calm_clear')
    if not os.path.isdir(bag):
        pytest.skip('bags/calm_clear is not in this checkout')
    from watercraft_msgs_py.bag import read_messages

    psi_node, horizon_node, probe, pub, got = graph
    truth = {f['stamp_ns']: f for f in json.load(open(bag + '.truth.json'))['frames']}
    frames = [msg for _, _, _, msg in read_messages(bag, ['/watercraft/camera/image_raw'])]
    assert frames
    for msg in frames:
        before = len(got['horizon'])
        assert publish_until(executor, pub, msg, lambda: len(got['horizon']) > before)
    checked = 0
    for poly in got['horizon']:
        stamp = poly.header.stamp.sec * 1_000_000_000 + poly.header.stamp.nanosec
        if stamp not in truth:
            continue
        frame = truth[stamp]
        xs = np.array([p.x for p in poly.polygon.points])
        ys = np.array([p.y for p in poly.polygon.points])
        assert abs(np.interp(319.5, xs, ys) - frame['horizon_row_center']) < 1.5
        checked += 1
    assert checked >= len(frames)


def test_automatic_wavelength_in_the_node(ros_context, executor):
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import Image

    from watercraft_msgs_py import topics
    from watercraft_msgs_py.image import image_to_array
    from watercraft_msgs_py.qos import IMAGE_QOS
    from watercraft_vision.core import psi
    from watercraft_vision.nodes.psi_node import PsiNode

    node = PsiNode(context=ros_context,
                   parameter_overrides=[Parameter('wavelength_nm', value=0.0)])
    probe = Node('probe_auto', context=ros_context)
    got = []
    probe.create_subscription(Image, topics.PSI, got.append, 10)
    pub = probe.create_publisher(Image, topics.CAMERA_IMAGE, IMAGE_QOS)
    executor.add_node(node)
    executor.add_node(probe)
    rgb = sky_sea(width=160, height=120, row=60)
    assert publish_until(executor, pub, image_msg(rgb, 'rgb8'), lambda: got)
    chosen = psi.auto_wavelength(rgb, 'rgb8')
    np.testing.assert_array_equal(image_to_array(got[0]), psi.grey_for_vision(rgb, 'rgb8',
                                                                              chosen))
    report = node.health()
    assert report.values['automatic'] == 'true'
    assert report.values['wavelength_nm'] == f'{chosen:.0f}'
