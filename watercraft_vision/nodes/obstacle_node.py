"""obstacle_node: boundary edges of obstacles in water, their bearings and ranges.

Thin ROS glue around ``watercraft_vision.core.obstacles.ObstacleDetector``.
"""

import math

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped
from geometry_msgs.msg import Pose
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo
from sensor_msgs.msg import Image
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float64

from watercraft_msgs_py import frames
from watercraft_msgs_py import topics
from watercraft_msgs_py.diagnostics import ErrorCounter
from watercraft_msgs_py.diagnostics import HealthReport
from watercraft_msgs_py.diagnostics import OK
from watercraft_msgs_py.diagnostics import STALE
from watercraft_msgs_py.diagnostics import to_diagnostic_array
from watercraft_msgs_py.diagnostics import WARN
from watercraft_msgs_py.image import array_to_image
from watercraft_msgs_py.image import image_to_array
from watercraft_msgs_py.image import ImageFormatError
from watercraft_msgs_py.node_main import node_main_for
from watercraft_msgs_py.params import GUARDED
from watercraft_msgs_py.params import NodeParameters
from watercraft_msgs_py.params import Param
from watercraft_msgs_py.params import STARTUP
from watercraft_msgs_py.qos import CAMERA_INFO_SUB_QOS
from watercraft_msgs_py.qos import IMAGE_QOS
from watercraft_msgs_py.qos import TOLERANT_SUB_QOS
from watercraft_msgs_py.qos import VISION_OUTPUT_QOS
from watercraft_msgs_py.stamp_match import StampMatcher
from watercraft_vision.core.camera import CameraModel
from watercraft_vision.core.camera import horizon_distance_m


def detector_for(values):
    """The ``ObstacleDetector`` of a set of parameter values; ``ValueError`` if refused."""
    from watercraft_vision.core.obstacles import ObstacleDetector

    params = dict(persistence_k=values['persistence_k'], persistence_n=values['persistence_n'],
                  horizontal_fov_deg=values['horizontal_fov_deg'])
    if values['bins'] > 0:
        params['bins'] = values['bins']
    s_min, s_max, s_step = values['scale_min'], values['scale_max'], values['scale_step']
    if s_min > 0 and s_max >= s_min and s_step > 0:
        count = int(math.floor((s_max - s_min) / s_step + 1e-9)) + 1
        params['scales'] = tuple(round(s_min + i * s_step, 9) for i in range(count))
    if values['persistence_k'] > values['persistence_n']:
        raise ValueError(f'persistence_k ({values["persistence_k"]}) must not exceed '
                         f'persistence_n ({values["persistence_n"]})')
    return ObstacleDetector(values['variant'], **params)


_DETECTOR_INPUTS = frozenset({'variant', 'scale_min', 'scale_max', 'scale_step', 'bins',
                              'persistence_k', 'persistence_n', 'horizontal_fov_deg'})

PARAMETERS = NodeParameters('obstacle_node', (
    Param('camera_height_m', 1.5, 'Camera height above the water (m), for ranges',
          low=0.0, high=100.0, low_open=True),
    Param('horizontal_fov_deg', 60.0, 'Horizontal field of view (deg) used without CameraInfo',
          low=1.0, high=179.0),
    Param('variant', 'improved', 'Detector variant: improved | faithful',
          choices=('improved', 'faithful')),
    Param('scale_min', 0.0, 'Smallest scale, variance t (px^2); 0 = default',
          low=0.0, high=1000.0),
    Param('scale_max', 0.0, 'Largest scale, variance t (px^2); 0 = default',
          low=0.0, high=1000.0),
    Param('scale_step', 0.0, 'Scale step, variance (px^2); 0 = default', low=0.0, high=1000.0),
    Param('bins', 0, "Histogram bins of the Otsu sweep; 0 = the variant's", low=0, high=4096),
    Param('persistence_k', 2, 'Obstacle kept when seen in k of the last n', low=1, high=100),
    Param('persistence_n', 3, 'Frames of the persistence window', low=1, high=100),
    Param('scan_beams', 181, 'Beams of vision/obstacle_scan', low=1, high=10000),
    Param('frame_buffer', 5, 'PSI frames kept while waiting for their horizon',
          low=1, high=1000, change=STARTUP),
    Param('use_water_mask', False, 'Search the water mask of water_node (vision/water_mask) '
          'instead of everything below the horizon; frames wait for their mask',
          change=STARTUP),
    Param('heading_timeout_s', 2.0, 'Heading older than this is not used (s)',
          low=0.0, high=3600.0, low_open=True, change=GUARDED),
), check=detector_for)


class ObstacleNode(Node):
    """Finds obstacles below the horizon in the PSI; publishes mask, poses and a scan.

    Subscribes
    ----------
    vision/psi : sensor_msgs/Image (mono8; IMAGE_QOS, best effort, depth 1)
    vision/horizon : geometry_msgs/PolygonStamped (best effort, depth 10; matched to the
        PSI frame by header stamp; it may arrive before or after the frame)
    camera/camera_info : sensor_msgs/CameraInfo (reliable, volatile: works with latched and
        volatile publishers)
    compass/heading_deg : std_msgs/Float64 (best effort, depth 10; optional)
    vision/water_mask : sensor_msgs/Image (mono8, non-zero = water; best effort, depth 10,
        matched by stamp like the horizon; only with ``use_water_mask``)

    Publishes
    ---------
    vision/obstacle_mask : sensor_msgs/Image (mono8, 255 = boundary edge, header of the PSI)
    vision/obstacles : geometry_msgs/PoseArray (frame ``camera``; orientation = bearing as
        yaw; position on the water plane where the range is known, else unit distance)
    vision/obstacle_scan : sensor_msgs/LaserScan (frame ``camera``; nearest obstacle range
        per bearing across the field of view, +inf where free)
    vision/obstacles_enu : geometry_msgs/PoseArray (frame ``boat_enu``; only while a heading
        is fresh)
    /diagnostics : diagnostic_msgs/DiagnosticArray (1 Hz)
    (outputs reliable, depth 5)

    Parameters
    ----------
    From ``PARAMETERS``:
    camera_height_m (1.5), horizontal_fov_deg (60.0, used without CameraInfo), variant
    ('improved'), scale_min / scale_max / scale_step (variance t, px^2; 0 = the variant's
    default), bins (0 = the variant's), persistence_k / persistence_n (2 / 3),
    scan_beams (181), heading_timeout_s (2.0): read only while running unless
    ``allow_runtime_changes`` (then a change rebuilds the detector, whose persistence
    starts afresh); frame_buffer (5 PSI frames waiting for their horizon) and
    use_water_mask (False: the search region is everything below the horizon, measured
    better on the real box sets; True: the water mask of water_node, with its holes, and a
    frame waits for its mask), read only.
    """

    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(PARAMETERS.node, **kwargs)

        self._errors = ErrorCounter()
        self._detector = None
        self.params = PARAMETERS.declare(self, apply=self._apply_parameters)
        self._apply_parameters(self.params, frozenset(self.params))
        self._buffer = self.params['frame_buffer']

        self._use_water = self.params['use_water_mask']
        # A PSI frame waits for its horizon (and water mask), they for their frame.
        limits = {'frame': self._buffer, 'horizon': 4 * self._buffer}
        if self._use_water:
            limits['mask'] = 4 * self._buffer
        self._matcher = StampMatcher(limits)
        self._frames = self._matcher.stores['frame']
        self._horizons = self._matcher.stores['horizon']
        self._masks_used = 0
        self._camera_info = None
        self._heading = None             # (degrees, receive time in ns)
        self._processed = 0
        self._unmatched = 0
        self._last_obstacles = 0
        self._last_ms = 0.0
        self._last_frame_ns = None

        self._pub_mask = self.create_publisher(Image, topics.OBSTACLE_MASK, VISION_OUTPUT_QOS)
        self._pub_poses = self.create_publisher(PoseArray, topics.OBSTACLES, VISION_OUTPUT_QOS)
        self._pub_scan = self.create_publisher(LaserScan, topics.OBSTACLE_SCAN, VISION_OUTPUT_QOS)
        self._pub_enu = self.create_publisher(PoseArray, topics.OBSTACLES_ENU, VISION_OUTPUT_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(Image, topics.PSI, self.psi_callback, IMAGE_QOS)
        self.create_subscription(PolygonStamped, topics.HORIZON, self.horizon_callback,
                                 TOLERANT_SUB_QOS)
        self.create_subscription(CameraInfo, topics.CAMERA_INFO, self.camera_info_callback,
                                 CAMERA_INFO_SUB_QOS)
        self.create_subscription(Float64, topics.HEADING_DEG, self.heading_callback,
                                 TOLERANT_SUB_QOS)
        if self._use_water:
            self.create_subscription(Image, topics.WATER_MASK, self.water_mask_callback,
                                     TOLERANT_SUB_QOS)
        self.create_timer(1.0, self.diagnostics_callback)

    def _apply_parameters(self, values, changed):
        # Build first (a refused detector refuses the batch), then swap; a change of the
        # detector's own inputs only (its persistence starts afresh).
        if self._detector is None or changed & _DETECTOR_INPUTS:
            self._detector = detector_for(values)
        self._height = values['camera_height_m']
        self._fov = values['horizontal_fov_deg']
        self._beams = values['scan_beams']
        self._heading_timeout = values['heading_timeout_s']

    # -- inputs ----------------------------------------------------------------------------

    def _bad(self, kind, message):
        if self._errors.add(kind):
            self.get_logger().warning(f'{message} (logged once; counted in diagnostics)')

    def camera_info_callback(self, msg):
        try:
            self._camera_info = CameraModel.from_camera_info(msg)
        except (ValueError, TypeError) as exc:
            self._bad('bad_camera_info', f'ignoring CameraInfo: {exc}')

    def heading_callback(self, msg):
        value = float(msg.data)
        if not math.isfinite(value):
            self._bad('bad_heading', f'ignoring heading {value}')
            return
        self._heading = (frames.wrap_deg_360(value), self.get_clock().now().nanoseconds)

    def psi_callback(self, msg):
        self._put('frame', msg)

    def horizon_callback(self, msg):
        self._put('horizon', msg)

    def water_mask_callback(self, msg):
        self._put('mask', msg)

    def _put(self, kind, msg):
        """Keep an input by its stamp; process its frame once every input of it has come."""
        inputs, dropped = self._matcher.put(kind, msg)
        self._unmatched += dropped
        if inputs is not None:
            self._process(inputs['frame'], inputs['horizon'], inputs.get('mask'))

    # -- processing ------------------------------------------------------------------------

    def _camera_for(self, width, height):
        cam = self._camera_info
        if cam is not None and (cam.width, cam.height) == (width, height):
            return cam
        if cam is not None:
            self._bad('camera_info_size', f'CameraInfo is {cam.width}x{cam.height} but the '
                      f'image is {width}x{height}; using horizontal_fov_deg')
        return CameraModel.from_fov(width, height, self._fov)

    def _water_region(self, mask_msg, shape):
        """The water mask of a frame as a bool array, or None (searched below the horizon)."""
        if mask_msg is None:
            return None
        try:
            mask = image_to_array(mask_msg)
        except ImageFormatError as exc:
            self._bad('bad_water_mask', f'water mask unusable, searching below the horizon: '
                      f'{exc}')
            return None
        if mask.ndim != 2 or mask.shape != shape:
            self._bad('bad_water_mask', f'water mask of shape {mask.shape} for a frame of '
                      f'{shape}: searching below the horizon')
            return None
        self._masks_used += 1
        return mask > 0

    def _process(self, image_msg, horizon_msg, mask_msg=None):
        from watercraft_vision.core.horizon import horizon_from_points
        try:
            grey = image_to_array(image_msg)
        except ImageFormatError as exc:
            self._bad('bad_image', f'dropping PSI frame: {exc}')
            return
        if grey.ndim != 2:
            self._bad('not_mono', f'dropping PSI frame of encoding {image_msg.encoding} '
                      '(mono8 expected)')
            return
        h, w = grey.shape
        pts = [(float(p.x), float(p.y)) for p in horizon_msg.polygon.points
               if math.isfinite(p.x) and math.isfinite(p.y)]
        horizon = horizon_from_points(pts, w, h)
        camera = self._camera_for(w, h)
        water = self._water_region(mask_msg, (h, w))
        t0 = self.get_clock().now().nanoseconds
        try:
            result = self._detector.detect(grey, horizon, camera, self._height,
                                           water_mask=water)
        except (ValueError, FloatingPointError) as exc:
            self._bad('detect_failed', f'obstacle step failed on a frame: {exc}')
            return
        self._last_ms = (self.get_clock().now().nanoseconds - t0) / 1e6
        self._processed += 1
        self._last_obstacles = len(result.obstacles)
        self._last_frame_ns = self.get_clock().now().nanoseconds
        self._publish(image_msg.header, result, camera)

    def _publish(self, header, result, camera):
        from watercraft_vision.core.obstacles import obstacle_position
        from watercraft_vision.core.obstacles import obstacle_scan_ranges
        mask_msg = array_to_image(result.mask, 'mono8', msg=Image(), header=header)
        self._pub_mask.publish(mask_msg)

        poses = PoseArray()
        poses.header.stamp = header.stamp
        poses.header.frame_id = topics.FRAME_CAMERA
        for ob in result.obstacles:
            poses.poses.append(self._pose(obstacle_position(ob, self._height), ob.bearing_rad))
        self._pub_poses.publish(poses)

        max_range = horizon_distance_m(self._height) if self._height > 0 else 1e4
        angle_min, increment, ranges = obstacle_scan_ranges(
            result.obstacles, camera, self._beams, unknown_range_m=max_range)
        scan = LaserScan()
        scan.header.stamp = header.stamp
        scan.header.frame_id = topics.FRAME_CAMERA
        scan.angle_min = float(angle_min)
        scan.angle_increment = float(increment)
        scan.angle_max = float(angle_min + increment * (len(ranges) - 1))
        scan.range_min = 0.0
        scan.range_max = float(max_range)
        scan.ranges = [float(r) for r in ranges]
        self._pub_scan.publish(scan)

        heading = self._fresh_heading()
        if heading is not None:
            enu = PoseArray()
            enu.header.stamp = header.stamp
            enu.header.frame_id = topics.FRAME_ENU
            for ob in result.obstacles:
                yaw = frames.enu_yaw_of_target(heading, ob.bearing_rad)
                x, y, z = obstacle_position(ob, self._height)
                dist = math.hypot(x, y)
                enu.poses.append(self._pose((dist * math.cos(yaw), dist * math.sin(yaw), z),
                                            yaw))
            self._pub_enu.publish(enu)

    @staticmethod
    def _pose(position, yaw):
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = (float(v) for v in position)
        qx, qy, qz, qw = frames.yaw_to_quaternion(yaw)
        pose.orientation.x, pose.orientation.y = qx, qy
        pose.orientation.z, pose.orientation.w = qz, qw
        return pose

    def _fresh_heading(self):
        if self._heading is None:
            return None
        value, at_ns = self._heading
        age = (self.get_clock().now().nanoseconds - at_ns) / 1e9
        return value if age <= self._heading_timeout else None

    # -- health ----------------------------------------------------------------------------

    def health(self):
        """This node's HealthReport (pure data, also used by tests)."""
        report = HealthReport(name='watercraft: obstacle_node', hardware_id='camera')
        report.values.update({
            'frames_processed': self._processed,
            'frames_unmatched': self._unmatched,
            'obstacles': self._last_obstacles,
            'ms_last': f'{self._last_ms:.1f}',
            'camera_info': 'yes' if self._camera_info is not None else 'no (fov)',
            'heading': 'fresh' if self._fresh_heading() is not None else 'none',
            'variant': self._detector.variant,
            'water_mask': f'{self._masks_used} used' if self._use_water else 'off',
        })
        report.values.update(self._errors.as_values())
        if self._last_frame_ns is None:
            report.escalate(STALE, 'no frame processed yet')
        else:
            age = (self.get_clock().now().nanoseconds - self._last_frame_ns) / 1e9
            if age > 5.0:
                report.escalate(STALE, f'no frame for {age:.0f} s')
        if self._use_water and self._masks_used == 0 and self._unmatched:
            report.escalate(WARN, f'use_water_mask is on and no {topics.WATER_MASK} has '
                            'come with a frame (is water_node running?)')
        if self._errors.total:
            report.escalate(WARN, f'{self._errors.total} bad inputs skipped')
        if report.level == OK:
            report.message = f'{self._last_obstacles} obstacles'
        return report

    def diagnostics_callback(self):
        self._pub_diag.publish(to_diagnostic_array([self.health()],
                                                   self.get_clock().now().to_msg()))


main = node_main_for(ObstacleNode)
