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
from rcl_interfaces.msg import ParameterDescriptor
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
from watercraft_msgs_py.image import ImageFormatError
from watercraft_msgs_py.image import image_to_array
from watercraft_msgs_py.image import to_rgb
from watercraft_msgs_py.node_main import node_main_for
from watercraft_msgs_py.qos import IMAGE_QOS

DEFAULTS = {
    'port': DEFAULT_VIDEO_PORT,
    'bind_address': '0.0.0.0',
    'key_file': DEFAULT_KEY_FILE,
    'image_topic': topics.OVERLAY,
    'rate_hz': 5.0,
    'jpeg_quality': 70,
    'max_width': 640,
    'diagnostics_period_s': 1.0,
}

DESCRIPTIONS = {
    'port': 'TCP port of the read-only view stream',
    'bind_address': 'local address to bind (0.0.0.0 = every interface of the boat)',
    'key_file': 'the shore link passphrase file (mode 0600): clients must prove it',
    'image_topic': 'the picture to send (bgr8/rgb8/mono8 Image; default the overlay)',
    'rate_hz': 'at most this many pictures per second',
    'jpeg_quality': 'JPEG quality 1..100',
    'max_width': 'pictures wider than this are scaled down (pixels)',
    'diagnostics_period_s': 'period of the diagnostics summary to the shore (s)',
}


class ViewStreamNode(Node):
    """The boat's view for the shore console.

    Subscribes
        ``vision/overlay`` (``image_topic``; sensor_msgs/Image), IMAGE_QOS (best effort,
        depth 1); ``/diagnostics`` (diagnostic_msgs/DiagnosticArray), depth 50.
    Publishes
        ``/diagnostics``: its own health (clients, frames sent and dropped, refusals).
    Parameters
        See ``DEFAULTS`` / ``DESCRIPTIONS`` (read at start).
    """

    def __init__(self, **kwargs):
        super().__init__('view_stream_node', **kwargs)
        for name, default in DEFAULTS.items():
            self.declare_parameter(name, default, ParameterDescriptor(
                description=DESCRIPTIONS[name], read_only=True))
        p = {name: self.get_parameter(name).value for name in DEFAULTS}
        self.params = p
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
