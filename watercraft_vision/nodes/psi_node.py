"""psi_node: the pseudo spectra image of every camera frame (thin ROS glue over psi.py)."""

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import Image

from watercraft_msgs_py import topics
from watercraft_msgs_py.diagnostics import ErrorCounter
from watercraft_msgs_py.diagnostics import HealthReport
from watercraft_msgs_py.diagnostics import OK
from watercraft_msgs_py.diagnostics import report_input_health
from watercraft_msgs_py.diagnostics import to_diagnostic_array
from watercraft_msgs_py.image import array_to_image
from watercraft_msgs_py.image import image_to_array
from watercraft_msgs_py.image import ImageFormatError
from watercraft_msgs_py.node_main import node_main_for
from watercraft_msgs_py.params import GUARDED
from watercraft_msgs_py.params import LIVE
from watercraft_msgs_py.params import NodeParameters
from watercraft_msgs_py.params import Param
from watercraft_msgs_py.qos import IMAGE_QOS
from watercraft_msgs_py.qos import PSI_QOS
from watercraft_vision.core import psi


def _wavelength_value(value):
    """Validate a wavelength parameter: 0 (automatic) or a basis wavelength."""
    value = float(value)
    if value != 0.0:
        psi.psi_vector(value)      # raises ValueError for a non-basis wavelength
    return value


PARAMETERS = NodeParameters('psi_node', (
    Param('wavelength_nm', psi.DEFAULT_WAVELENGTH_NM,
          'PSI wavelength in nm (400..695 in 5 nm steps); 0 = automatic',
          low=0.0, high=695.0, check=_wavelength_value, change=GUARDED),
    Param('auto_interval_s', 10.0, 'automatic wavelength: choose again after this many seconds',
          low=0.0, high=3600.0, low_open=True, change=GUARDED),
    Param('stale_after_s', 2.0, 'no camera frame for this long: WARN, s',
          low=0.0, high=3600.0, low_open=True, change=LIVE),
))


class PsiNode(Node):
    """Publishes the mono8 pseudo spectra image (PSI) of the camera image.

    Topics
    ------
    camera/image_raw : sensor_msgs/Image, subscribed (IMAGE_QOS: best effort, depth 1);
        rgb8, bgr8, rgba8, bgra8 or mono8 (mono8 passes through unchanged).
    vision/psi : sensor_msgs/Image, published (mono8, same header; reliable, depth 1).
    /diagnostics : diagnostic_msgs/DiagnosticArray, ~1 Hz.

    Parameters
    ----------
    From ``PARAMETERS``; read only while running unless ``allow_runtime_changes``.

    wavelength_nm : float (415.0)
        PSI wavelength, a basis wavelength 400 to 695 nm in 5 nm steps; 0 = automatic
        (chosen from a colour frame by ``psi.auto_wavelength`` at start and every
        ``auto_interval_s``).
    auto_interval_s : float (10.0)
        How often the automatic wavelength is chosen again, s.
    stale_after_s : float (2.0)
        No frame for this long: WARN in diagnostics (may change any time).

    Bad images (unknown encoding, wrong size) are logged once per kind, counted in the
    diagnostics and skipped.
    """

    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(PARAMETERS.node, **kwargs)
        self.params = PARAMETERS.declare(self, apply=self._apply_parameters)
        self._apply_parameters(self.params, frozenset(self.params))

        self._auto_nm = psi.DEFAULT_WAVELENGTH_NM
        self._auto_at_s = None
        self.frames_in = 0
        self.frames_out = 0
        self.errors = ErrorCounter()
        self._last_frame_s = None
        self._start_s = self._now_s()

        self._pub = self.create_publisher(Image, topics.PSI, PSI_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(Image, topics.CAMERA_IMAGE, self.image_callback, IMAGE_QOS)
        self.create_timer(1.0, self._diagnostics_callback)

    def _apply_parameters(self, values, changed):
        # Validated already (params.py): nothing here can fail half-way.
        self._wavelength = values['wavelength_nm']
        self._auto_interval_s = values['auto_interval_s']
        self._stale_after_s = values['stale_after_s']
        if 'wavelength_nm' in changed:
            self._auto_at_s = None

    def _now_s(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _bad(self, kind, message):
        if self.errors.add(kind):
            self.get_logger().warning(f'{message}; counting further ones of this kind '
                                      'silently')

    def _current_wavelength(self, array, encoding, now_s):
        if self._wavelength != 0.0:
            return self._wavelength
        if encoding not in psi.GREY_ENCODINGS and (
                self._auto_at_s is None or now_s - self._auto_at_s >= self._auto_interval_s):
            chosen = psi.auto_wavelength(array, encoding)
            if chosen != self._auto_nm or self._auto_at_s is None:
                self.get_logger().info(f'automatic PSI wavelength: {chosen:.0f} nm')
            self._auto_nm, self._auto_at_s = chosen, now_s
        return self._auto_nm

    def image_callback(self, msg):
        """Convert one camera frame; bad frames are counted and skipped."""
        self.frames_in += 1
        now_s = self._now_s()
        self._last_frame_s = now_s
        try:
            array = image_to_array(msg)
            grey = psi.grey_for_vision(array, msg.encoding,
                                       self._current_wavelength(array, msg.encoding, now_s)
                                       or psi.DEFAULT_WAVELENGTH_NM)
            out = array_to_image(grey, 'mono8', header=msg.header)
        except ImageFormatError as exc:
            self._bad('bad_image', f'dropping camera frame: {exc}')
            return
        except ValueError as exc:
            self._bad('unsupported_image', f'dropping camera frame: {exc}')
            return
        self._pub.publish(out)
        self.frames_out += 1

    def health(self, now_s=None):
        """The node's HealthReport (pure values, also used by tests)."""
        now_s = self._now_s() if now_s is None else now_s
        report = HealthReport(name='watercraft: psi_node', hardware_id='camera')
        wavelength = self._wavelength or self._auto_nm
        report.values.update({
            'frames_in': self.frames_in, 'frames_out': self.frames_out,
            'wavelength_nm': f'{wavelength:.0f}',
            'automatic': str(self._wavelength == 0.0).lower(),
            'errors': self.errors.total})
        report_input_health(report, self.errors, now_s, self._last_frame_s, self._start_s,
                            self._stale_after_s, 'camera frame')
        if report.level == OK:
            report.message = 'converting'
        return report

    def _diagnostics_callback(self):
        self._diag_pub.publish(to_diagnostic_array([self.health()],
                                                   self.get_clock().now().to_msg()))


main = node_main_for(PsiNode)
