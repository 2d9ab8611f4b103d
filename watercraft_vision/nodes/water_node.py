"""water_node: the free water in every camera frame (thin ROS glue over ``core.water``)."""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point32
from geometry_msgs.msg import PolygonStamped
from rclpy.node import Node
from sensor_msgs.msg import Image

from watercraft_msgs_py import topics
from watercraft_msgs_py.diagnostics import ErrorCounter
from watercraft_msgs_py.diagnostics import HealthReport
from watercraft_msgs_py.diagnostics import OK
from watercraft_msgs_py.diagnostics import report_input_health
from watercraft_msgs_py.diagnostics import to_diagnostic_array
from watercraft_msgs_py.diagnostics import WARN
from watercraft_msgs_py.image import array_to_image
from watercraft_msgs_py.image import image_to_array
from watercraft_msgs_py.image import ImageFormatError
from watercraft_msgs_py.node_main import node_main_for
from watercraft_msgs_py.params import GUARDED
from watercraft_msgs_py.params import LIVE
from watercraft_msgs_py.params import NodeParameters
from watercraft_msgs_py.params import Param
from watercraft_msgs_py.params import STARTUP
from watercraft_msgs_py.qos import IMAGE_QOS
from watercraft_msgs_py.qos import TOLERANT_SUB_QOS
from watercraft_msgs_py.qos import VISION_OUTPUT_QOS
from watercraft_msgs_py.stamp_match import StampMatcher
from watercraft_vision.core.horizon import horizon_from_points
from watercraft_vision.core.water import WaterModel
from watercraft_vision.core.water import WaterParams

HORIZON_STALE_S = 2.0     # without a horizon for this long, frames go on without its prior

PARAMETERS = NodeParameters('water_node', (
    Param('variant', 'improved', 'improved or faithful (the scene model as restated)',
          choices=('improved', 'faithful'), change=GUARDED),
    Param('grid_cols', 0, "cells across the model's grid; 0 = the preset's", low=0, high=1024,
          change=GUARDED),
    Param('grid_rows', 0, "cells down the model's grid; 0 = the preset's", low=0, high=1024,
          change=GUARDED),
    Param('edge_step_px', 8, 'column step of vision/water_edge, px', low=1, high=4096,
          change=GUARDED),
    Param('use_horizon', True, "the frame's horizon as a prior (matched by stamp)",
          change=GUARDED),
    Param('frame_buffer', 3, 'camera frames kept while waiting for their horizon', low=1,
          high=100, change=STARTUP),
    Param('stale_after_s', 2.0, 'no camera frame for this long: WARN, s',
          low=0.0, high=3600.0, low_open=True, change=LIVE),
))


def edge_to_polygon(result, header, step):
    """A PolygonStamped of the water edge (x = column, y = row, z = 0); empty if no water."""
    msg = PolygonStamped()
    msg.header = header
    msg.polygon.points = [Point32(x=float(c), y=float(r), z=0.0)
                          for c, r in result.edge_points(step)]
    return msg


class WaterNode(Node):
    """Publishes the free water of each camera frame: its mask and its edge.

    Topics
    ------
    camera/image_raw : sensor_msgs/Image, subscribed (IMAGE_QOS; rgb8, bgr8, rgba8, bgra8
        or mono8: grey and infrared frames work with intensity and position only).
    vision/horizon : geometry_msgs/PolygonStamped, subscribed (best effort, depth 10;
        matched to the frame by header stamp): the sea horizon, a prior of the model.
    vision/water_mask : sensor_msgs/Image, published (mono8, 255 = water, the camera
        frame's header; reliable, depth 5).
    vision/water_edge : geometry_msgs/PolygonStamped, published (the frame's header; one
        point [column, row] every ``edge_step_px`` columns and at the last one, the first
        row of free water, the image height where a column has none; empty when no water
        is found).
    /diagnostics : diagnostic_msgs/DiagnosticArray, ~1 Hz (frames, found, confidence,
        ms, warm start, frames without a horizon).

    Parameters
    ----------
    From ``PARAMETERS``; read only while running unless ``allow_runtime_changes``.

    variant : str ('improved')
        ``WaterParams`` preset: 'improved' or 'faithful' (the anchor's model as restated).
    grid_cols, grid_rows : int (0 = the preset's)
        Size of the model's grid (at least 8 each when set).
    edge_step_px : int (8)
        Column step of vision/water_edge.
    use_horizon : bool (true)
        Wait for each frame's horizon (up to ``frame_buffer`` frames) and use it as a prior;
        while no horizon has come for 2 s, frames are processed without it.
    frame_buffer : int (3)
        Camera frames kept while waiting for their horizon (read only).
    stale_after_s : float (2.0)
        No camera frame for this long: WARN (may change any time).

    Changing a model parameter rebuilds the model (its warm start starts afresh).  Bad
    frames are logged once per kind, counted and skipped.
    """

    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(PARAMETERS.node, **kwargs)
        self._settings = self.model = None
        self.errors = ErrorCounter()
        self.params = PARAMETERS.declare(self, apply=self._apply_parameters)
        self._apply_parameters(self.params, frozenset(self.params))
        self._buffer = self.params['frame_buffer']

        # A camera frame waits for its horizon, a horizon for its frame.
        self._matcher = StampMatcher({'frame': self._buffer, 'horizon': 4 * self._buffer})
        self._frames = self._matcher.stores['frame']
        self._horizons = self._matcher.stores['horizon']
        self._last_horizon_s = None
        self.frames = 0
        self.processed = 0
        self.found = 0
        self.without_horizon = 0
        self.unmatched = 0
        self._last = None
        self._last_ms = 0.0
        self._last_frame_s = None
        self._start_s = self._now_s()

        self._pub_mask = self.create_publisher(Image, topics.WATER_MASK, VISION_OUTPUT_QOS)
        self._pub_edge = self.create_publisher(PolygonStamped, topics.WATER_EDGE,
                                               VISION_OUTPUT_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(Image, topics.CAMERA_IMAGE, self.image_callback, IMAGE_QOS)
        self.create_subscription(PolygonStamped, topics.HORIZON, self.horizon_callback,
                                 TOLERANT_SUB_QOS)
        self.create_timer(1.0, self._diagnostics_callback)

    @staticmethod
    def _make_model(settings):
        overrides = {k: settings[k] for k in ('grid_cols', 'grid_rows') if settings[k] > 0}
        return WaterModel(WaterParams.preset(settings['variant'], **overrides))

    def _apply_parameters(self, values, changed):
        settings = {name: values[name] for name in ('variant', 'grid_cols', 'grid_rows')}
        # Build first (a grid under 8 cells raises ValueError, refusing the batch), then swap.
        model = self.model
        if settings != self._settings:
            model = self._make_model(settings)
        self._settings, self.model = settings, model
        self._step = values['edge_step_px']
        self._use_horizon = values['use_horizon']
        self._stale_after_s = values['stale_after_s']

    def _now_s(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _bad(self, kind, message):
        if self.errors.add(kind):
            self.get_logger().warning(f'{message} (logged once; counted in diagnostics)')

    def _horizon_alive(self):
        return self._last_horizon_s is not None and \
            self._now_s() - self._last_horizon_s <= HORIZON_STALE_S

    def image_callback(self, msg):
        """A camera frame: processed at once, or when its horizon arrives."""
        self.frames += 1
        self._last_frame_s = self._now_s()
        if not self._use_horizon or not self._horizon_alive():
            self._process(msg, None)
            return
        self._put('frame', msg)

    def horizon_callback(self, msg):
        """A horizon: the prior of the frame of the same stamp."""
        self._last_horizon_s = self._now_s()
        if not self._use_horizon:
            return
        self._put('horizon', msg)

    def _put(self, kind, msg):
        inputs, dropped = self._matcher.put(kind, msg)
        self.unmatched += dropped
        if inputs is not None:
            self._process(inputs['frame'], inputs['horizon'])

    def _process(self, msg, horizon_msg):
        try:
            image = image_to_array(msg)
        except ImageFormatError as exc:
            self._bad('bad_image', f'dropping camera frame: {exc}')
            return
        height, width = image.shape[:2]
        horizon = None
        if horizon_msg is not None:
            pts = [(float(p.x), float(p.y)) for p in horizon_msg.polygon.points
                   if math.isfinite(p.x) and math.isfinite(p.y)]
            horizon = horizon_from_points(pts, width, height)
        else:
            self.without_horizon += 1
        encoding = 'mono8' if image.ndim == 2 else msg.encoding
        t0 = time.perf_counter()
        try:
            result = self.model.segment(image, encoding=encoding, horizon=horizon)
        except ValueError as exc:
            self._bad('unusable_image', f'dropping camera frame: {exc}')
            return
        self._last_ms = (time.perf_counter() - t0) * 1e3
        self.processed += 1
        self.found += bool(result.found)
        self._last = result
        self._pub_mask.publish(array_to_image(result.mask, 'mono8', msg=Image(),
                                              header=msg.header))
        self._pub_edge.publish(edge_to_polygon(result, msg.header, self._step))

    def health(self, now_s=None):
        """The node's HealthReport (pure values, also used by tests)."""
        now_s = self._now_s() if now_s is None else now_s
        report = HealthReport(name='watercraft: water_node', hardware_id='vision')
        report.values.update({
            'frames': self.frames, 'processed': self.processed, 'found': self.found,
            'without_horizon': self.without_horizon, 'unmatched': self.unmatched,
            'variant': self.model.params.variant, 'ms_last': f'{self._last_ms:.1f}'})
        if self._last is not None:
            report.values['confidence'] = f'{self._last.confidence:.2f}'
            report.values['warm'] = 'yes' if self._last.warm else 'no'
            report.values['blobs'] = len(self._last.blobs)
        report_input_health(report, self.errors, now_s, self._last_frame_s, self._start_s,
                            self._stale_after_s, 'camera frame')
        if self._last is not None and not self._last.found:
            report.escalate(WARN, 'no water in the last frame')
        if report.level == OK:
            report.message = 'water found'
        return report

    def _diagnostics_callback(self):
        self._pub_diag.publish(to_diagnostic_array([self.health()],
                                                   self.get_clock().now().to_msg()))


main = node_main_for(WaterNode)
