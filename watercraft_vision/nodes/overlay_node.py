"""overlay_node: the camera image with the vision graph's findings drawn on it (vision/overlay)."""

from collections import OrderedDict
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo
from sensor_msgs.msg import Image
from std_msgs.msg import Float64

from watercraft_msgs_py import topics
from watercraft_msgs_py.diagnostics import ErrorCounter
from watercraft_msgs_py.diagnostics import HealthReport
from watercraft_msgs_py.diagnostics import to_diagnostic_array
from watercraft_msgs_py.diagnostics import WARN
from watercraft_msgs_py.frames import quaternion_to_yaw
from watercraft_msgs_py.image import array_to_image
from watercraft_msgs_py.image import image_to_array
from watercraft_msgs_py.image import ImageFormatError
from watercraft_msgs_py.image import to_rgb
from watercraft_msgs_py.node_main import node_main_for
from watercraft_msgs_py.params import LIVE
from watercraft_msgs_py.params import NodeParameters
from watercraft_msgs_py.params import Param
from watercraft_msgs_py.params import STARTUP
from watercraft_msgs_py.qos import CAMERA_INFO_SUB_QOS
from watercraft_msgs_py.qos import IMAGE_QOS
from watercraft_msgs_py.qos import IMAGE_RELIABLE_QOS
from watercraft_msgs_py.qos import TOLERANT_SUB_QOS
from watercraft_vision.core.camera import CameraModel
from watercraft_vision.drawing import inputs as overlay_inputs
from watercraft_vision.drawing.overlay import draw_overlay

# The overlay is the operator's picture, not an input of the boat: its parameters may change
# any time (buffer_size sizes the queues at start).
PARAMETERS = NodeParameters('overlay_node', (
    Param('camera_height_m', 1.5, 'camera height above the water, m',
          low=0.0, high=100.0, low_open=True, change=LIVE),
    Param('horizontal_fov_deg', 60.0, 'horizontal field of view without CameraInfo, deg',
          low=1.0, high=179.0, change=LIVE),
    Param('max_wait_s', 0.3, 'longest wait of an image for its obstacles before drawing it, s',
          low=0.0, high=10.0, change=LIVE),
    Param('heading_timeout_s', 2.0, 'a heading older than this is not drawn, s',
          low=0.0, high=3600.0, low_open=True, change=LIVE),
    Param('buffer_size', 8, 'images held at most while waiting', low=1, high=1000,
          change=STARTUP),
    Param('max_rate_hz', 10.0, 'most overlays per second of header time (0 = every image)',
          low=0.0, high=1000.0, change=LIVE),
))


def _stamp_ns(header):
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _poses(msg):
    return [(p.position.x, p.position.y, quaternion_to_yaw(
        p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w))
        for p in msg.poses]


class _Keyed(OrderedDict):
    """Values by header stamp, keeping the newest ``limit``."""

    def __init__(self, limit):
        super().__init__()
        self.limit = limit

    def put(self, key, value):
        self[key] = value
        self.move_to_end(key)
        while len(self) > self.limit:
            self.popitem(last=False)


class OverlayNode(Node):
    """Draws horizon, water edge, obstacle boxes with bearing and range, and heading.

    Each camera image is held until the obstacles of the same header stamp arrive (the
    last stage of the graph), then drawn with the horizon, mask and ENU obstacles of that
    stamp and the latest heading.  An image whose obstacles do not come within
    ``max_wait_s`` (no obstacle_node running, a dropped frame) is drawn with whatever of
    its stamp is there, so the overlay keeps the camera's rate.

    Topics (relative names)
    -----------------------
    Subscribes
        ``camera/image_raw`` (sensor_msgs/Image; rgb8, bgr8, rgba8, bgra8, mono8),
        IMAGE_QOS (best effort, depth 1).
        ``camera/camera_info`` (sensor_msgs/CameraInfo), CAMERA_INFO_SUB_QOS (reliable,
        volatile: matches latched and volatile publishers).
        ``vision/water_mask`` (sensor_msgs/Image mono8, drawn translucent) and
        ``vision/water_edge`` (geometry_msgs/PolygonStamped, drawn as a line; without it
        the horizon lowered to obstacle feet is drawn),
        ``vision/horizon`` (geometry_msgs/PolygonStamped), ``vision/obstacles`` and
        ``vision/obstacles_enu`` (geometry_msgs/PoseArray), ``vision/obstacle_mask``
        (sensor_msgs/Image mono8), ``compass/heading_deg`` (std_msgs/Float64): best
        effort, depth 10 (compatible with reliable publishers).
    Publishes
        ``vision/overlay`` (sensor_msgs/Image, bgr8, the camera image's header),
        IMAGE_RELIABLE_QOS (reliable, depth 5: viewers and recorders of either kind).
        ``/diagnostics`` (diagnostic_msgs/DiagnosticArray), 1 Hz.

    Parameters
    ----------
    From ``PARAMETERS``; all may change while running but ``buffer_size``.

    camera_height_m : float (1.5)
        Camera height above the water, m (foot row of an obstacle from its range).
    horizontal_fov_deg : float (60.0)
        Field of view used while no CameraInfo of the image's size has arrived.
    max_wait_s : float (0.3)
        How long an image waits for its obstacles before it is drawn without them, s.
    heading_timeout_s : float (2.0)
        A heading older than this is not drawn, s.
    buffer_size : int (8)
        Images held at most while waiting (the oldest is drawn when it overflows).
    max_rate_hz : float (10.0)
        Images closer in header time than 1 / max_rate_hz to the last one drawn are skipped
        at once (a viewer needs no more, and the CPU is the vision graph's); 0 = every one.
    """

    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(PARAMETERS.node, **kwargs)
        self.params = PARAMETERS.declare(self)
        limit = self.params['buffer_size']

        self._images = _Keyed(limit)          # stamp -> (header, bgr, received_s)
        self._horizons = _Keyed(4 * limit)    # stamp -> (N, 2) points
        self._masks = _Keyed(limit)           # stamp -> mono8 array
        self._obstacles = _Keyed(4 * limit)   # stamp -> (poses, received_s)
        self._enu = _Keyed(4 * limit)         # stamp -> poses
        self._water_masks = _Keyed(limit)     # stamp -> mono8 array (255 = water)
        self._water_edges = _Keyed(4 * limit)  # stamp -> [(column, row), ...]
        self._heading = None                  # (heading_deg, received_s)
        self._camera = None
        self._errors = ErrorCounter()
        self.images_in = 0
        self.overlays_out = 0
        self.drawn_without_obstacles = 0
        self.skipped_for_rate = 0
        self._last_accepted_stamp = None
        self._last_image_s = None

        self._pub = self.create_publisher(Image, topics.OVERLAY, IMAGE_RELIABLE_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(Image, topics.CAMERA_IMAGE, self._image_callback, IMAGE_QOS)
        self.create_subscription(CameraInfo, topics.CAMERA_INFO, self._camera_info_callback,
                                 CAMERA_INFO_SUB_QOS)
        self.create_subscription(PolygonStamped, topics.HORIZON, self._horizon_callback,
                                 TOLERANT_SUB_QOS)
        self.create_subscription(PoseArray, topics.OBSTACLES, self._obstacles_callback,
                                 TOLERANT_SUB_QOS)
        self.create_subscription(PoseArray, topics.OBSTACLES_ENU, self._enu_callback,
                                 TOLERANT_SUB_QOS)
        self.create_subscription(Image, topics.OBSTACLE_MASK, self._mask_callback,
                                 TOLERANT_SUB_QOS)
        self.create_subscription(Float64, topics.HEADING_DEG, self._heading_callback,
                                 TOLERANT_SUB_QOS)
        self.create_subscription(Image, topics.WATER_MASK, self._water_mask_callback,
                                 TOLERANT_SUB_QOS)
        self.create_subscription(PolygonStamped, topics.WATER_EDGE, self._water_edge_callback,
                                 TOLERANT_SUB_QOS)
        self.create_timer(0.05, self._flush_callback)
        self.create_timer(1.0, self._diagnostics_callback)

    def _now_s(self):
        return time.monotonic()

    def _bad_input(self, kind, detail):
        if self._errors.add(kind):
            self.get_logger().warning(f'{kind}: {detail} (counted; further ones not logged)')

    # -- inputs
    def _image_callback(self, msg):
        stamp = _stamp_ns(msg.header)
        rate = self.params['max_rate_hz']
        last = self._last_accepted_stamp
        # 2 % slack so that a camera at exactly max_rate_hz is not halved by jitter
        if rate > 0 and last is not None and 0 <= stamp - last < 0.98e9 / rate:
            self.skipped_for_rate += 1
            return
        try:
            array = image_to_array(msg)
        except ImageFormatError as exc:
            self._bad_input('bad_image', str(exc))
            return
        rgb = to_rgb(array, msg.encoding)
        if rgb is None:
            if array.ndim != 2 or array.dtype.itemsize != 1:
                self._bad_input('bad_image', f'cannot draw on {msg.encoding}')
                return
            bgr = array[:, :, None].repeat(3, axis=2)
        else:
            bgr = rgb[:, :, ::-1]
        self._last_accepted_stamp = stamp
        self.images_in += 1
        self._last_image_s = self._now_s()
        if len(self._images) == self._images.limit and stamp not in self._images:
            oldest = next(iter(self._images))
            self._render(oldest)
        # a read-only view into the message's own buffer (the drawers copy before drawing)
        self._images.put(stamp, (msg.header, bgr, self._now_s()))
        self._try_render(stamp)

    def _camera_info_callback(self, msg):
        try:
            self._camera = CameraModel.from_camera_info(msg)
        except ValueError as exc:
            self._bad_input('bad_camera_info', str(exc))

    def _horizon_callback(self, msg):
        pts = [(p.x, p.y) for p in msg.polygon.points]
        self._horizons.put(_stamp_ns(msg.header), pts)

    def _mask_callback(self, msg):
        try:
            mask = image_to_array(msg)
        except ImageFormatError as exc:
            self._bad_input('bad_mask', str(exc))
            return
        if mask.ndim != 2:
            self._bad_input('bad_mask', f'mask must be mono8, got {msg.encoding}')
            return
        stamp = _stamp_ns(msg.header)
        self._masks.put(stamp, mask)
        self._try_render(stamp)

    def _water_mask_callback(self, msg):
        try:
            mask = image_to_array(msg)
        except ImageFormatError as exc:
            self._bad_input('bad_water_mask', str(exc))
            return
        if mask.ndim != 2:
            self._bad_input('bad_water_mask', f'water mask must be mono8, got {msg.encoding}')
            return
        self._water_masks.put(_stamp_ns(msg.header), mask)

    def _water_edge_callback(self, msg):
        self._water_edges.put(_stamp_ns(msg.header), [(p.x, p.y) for p in msg.polygon.points])

    def _obstacles_callback(self, msg):
        stamp = _stamp_ns(msg.header)
        self._obstacles.put(stamp, (_poses(msg), self._now_s()))
        self._try_render(stamp)

    def _enu_callback(self, msg):
        stamp = _stamp_ns(msg.header)
        self._enu.put(stamp, _poses(msg))
        self._try_render(stamp)

    def _heading_callback(self, msg):
        value = float(msg.data)
        if value != value or value in (float('inf'), float('-inf')):
            self._bad_input('bad_heading', f'heading {value}')
            return
        self._heading = (value % 360.0, self._now_s())

    # -- drawing
    def _current_heading(self):
        if self._heading is None:
            return None
        value, at = self._heading
        if self._now_s() - at > self.params['heading_timeout_s']:
            return None
        return value

    def _try_render(self, stamp):
        """Draw the image of ``stamp`` once its obstacles (and ENU obstacles) are in."""
        if stamp not in self._images or stamp not in self._obstacles:
            return
        poses, at = self._obstacles[stamp]
        # The mask (the boxes' extent) and obstacles_enu (with a heading) of this stamp come
        # on other topics, in no guaranteed order: give them one tick (the flush timer
        # retries) before drawing without them.
        if poses and self._now_s() - at < 0.05 and (
                stamp not in self._masks
                or (self._current_heading() is not None and stamp not in self._enu)):
            return
        # The water of this stamp (when a water_node runs): one tick too.
        if self._water_edges and stamp not in self._water_edges and \
                self._now_s() - at < 0.05:
            return
        self._render(stamp)

    def _flush_callback(self):
        now = self._now_s()
        wait = self.params['max_wait_s']
        for stamp in list(self._images):
            _, _, received = self._images[stamp]
            if stamp in self._obstacles:
                self._try_render(stamp)
            elif now - received > wait:
                self.drawn_without_obstacles += 1
                self._render(stamp)

    def _render(self, stamp):
        header, bgr, _ = self._images.pop(stamp)
        height, width = bgr.shape[:2]
        camera = overlay_inputs.camera_for(self._camera, width, height,
                                           self.params['horizontal_fov_deg'])
        horizon_pts = self._horizons.get(stamp, [])
        mask = self._masks.get(stamp)
        if mask is not None and mask.shape != (height, width):
            self._bad_input('mask_size', f'mask {mask.shape} for a {width}x{height} image')
            mask = None
        analysis = overlay_inputs.build_analysis(width, height, horizon_pts, None, mask)
        poses = self._obstacles.get(stamp, ([], None))[0]
        obstacles = overlay_inputs.obstacles_from_poses(
            poses, camera, analysis.horizon, mask,
            self.params['camera_height_m'])
        water_mask = self._water_masks.get(stamp)
        if water_mask is not None and water_mask.shape != (height, width):
            self._bad_input('water_mask_size', f'water mask {water_mask.shape} for a '
                                               f'{width}x{height} image')
            water_mask = None
        analysis = overlay_inputs.build_analysis(width, height, horizon_pts, obstacles, mask,
                                                 self._water_edges.get(stamp), water_mask)
        enu = overlay_inputs.enu_targets(self._enu.get(stamp, []))
        heading = self._current_heading()
        try:
            canvas = draw_overlay(bgr, analysis, heading_deg=heading, obstacles_enu=enu)
        except Exception as exc:  # noqa: BLE001 - a drawing bug must not stop the overlay
            # the camera image undrawn rather than no picture; the fault is on /diagnostics
            self._bad_input('draw_failed', f'{type(exc).__name__}: {exc}; image sent undrawn')
            canvas = bgr
        out = array_to_image(canvas, 'bgr8', msg=Image(), header=header)
        self._pub.publish(out)
        self.overlays_out += 1

    # -- health
    def health(self):
        """The node's HealthReport now (also what /diagnostics carries)."""
        report = HealthReport(name='watercraft: overlay_node')
        report.values.update({
            'images_in': self.images_in, 'overlays_out': self.overlays_out,
            'drawn_without_obstacles': self.drawn_without_obstacles,
            'skipped_for_rate': self.skipped_for_rate,
            'waiting': len(self._images),
            'camera_info': 'yes' if self._camera is not None else 'no (fov)',
        })
        report.values.update(self._errors.as_values())
        if self._last_image_s is None:
            report.escalate(WARN, 'waiting for camera images')
        elif self._now_s() - self._last_image_s > 2.0:
            report.escalate(WARN, f'no camera image for {self._now_s() - self._last_image_s:.1f}'
                                  ' s')
        if self._errors.total:
            report.escalate(WARN, f'{self._errors.total} bad input(s) skipped')
        return report

    def _diagnostics_callback(self):
        self._diag_pub.publish(to_diagnostic_array([self.health()],
                                                   self.get_clock().now().to_msg()))


main = node_main_for(OverlayNode)
