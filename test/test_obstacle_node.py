"""obstacle_node in process: stamp matching, mask, poses, scan, ENU poses, bad input."""

import math

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point32
from geometry_msgs.msg import PolygonStamped
from geometry_msgs.msg import PoseArray
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo
from sensor_msgs.msg import Image
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float64
from test_obstacles import as_u8
from test_obstacles import sea
from test_obstacles import with_boat

from watercraft_msgs_py import frames
from watercraft_msgs_py import topics
from watercraft_msgs_py.image import array_to_image
from watercraft_msgs_py.image import image_to_array
from watercraft_msgs_py.qos import IMAGE_QOS
from watercraft_msgs_py.qos import LATCHED_QOS
from watercraft_msgs_py.testing import spin_until
from watercraft_vision.core.camera import CameraModel
from watercraft_vision.nodes.obstacle_node import ObstacleNode

W, H, HORIZON_ROW = 640, 480, 200.0
BOX = (120, 260, 40, 30)


class Rig(Node):
    """Publishes the node's inputs and records its outputs."""

    def __init__(self, context):
        super().__init__('obstacle_rig', context=context)
        self.pub_psi = self.create_publisher(Image, topics.PSI, IMAGE_QOS)
        self.pub_horizon = self.create_publisher(PolygonStamped, topics.HORIZON, 10)
        self.pub_info = self.create_publisher(CameraInfo, topics.CAMERA_INFO, LATCHED_QOS)
        self.pub_heading = self.create_publisher(Float64, topics.HEADING_DEG, 10)
        self.pub_water = self.create_publisher(Image, topics.WATER_MASK, 10)
        self.got = {name: [] for name in ('mask', 'poses', 'scan', 'enu', 'diag')}
        for name, topic, kind in (('mask', topics.OBSTACLE_MASK, Image),
                                  ('poses', topics.OBSTACLES, PoseArray),
                                  ('scan', topics.OBSTACLE_SCAN, LaserScan),
                                  ('enu', topics.OBSTACLES_ENU, PoseArray),
                                  ('diag', topics.DIAGNOSTICS, DiagnosticArray)):
            self.create_subscription(kind, topic,
                                     lambda msg, n=name: self.got[n].append(msg), 10)

    def psi(self, grey, sec):
        msg = array_to_image(grey, 'mono8', msg=Image())
        msg.header.stamp.sec = sec
        msg.header.frame_id = topics.FRAME_CAMERA_OPTICAL
        self.pub_psi.publish(msg)

    def horizon(self, sec, row=HORIZON_ROW):
        msg = PolygonStamped()
        msg.header.stamp.sec = sec
        msg.polygon.points = [Point32(x=0.0, y=row, z=0.0), Point32(x=W - 1.0, y=row, z=0.0)]
        self.pub_horizon.publish(msg)

    def water(self, mask, sec):
        msg = array_to_image(mask, 'mono8', msg=Image())
        msg.header.stamp.sec = sec
        self.pub_water.publish(msg)


def boat_image():
    return as_u8(with_boat(sea(7), *BOX))


@pytest.fixture
def rig(executor, ros_context):
    node = ObstacleNode(context=ros_context, parameter_overrides=[
        Parameter('camera_height_m', value=2.0),
        Parameter('horizontal_fov_deg', value=60.0),
        Parameter('persistence_k', value=1),
        Parameter('persistence_n', value=1)])
    rig = Rig(ros_context)
    executor.add_node(node)
    executor.add_node(rig)
    spin_until(executor, lambda: rig.pub_psi.get_subscription_count() > 0
               and rig.pub_horizon.get_subscription_count() > 0
               and node.count_publishers(topics.PSI) > 0, 10.0, 'discovery')
    return node, rig


def test_frames_matched_by_stamp_in_either_order(rig, executor):
    node, rig_node = rig
    grey = boat_image()
    # Horizon first, then the frame.
    rig_node.horizon(1)
    spin_until(executor, lambda: node._horizons, 5.0, 'horizon buffered')
    rig_node.psi(grey, 1)
    spin_until(executor, lambda: rig_node.got['poses'], 10.0, 'poses after horizon first')
    # Frame first, then the horizon.
    rig_node.psi(grey, 2)
    spin_until(executor, lambda: node._frames, 5.0, 'frame buffered')
    rig_node.horizon(2)
    spin_until(executor, lambda: len(rig_node.got['poses']) >= 2, 10.0, 'poses after frame')
    # A horizon of another stamp does not release a frame.
    rig_node.psi(grey, 3)
    spin_until(executor, lambda: node._frames, 5.0, 'frame 3 buffered')
    rig_node.horizon(4)
    spin_until(executor, lambda: node._horizons, 5.0, 'horizon 4 buffered')
    assert len(rig_node.got['poses']) == 2
    spin_until(executor, lambda: len(rig_node.got['mask']) >= 2
               and len(rig_node.got['scan']) >= 2, 5.0, 'mask and scan')

    poses = rig_node.got['poses'][0]
    assert poses.header.frame_id == topics.FRAME_CAMERA
    assert poses.header.stamp.sec == 1
    assert len(poses.poses) == 1
    pose = poses.poses[0]
    yaw = frames.quaternion_to_yaw(pose.orientation.x, pose.orientation.y,
                                   pose.orientation.z, pose.orientation.w)
    cam = CameraModel.from_fov(W, H, 60.0)
    assert yaw == pytest.approx(-math.atan((140 - cam.cx) / cam.fx), abs=0.02)
    rng = 2.0 * cam.fy / (289 - HORIZON_ROW)
    assert math.hypot(pose.position.x, pose.position.y) == pytest.approx(rng, rel=0.06)
    assert pose.position.z == pytest.approx(-2.0)
    assert math.atan2(pose.position.y, pose.position.x) == pytest.approx(yaw, abs=1e-6)

    mask_msg = rig_node.got['mask'][0]
    assert mask_msg.encoding == 'mono8' and mask_msg.header.stamp.sec == 1
    mask = image_to_array(mask_msg)
    assert mask.shape == (H, W) and set(np.unique(mask)) <= {0, 255}
    ys, xs = np.nonzero(mask)
    assert xs.min() >= BOX[0] - 6 and xs.max() <= BOX[0] + BOX[2] + 6

    scan = rig_node.got['scan'][0]
    assert scan.header.frame_id == topics.FRAME_CAMERA
    ranges = np.array(scan.ranges)
    angles = scan.angle_min + scan.angle_increment * np.arange(len(ranges))
    hit = np.isfinite(ranges)
    assert hit.any() and np.all(angles[hit] > 0)          # the boat is left of centre
    assert ranges[hit].min() == pytest.approx(rng, rel=0.06)
    assert np.isinf(ranges[angles < 0]).all()
    assert rig_node.got['enu'] == []                       # no heading yet


def test_enu_poses_with_a_heading_and_camera_info(rig, executor):
    node, rig_node = rig
    info = CameraInfo()
    CameraModel.from_fov(W, H, 40.0).fill_camera_info(info)
    rig_node.pub_info.publish(info)
    spin_until(executor, lambda: node._camera_info is not None, 10.0, 'camera info')
    assert node._camera_info.fx == pytest.approx(CameraModel.from_fov(W, H, 40.0).fx)
    rig_node.pub_heading.publish(Float64(data=90.0))      # facing east
    spin_until(executor, lambda: node._heading is not None, 5.0, 'heading')
    rig_node.psi(boat_image(), 5)
    rig_node.horizon(5)
    spin_until(executor, lambda: rig_node.got['enu'], 10.0, 'enu poses')
    enu = rig_node.got['enu'][0]
    body = rig_node.got['poses'][-1]
    assert enu.header.frame_id == topics.FRAME_ENU
    assert len(enu.poses) == len(body.poses) == 1
    b = body.poses[0]
    bearing = frames.quaternion_to_yaw(b.orientation.x, b.orientation.y, b.orientation.z,
                                       b.orientation.w)
    e = enu.poses[0]
    yaw = frames.quaternion_to_yaw(e.orientation.x, e.orientation.y, e.orientation.z,
                                   e.orientation.w)
    assert yaw == pytest.approx(bearing, abs=1e-6)        # heading 90: ENU yaw 0 + bearing
    assert e.position.x > 0 and e.position.y > 0          # east and a little north
    assert math.hypot(e.position.x, e.position.y) == pytest.approx(
        math.hypot(b.position.x, b.position.y))


def test_bad_inputs_are_counted_and_skipped(rig, executor):
    node, rig_node = rig
    bad = Image(height=10, width=10, encoding='rgb8', step=30, data=bytes(100))
    bad.header.stamp.sec = 7
    rig_node.pub_psi.publish(bad)
    rig_node.horizon(7)
    spin_until(executor, lambda: 'bad_image' in node._errors.counts, 10.0, 'bad image counted')
    info = CameraInfo(width=0, height=0)
    rig_node.pub_info.publish(info)
    spin_until(executor, lambda: 'bad_camera_info' in node._errors.counts, 10.0,
               'bad camera info')
    rig_node.pub_heading.publish(Float64(data=float('nan')))
    spin_until(executor, lambda: 'bad_heading' in node._errors.counts, 5.0, 'bad heading')
    # The node goes on: a good frame still gives its outputs.
    rig_node.psi(boat_image(), 8)
    rig_node.horizon(8)
    spin_until(executor, lambda: rig_node.got['poses'], 10.0, 'poses after bad input')
    spin_until(executor, lambda: rig_node.got['diag'], 5.0, 'diagnostics')
    report = node.health()
    assert report.level >= 1 and report.values['frames_processed'] >= 1
    status = rig_node.got['diag'][-1].status[0]
    assert status.name == 'watercraft: obstacle_node'


def test_with_use_water_mask_a_frame_waits_for_its_mask_and_is_searched_inside_it(
        executor, ros_context):
    node = ObstacleNode(context=ros_context, parameter_overrides=[
        Parameter('use_water_mask', value=True), Parameter('persistence_k', value=1),
        Parameter('persistence_n', value=1)])
    rig_node = Rig(ros_context)
    executor.add_node(node)
    executor.add_node(rig_node)
    try:
        spin_until(executor, lambda: rig_node.pub_water.get_subscription_count() > 0
                   and rig_node.pub_psi.get_subscription_count() > 0
                   and rig_node.pub_horizon.get_subscription_count() > 0, 10.0, 'discovery')
        grey = boat_image()
        water = np.zeros((H, W), np.uint8)
        water[int(HORIZON_ROW) + 3:] = 255
        # Frame and horizon alone are not enough: the frame waits for its mask.
        rig_node.psi(grey, 1)
        rig_node.horizon(1)
        spin_until(executor, lambda: node._frames and node._horizons, 5.0, 'buffered')
        assert rig_node.got['poses'] == []
        rig_node.water(water, 1)
        spin_until(executor, lambda: rig_node.got['poses'], 10.0, 'poses after the mask')
        assert len(rig_node.got['poses'][-1].poses) == 1
        # Water that leaves out the boat's columns: nothing to find there.
        water[:, :BOX[0] + BOX[2] + 20] = 0
        rig_node.water(water, 2)
        rig_node.horizon(2)
        rig_node.psi(grey, 2)
        spin_until(executor, lambda: len(rig_node.got['poses']) >= 2, 10.0, 'second frame')
        assert rig_node.got['poses'][-1].poses == []
        # A mask of the wrong size is reported and the frame searched below the horizon.
        rig_node.water(np.zeros((10, 10), np.uint8), 3)
        rig_node.psi(grey, 3)
        rig_node.horizon(3)
        spin_until(executor, lambda: len(rig_node.got['poses']) >= 3, 10.0, 'third frame')
        assert len(rig_node.got['poses'][-1].poses) == 1
        assert 'bad_water_mask' in node._errors.counts
        assert node.health().values['water_mask'] == '2 used'
    finally:
        executor.remove_node(node)
        executor.remove_node(rig_node)
        node.destroy_node()
        rig_node.destroy_node()


def test_a_parameter_change_is_refused_unless_allowed_and_then_takes_effect(ros_context):
    node = ObstacleNode(context=ros_context)
    try:
        result = node.set_parameters([Parameter('variant', value='faithful')])[0]
        assert not result.successful and 'read-only' in result.reason
        assert node.health().values['variant'] == 'improved'
    finally:
        node.destroy_node()
    node = ObstacleNode(context=ros_context,
                        parameter_overrides=[Parameter('allow_runtime_changes', value=True)])
    try:
        assert node.set_parameters([Parameter('variant', value='faithful')])[0].successful
        assert node.health().values['variant'] == 'faithful'
        # k above n is refused whole; as a batch with a larger n it is taken.
        result = node.set_parameters([Parameter('persistence_k', value=5)])[0]
        assert not result.successful and 'persistence_k' in result.reason
        assert node.set_parameters_atomically([Parameter('persistence_k', value=5),
                                               Parameter('persistence_n', value=6)]).successful
        assert (node.params['persistence_k'], node.params['persistence_n']) == (5, 6)
    finally:
        node.destroy_node()
