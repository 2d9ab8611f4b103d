"""view_stream_node: the boat's picture and diagnostics for the shore console, read-only.

Serves ``watercraft_control.core.link.view_stream`` on TCP: the overlay image as JPEG at
``rate_hz`` (latest only: a slow link drops frames, it never queues them) and a summary of
``/diagnostics`` once a second, to shore clients that prove the shore link's key.  Nothing
received on this port can command the boat.  Encoding is skipped while no client is
connected, so the stream costs the boat nothing when nobody watches.
"""

import json
import time

import cv2
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import Image

from watercraft_control.core.link.keys import DEFAULT_KEY_FILE
from watercraft_control.core.link.keys import KeyFileError
from watercraft_control.core.link.keys import load_key
from watercraft_control.core.link.view_stream import DEFAULT_VIDEO_PORT
from watercraft_control.core.link.view_stream import KIND_DIAGNOSTICS
from watercraft_control.core.link.view_stream import VideoServer
from watercraft_msgs_py import topics
from watercraft_msgs_py.diagnostics import ERROR
from watercraft_msgs_py.diagnostics import ErrorCounter
from watercraft_msgs_py.diagnostics import HealthReport
from watercraft_msgs_py.diagnostics import LEVEL_NAMES
from watercraft_msgs_py.diagnostics import to_diagnostic_array
from watercraft_msgs_py.image import image_to_array
from watercraft_msgs_py.image import ImageFormatError
from watercraft_msgs_py.image import to_rgb
from watercraft_msgs_py.node_main import node_main_for
from watercraft_msgs_py.params import NodeParameters
from watercraft_msgs_py.params import Param
from watercraft_msgs_py.params import STARTUP
from watercraft_msgs_py.qos import IMAGE_QOS

# The socket, the key and the encoder settings are made once at start: all read only.
PARAMETERS = NodeParameters('view_stream_node', (
    Param('port', DEFAULT_VIDEO_PORT, 'TCP port of the read-only view stream', low=1,
          high=65535, change=STARTUP),
    Param('bind_address', '0.0.0.0', 'local address to bind (0.0.0.0 = every interface of '
          'the boat)', change=STARTUP),
    Param('key_file', DEFAULT_KEY_FILE, 'the shore link passphrase file (mode 0600): clients '
          'must prove it', change=STARTUP),
    Param('image_topic', topics.OVERLAY, 'the picture to send (bgr8/rgb8/mono8 Image; '
          'default the overlay)', change=STARTUP),
    Param('rate_hz', 5.0, 'at most this many pictures per second', low=0.1, high=60.0,
          change=STARTUP),
    Param('jpeg_quality', 70, 'JPEG quality', low=1, high=100, change=STARTUP),
    Param('max_width', 640, 'pictures wider than this are scaled down (pixels)', low=16,
          high=8192, change=STARTUP),
    Param('diagnostics_period_s', 1.0, 'period of the diagnostics summary to the shore (s)',
          low=0.0, high=60.0, low_open=True, change=STARTUP),
))


class ViewStreamNode(Node):
    """The boat's view for the shore console.

    Subscribes
        ``vision/overlay`` (``image_topic``; sensor_msgs/Image), IMAGE_QOS (best effort,
        depth 1); ``/diagnostics`` (diagnostic_msgs/DiagnosticArray), depth 50.
    Publishes
        ``/diagnostics``: its own health (clients, frames sent and dropped, refusals).
    Parameters
        See ``PARAMETERS`` (all read only): ``port`` (14560), ``bind_address``,
        ``key_file``, ``image_topic`` (vision/overlay), ``rate_hz`` (5), ``jpeg_quality``
        (70), ``max_width`` (640), ``diagnostics_period_s``.
    """

    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(PARAMETERS.node, **kwargs)
        self.params = p = PARAMETERS.declare(self)
        self.errors = ErrorCounter()
        self.error = ''
        self.server = None
        self._statuses = {}                   # name -> (level, message, monotonic s)
        self._last_sent_s = 0.0
        self._min_period_s = 1.0 / max(0.1, float(p['rate_hz']))
        self.frames_in = 0
        self.frames_encoded = 0
        try:
            key = load_key(p['key_file'])
            self.server = VideoServer(key.secret, (p['bind_address'], int(p['port']))).start()
            self.get_logger().info(
                f'view stream on TCP {p["bind_address"]}:{self.server.address[1]} '
                f'(key {key.fingerprint}, {p["rate_hz"]:g} frames/s at most)')
        except (KeyFileError, OSError, ValueError) as exc:
            self.error = f'no view stream: {exc}'
            self.get_logger().error(self.error)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(Image, p['image_topic'], self._image, IMAGE_QOS)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._diagnostics, 50)
        self.create_timer(float(p['diagnostics_period_s']), self._send_diagnostics)

    def _image(self, msg):
        self.frames_in += 1
        if self.server is None or self.server.clients() == 0:
            return
        now = time.monotonic()
        if now - self._last_sent_s < self._min_period_s:
            return
        try:
            rgb = to_rgb(image_to_array(msg), msg.encoding)
        except ImageFormatError as exc:
            if self.errors.add('bad_image'):
                self.get_logger().warning(f'image skipped: {exc}')
            return
        width = int(self.params['max_width'])
        if rgb.shape[1] > width > 0:
            height = max(1, round(rgb.shape[0] * width / rgb.shape[1]))
            rgb = cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA)
        ok, jpeg = cv2.imencode('.jpg', cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR) if rgb.ndim == 3
                                else rgb, [cv2.IMWRITE_JPEG_QUALITY, int(self.params[
                                    'jpeg_quality'])])
        if not ok:
            self.errors.add('encode')
            return
        self._last_sent_s = now
        self.frames_encoded += 1
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        self.server.offer(jpeg.tobytes(), stamp)

    def _diagnostics(self, msg):
        now = time.monotonic()
        for status in msg.status:
            if self.get_name() in status.name:
                continue
            self._statuses[status.name] = (int.from_bytes(status.level, 'little')
                                           if isinstance(status.level, bytes)
                                           else int(status.level), status.message, now)

    def _send_diagnostics(self):
        now = time.monotonic()
        if self.server is not None and self.server.clients():
            summary = {'statuses': [
                {'name': name, 'level': LEVEL_NAMES.get(level, str(level)), 'message': text,
                 'age_s': round(now - seen, 2)}
                for name, (level, text, seen) in sorted(self._statuses.items())]}
            self.server.offer(json.dumps(summary).encode('utf-8'), time.time(),
                              KIND_DIAGNOSTICS)
        self._publish_own(now)

    def _publish_own(self, now):
        report = HealthReport(f'watercraft: {self.get_name()}')
        if self.error:
            report.escalate(ERROR, self.error)
        server = self.server
        report.values.update({
            'clients': str(server.clients() if server else 0),
            'frames_in': str(self.frames_in),
            'frames_encoded': str(self.frames_encoded),
            'refused_connections': str(server.refused if server else 0),
        })
        report.values.update(self.errors.as_values())
        self.diag_pub.publish(to_diagnostic_array([report], self.get_clock().now().to_msg()))

    def on_shutdown(self):
        if self.server is not None:
            self.server.stop()
            self.server = None


main = node_main_for(ViewStreamNode)
