"""horizon_node: the horizon in every PSI frame (thin ROS glue over horizon.py)."""

import math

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
from watercraft_msgs_py.image import image_to_array
from watercraft_msgs_py.image import ImageFormatError
from watercraft_msgs_py.node_main import node_main_for
from watercraft_msgs_py.params import GUARDED
from watercraft_msgs_py.params import LIVE
from watercraft_msgs_py.params import NodeParameters
from watercraft_msgs_py.params import Param
from watercraft_msgs_py.qos import IMAGE_QOS
from watercraft_msgs_py.qos import VISION_OUTPUT_QOS
from watercraft_vision.core.horizon import HorizonDetector
from watercraft_vision.core.horizon import HorizonParams
from watercraft_vision.core.horizon import VARIANTS

PARAMETERS = NodeParameters('horizon_node', (
    Param('blur_sigma', 1.0, 'Gaussian standard deviation before Sobel, px',
          low=0.0, high=50.0, low_open=True, change=GUARDED),
    Param('candidates', 10, 'candidates scored per frame', low=1, high=1000, change=GUARDED),
    Param('variant', 'improved', 'improved or faithful (Algorithm 2 as written)',
          choices=tuple(VARIANTS), change=GUARDED),
    Param('temporal', True, 'use the previous horizon as a prior (improved)', change=GUARDED),
    Param('stale_after_s', 2.0, 'no PSI frame for this long: WARN, s',
          low=0.0, high=3600.0, low_open=True, change=LIVE),
))


def horizon_to_polygon(result, header):
    """A PolygonStamped of the horizon's points (x = column, y = row, z = 0); empty if none."""
    msg = PolygonStamped()
    msg.header = header
    if result.found:
        msg.polygon.points = [Point32(x=float(x), y=float(y), z=0.0)
                              for x, y in result.points]
    return msg


class HorizonNode(Node):
    """Publishes the horizon found in the PSI as image points.

    Topics
    ------
    vision/psi : sensor_msgs/Image, subscribed (mono8; IMAGE_QOS: best effort, depth 1).
    vision/horizon : geometry_msgs/PolygonStamped, published (header of the PSI frame; the
        horizon left to right across the image width, x = column, y = row, z = 0; an empty
        polygon when none is found; reliable, depth 5).
    /diagnostics : diagnostic_msgs/DiagnosticArray, ~1 Hz (found share, confidence, roll).

    Parameters
    ----------
    From ``PARAMETERS``; read only while running unless ``allow_runtime_changes``.

    blur_sigma : float (1.0)
        Gaussian standard deviation before the gradient, px.
    candidates : int (10)
        Candidates scored per frame.
    variant : str ('improved')
        'improved' or 'faithful' (Algorithm 2 as written).
    temporal : bool (true)
        Use the previous frame's horizon as a prior (improved variant).
    stale_after_s : float (2.0)
        No PSI frame for this long: WARN (may change any time).

    Changing a parameter rebuilds the detector (its temporal state starts afresh).  Bad
    frames (not mono8, too small) are logged once per kind, counted and skipped.
    """

    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(PARAMETERS.node, **kwargs)
        self._settings = self._stale_after_s = self.detector = None
        self.params = PARAMETERS.declare(self, apply=self._apply_parameters)
        self._apply_parameters(self.params, frozenset(self.params))

        self.frames = 0
        self.found = 0
        self.errors = ErrorCounter()
        self._last = None
        self._last_frame_s = None
        self._start_s = self._now_s()

        self._pub = self.create_publisher(PolygonStamped, topics.HORIZON, VISION_OUTPUT_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(Image, topics.PSI, self.psi_callback, IMAGE_QOS)
        self.create_timer(1.0, self._diagnostics_callback)

    @staticmethod
    def _make_detector(settings):
        variant = str(settings['variant'])
        if variant not in VARIANTS:
            raise ValueError(f'variant must be one of {", ".join(VARIANTS)}, got {variant!r}')
        return HorizonDetector(HorizonParams.preset(
            variant, blur_sigma=float(settings['blur_sigma']),
            candidates=int(settings['candidates']), temporal=bool(settings['temporal'])))

    def _apply_parameters(self, values, changed):
        settings = {name: values[name]
                    for name in ('blur_sigma', 'candidates', 'variant', 'temporal')}
        # Build first (may raise ValueError, refusing the batch), then swap.
        detector = self.detector
        if settings != self._settings:
            detector = self._make_detector(settings)
        self._settings, self.detector = settings, detector
        self._stale_after_s = values['stale_after_s']

    def _now_s(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _bad(self, kind, message):
        if self.errors.add(kind):
            self.get_logger().warning(f'{message}; counting further ones of this kind '
                                      'silently')

    def psi_callback(self, msg):
        """Detect and publish the horizon of one PSI frame."""
        self.frames += 1
        self._last_frame_s = self._now_s()
        if msg.encoding not in ('mono8', '8UC1'):
            self._bad('bad_encoding', f'dropping PSI frame: encoding {msg.encoding!r} is not '
                                      'mono8')
            return
        try:
            grey = image_to_array(msg)
            result = self.detector.detect(grey)
        except ImageFormatError as exc:
            self._bad('bad_image', f'dropping PSI frame: {exc}')
            return
        except ValueError as exc:
            self._bad('unusable_image', f'dropping PSI frame: {exc}')
            return
        self.found += bool(result.found)
        self._last = result
        self._pub.publish(horizon_to_polygon(result, msg.header))

    def health(self, now_s=None):
        """The node's HealthReport (pure values, also used by tests)."""
        now_s = self._now_s() if now_s is None else now_s
        report = HealthReport(name='watercraft: horizon_node', hardware_id='vision')
        report.values.update({'frames': self.frames, 'found': self.found,
                              'variant': self._settings['variant'],
                              'errors': self.errors.total})
        if self._last is not None and self._last.found:
            report.values['confidence'] = f'{self._last.confidence:.2f}'
            report.values['roll_deg'] = f'{-math.degrees(self._last.angle_rad):.2f}'
        report_input_health(report, self.errors, now_s, self._last_frame_s, self._start_s,
                            self._stale_after_s, 'PSI frame')
        if self._last is not None and not self._last.found:
            report.escalate(WARN, 'no horizon in the last frame')
        if report.level == OK:
            report.message = 'tracking the horizon'
        return report

    def _diagnostics_callback(self):
        self._diag_pub.publish(to_diagnostic_array([self.health()],
                                                   self.get_clock().now().to_msg()))


main = node_main_for(HorizonNode)
