"""overlay_node and its pure helpers: message values back to boxes, drawing, the node."""

import math

import cv2
import numpy as np
import pytest

from watercraft_msgs_py.frames import heading_deg_to_enu_yaw
from watercraft_msgs_py.frames import yaw_to_quaternion
from watercraft_vision.drawing import inputs as overlay_inputs
from watercraft_vision.drawing import palette
from watercraft_vision.drawing.overlay import draw_overlay
from watercraft_vision.scenes import LABEL_FIRST_OBSTACLE
from watercraft_vision.scenes import make_scene
from watercraft_vision.scenes import ObstacleSpec

W, H = 320, 240
CAM_H = 1.5


@pytest.fixture(scope='module')
def scene():
    specs = [ObstacleSpec('buoy', math.radians(10.0), 14.0, style=0),
             ObstacleSpec('boat', math.radians(-14.0), 40.0, style=0)]
    return make_scene(21, W, H, obstacles=specs, camera_height_m=CAM_H, k1=-0.04,
                      roll_deg=1.0)


def _truth_mask(scene):
    """Boundary edges of the true obstacles: what a perfect obstacle_node would publish."""
    obstacles = (scene.labels >= LABEL_FIRST_OBSTACLE).astype(np.uint8)
    edge = cv2.morphologyEx(obstacles, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
    return np.where(edge > 0, 255, 0).astype(np.uint8)


def _truth_poses(scene):
    return [(o['range_m'] * math.cos(o['bearing_camera_rad']),
             o['range_m'] * math.sin(o['bearing_camera_rad']), o['bearing_camera_rad'])
            for o in scene.truth['obstacles']]


# -- pure helpers -----------------------------------------------------------------------

def test_boxes_from_mask_groups_edges_and_drops_specks():
    mask = np.zeros((60, 80), np.uint8)
    cv2.rectangle(mask, (10, 10), (20, 30), 255, 1)
    cv2.rectangle(mask, (50, 20), (70, 25), 255, 1)
    mask[55, 5] = 255                                   # a speck
    boxes = overlay_inputs.boxes_from_mask(mask, merge_px=2, min_area_px=3)
    assert [b[:4] for b in boxes] == [(10, 10, 11, 21), (50, 20, 21, 6)]
    assert overlay_inputs.boxes_from_mask(np.zeros((5, 5), np.uint8)) == []
    with pytest.raises(ValueError):
        overlay_inputs.boxes_from_mask(np.zeros((5, 5, 3), np.uint8))


def test_obstacles_from_poses_recover_truth_boxes_and_feet(scene):
    analysis = overlay_inputs.build_analysis(W, H, scene.truth['horizon'])
    obs = overlay_inputs.obstacles_from_poses(_truth_poses(scene), scene.camera,
                                              analysis.horizon, _truth_mask(scene), CAM_H)
    assert len(obs) == len(scene.truth['obstacles']) == 2
    for got, want in zip(obs, scene.truth['obstacles']):
        # the mask is the obstacle's boundary (one pixel outside it at most)
        assert np.allclose(got.bbox, np.add(want['bbox'], (-1, -1, 2, 2)), atol=1)
        assert got.foot_row == pytest.approx(want['foot_row'], abs=1.5)
        assert got.range_m == pytest.approx(want['range_m'])
        assert got.bearing_rad == pytest.approx(want['bearing_camera_rad'])


def test_unit_distance_pose_has_no_range_and_nan_pose_is_skipped(scene):
    analysis = overlay_inputs.build_analysis(W, H, scene.truth['horizon'])
    b = 0.1
    poses = [(math.cos(b), math.sin(b), b), (float('nan'), 0.0, 0.0)]
    (ob,) = overlay_inputs.obstacles_from_poses(poses, scene.camera, analysis.horizon)
    assert ob.range_m is None and ob.bearing_rad == pytest.approx(b)
    x, _, w, _ = ob.bbox
    assert x <= scene.camera.column_of_bearing(b) <= x + w


def test_water_edge_follows_horizon_and_obstacle_feet(scene):
    analysis = overlay_inputs.build_analysis(W, H, scene.truth['horizon'])
    obs = overlay_inputs.obstacles_from_poses(_truth_poses(scene), scene.camera,
                                              analysis.horizon, _truth_mask(scene), CAM_H)
    full = overlay_inputs.build_analysis(W, H, scene.truth['horizon'], obs)
    cols = [c for c, _ in full.water_edge]
    assert cols[0] == 0 and cols[-1] == W - 1 and all(b - a <= 8 for a, b in zip(cols,
                                                                              cols[1:]))
    truth_edge = {c: r for c, r in scene.truth['water_edge']}
    # the boundary mask reaches one pixel outside the true box: skip those border columns
    border = {c for o in scene.truth['obstacles']
              for c in (o['bbox'][0] - 1, o['bbox'][0] + o['bbox'][2])}
    lowered = 0
    for c, r in full.water_edge:
        if c not in border:
            assert r == pytest.approx(truth_edge[c], abs=2.0)
            lowered += r > scene.horizon_rows([c])[0] + 1
    assert lowered >= 2


def test_enu_targets_give_bearing_from_north():
    heading, rel = 30.0, math.radians(10.0)             # target 10 deg to port
    yaw = heading_deg_to_enu_yaw(heading) + rel
    (t,) = overlay_inputs.enu_targets([(20 * math.cos(yaw), 20 * math.sin(yaw), yaw)])
    assert t['bearing_from_north_deg'] == pytest.approx(20.0)
    assert t['range_m'] == pytest.approx(20.0)


def test_the_overlay_marks_horizon_and_boxes_without_touching_input(scene):
    bgr = np.ascontiguousarray(scene.image_rgb[:, :, ::-1])
    before = bgr.copy()
    analysis = overlay_inputs.build_analysis(W, H, scene.truth['horizon'])
    obs = overlay_inputs.obstacles_from_poses(_truth_poses(scene), scene.camera,
                                              analysis.horizon, _truth_mask(scene), CAM_H)
    analysis = overlay_inputs.build_analysis(W, H, scene.truth['horizon'], obs)
    out = draw_overlay(bgr, analysis, heading_deg=123.4, legend=False)
    assert np.array_equal(bgr, before)
    assert out.shape == bgr.shape and out.dtype == np.uint8
    col = 20   # left of every obstacle and its label
    row = int(round(scene.horizon_rows([col])[0]))
    # antialiased: the line's core within a few levels of its colour
    assert min(np.abs(out[r, col].astype(int) - palette.HORIZON).max()
               for r in range(row - 2, row + 3)) < 40
    x, y, w, h = obs[0].bbox
    assert tuple(out[y + h - 1, x + w // 2]) == palette.OBSTACLE_BOX
    # in the sky at the left, below the heading and away from every drawing: unchanged
    style = palette.text_style(bgr.shape)
    sky = slice(2 * style.line_height + 4, int(scene.horizon_rows([0])[0]) - 8)
    assert np.array_equal(out[sky, :30], bgr[sky, :30])


# -- the node in process ------------------------------------------------------------------

def _messages(scene, stamp_s=5):
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Point32
    from geometry_msgs.msg import PolygonStamped
    from geometry_msgs.msg import Pose
    from geometry_msgs.msg import PoseArray
    from sensor_msgs.msg import CameraInfo
    from sensor_msgs.msg import Image
    from std_msgs.msg import Header

    from watercraft_msgs_py.image import array_to_image

    header = Header(stamp=Time(sec=stamp_s, nanosec=250_000_000), frame_id='camera_optical')
    image = array_to_image(scene.image_rgb, 'rgb8', msg=Image(), header=header)
    info = scene.camera.fill_camera_info(CameraInfo())
    info.header = header
    horizon = PolygonStamped(header=header)
    horizon.polygon.points = [Point32(x=float(x), y=float(y), z=0.0)
                              for x, y in scene.truth['horizon']]
    poses = PoseArray(header=header)
    for x, y, yaw in _truth_poses(scene):
        p = Pose()
        p.position.x, p.position.y = float(x), float(y)
        qx, qy, qz, qw = yaw_to_quaternion(yaw)
        p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = qx, qy, qz, qw
        poses.poses.append(p)
    mask = array_to_image(_truth_mask(scene), 'mono8', msg=Image(), header=header)
    return image, info, horizon, poses, mask


class _Rig:
    def __init__(self, executor, ros_context, **params):
        from geometry_msgs.msg import PolygonStamped
        from geometry_msgs.msg import PoseArray
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import CameraInfo
        from sensor_msgs.msg import Image
        from std_msgs.msg import Float64

        from watercraft_msgs_py import qos
        from watercraft_msgs_py import topics
        from watercraft_vision.nodes.overlay_node import OverlayNode

        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.node = OverlayNode(context=ros_context, parameter_overrides=overrides)
        self.peer = Node('overlay_test_peer', context=ros_context)
        self.received = []
        self.peer.create_subscription(Image, topics.OVERLAY, self.received.append,
                                      qos.IMAGE_RELIABLE_QOS)
        self.pub_image = self.peer.create_publisher(Image, topics.CAMERA_IMAGE,
                                                    qos.IMAGE_RELIABLE_QOS)
        self.pub_info = self.peer.create_publisher(CameraInfo, topics.CAMERA_INFO,
                                                   qos.CAMERA_INFO_QOS)
        self.pub_horizon = self.peer.create_publisher(PolygonStamped, topics.HORIZON, 10)
        self.pub_obstacles = self.peer.create_publisher(PoseArray, topics.OBSTACLES, 10)
        self.pub_mask = self.peer.create_publisher(Image, topics.OBSTACLE_MASK, 10)
        self.pub_heading = self.peer.create_publisher(Float64, topics.HEADING_DEG, 10)
        executor.add_node(self.node)
        executor.add_node(self.peer)
        self.executor = executor
        self.wait(lambda: self.pub_image.get_subscription_count() > 0
                  and self.pub_obstacles.get_subscription_count() > 0
                  and self.node.count_subscribers('vision/overlay') > 0, 'discovery')

    def wait(self, predicate, what, timeout_s=10.0):
        from watercraft_msgs_py.testing import spin_until

        spin_until(self.executor, predicate, timeout_s, what)


def test_node_draws_each_image_when_its_obstacles_arrive(executor, ros_context, scene):
    from std_msgs.msg import Float64

    from watercraft_msgs_py.image import image_to_array

    rig = _Rig(executor, ros_context, max_wait_s=5.0)
    image, info, horizon, poses, mask = _messages(scene)
    rig.pub_info.publish(info)
    rig.pub_heading.publish(Float64(data=77.0))
    rig.wait(lambda: rig.node._camera is not None and rig.node._heading is not None,
             'camera info and heading')
    rig.pub_image.publish(image)
    rig.pub_horizon.publish(horizon)
    rig.pub_mask.publish(mask)
    rig.wait(lambda: len(rig.node._masks) == 1 and len(rig.node._horizons) == 1, 'inputs')
    assert rig.received == []                 # held until the obstacles come
    rig.pub_obstacles.publish(poses)
    rig.wait(lambda: rig.received, 'overlay')
    (out,) = rig.received
    assert out.encoding == 'bgr8' and (out.width, out.height) == (W, H)
    assert out.header.stamp == image.header.stamp
    drawn = image_to_array(out).astype(int)
    original = scene.image_rgb[:, :, ::-1].astype(int)
    changed = np.any(drawn != original, axis=2)
    # the horizon is drawn: most columns change within 3 rows of the true horizon
    rows = scene.horizon_rows()
    near = [changed[max(0, int(r) - 3):int(r) + 4, c].any() for c, r in enumerate(rows)]
    assert np.mean(near) > 0.8
    # and each obstacle is marked around its box
    for ob in scene.truth['obstacles']:
        x, y, w, h = ob['bbox']
        assert changed[max(0, y - 4):y + h + 4, max(0, x - 4):x + w + 4].mean() > 0.1
    assert rig.node.drawn_without_obstacles == 0


def test_node_draws_without_obstacle_node_after_max_wait(executor, ros_context, scene):
    rig = _Rig(executor, ros_context, max_wait_s=0.2)
    image, _, horizon, _, _ = _messages(scene, stamp_s=9)
    rig.pub_horizon.publish(horizon)
    rig.wait(lambda: len(rig.node._horizons) == 1, 'horizon')
    rig.pub_image.publish(image)
    rig.wait(lambda: rig.received, 'overlay without obstacles')
    assert rig.node.drawn_without_obstacles == 1
    assert rig.received[0].header.stamp == image.header.stamp


def test_node_survives_bad_images_and_goes_on(executor, ros_context, scene):
    from sensor_msgs.msg import Image

    rig = _Rig(executor, ros_context, max_wait_s=0.1)
    bad = Image(height=4, width=4, encoding='yuv422', step=8, data=bytes(32))
    short = Image(height=40, width=40, encoding='rgb8', step=120, data=bytes(100))
    rig.pub_image.publish(bad)
    rig.pub_image.publish(short)
    rig.wait(lambda: rig.node._errors.total >= 1, 'bad image counted')
    image, *_ = _messages(scene, stamp_s=11)
    rig.pub_image.publish(image)
    rig.wait(lambda: rig.received, 'overlay after bad input')
    report = rig.node.health()
    assert report.values['errors.bad_image'] >= 1
    assert report.level >= 1 and 'bad input' in report.message


def test_node_skips_images_above_max_rate(executor, ros_context, scene):
    from builtin_interfaces.msg import Time

    rig = _Rig(executor, ros_context, max_wait_s=0.05, max_rate_hz=10.0)
    image, *_ = _messages(scene, stamp_s=20)
    for offset_ns in (0, 50_000_000, 100_000_000):     # 20 Hz apart, then 10 Hz
        image.header.stamp = Time(sec=20, nanosec=offset_ns)
        rig.pub_image.publish(image)
        rig.wait(lambda: rig.node.images_in + rig.node.skipped_for_rate >= 1 +
                 offset_ns // 50_000_000, 'image taken or skipped')
    rig.wait(lambda: len(rig.received) == 2, 'two overlays')
    assert rig.node.skipped_for_rate == 1
    assert [m.header.stamp.nanosec for m in rig.received] == [0, 100_000_000]
