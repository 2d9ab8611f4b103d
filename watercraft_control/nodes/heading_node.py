"""heading_node: the fluxgate compass over serial (NMEA 0183, see ``core.nmea``)."""

from collections import deque

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64

from watercraft_control.core import compass
from watercraft_control.core import nmea
from watercraft_control.core import serial_lines
from watercraft_msgs_py import topics
from watercraft_msgs_py.diagnostics import ERROR
from watercraft_msgs_py.diagnostics import HealthReport
from watercraft_msgs_py.diagnostics import OK
from watercraft_msgs_py.diagnostics import to_diagnostic_array
from watercraft_msgs_py.diagnostics import WARN
from watercraft_msgs_py.frames import yaw_to_quaternion
from watercraft_msgs_py.node_main import node_main_for
from watercraft_msgs_py.params import GUARDED
from watercraft_msgs_py.params import NodeParameters
from watercraft_msgs_py.params import Param
from watercraft_msgs_py.params import STARTUP
from watercraft_msgs_py.qos import RELIABLE_SENSOR_QOS

STALE = 'stale'        # a sentence older than timeout_s when its turn came: not published


def _reference_value(value):
    if value is True:
        return compass.TRUE
    if not isinstance(value, str):
        raise ValueError(f'heading_reference must be magnetic or true, not {value!r}')
    return compass.check_reference(value.strip().lower())


def _sentence_set(text):
    chosen = {part.strip().upper() for part in str(text).split(',') if part.strip()}
    unknown = chosen - set(nmea.SENTENCE_FIELDS)
    if unknown or not chosen:
        raise ValueError(f'sentences must be a comma-separated subset of '
                         f'{",".join(sorted(nmea.SENTENCE_FIELDS))}, not {text!r}')
    return frozenset(chosen)


PARAMETERS = NodeParameters('heading_node', (
    Param('port', '/dev/ttyUSB0', 'serial device of the compass (or a pty link)',
          change=STARTUP),
    Param('baud', 4800, 'baud rate, 8N1 (KVH 4800, HMR3000 19200)', low=50, high=4_000_000,
          change=STARTUP),
    Param('timeout_s', 1.5, 'a heading older than this is stale, in s',
          low=0.0, high=60.0, low_open=True, change=GUARDED),
    # `-p heading_reference:=true` and an unquoted `true` in YAML arrive as a bool, which
    # means 'true' here.
    Param('heading_reference', compass.MAGNETIC, 'magnetic or true', check=_reference_value,
          bool_as_text=True, change=GUARDED),
    Param('magnetic_variation_deg', 0.0,
          'variation, east positive, deg; used when the sentence has none',
          low=-180.0, high=180.0, change=GUARDED),
    Param('heading_stddev_deg', 1.0, 'heading standard deviation, deg', low=0.0, high=180.0,
          change=GUARDED),
    Param('frame_id', topics.FRAME_COMPASS, 'frame of compass/imu', change=GUARDED),
    Param('sentences', 'HDG,HDM,HDT',
          'comma-separated sentence types to publish (others ignored)', check=_sentence_set,
          change=GUARDED),
    Param('read_timeout_s', 0.1, 'serial read timeout, s', low=0.0, high=10.0, low_open=True,
          change=STARTUP),
    Param('reconnect_max_s', 1.0, 'longest wait between reopen attempts, s',
          low=0.0, high=3600.0, low_open=True, change=STARTUP),
))


class HeadingNode(Node):
    """Publishes the heading of an NMEA 0183 compass (HDG, HDM, HDT from any talker).

    A reader thread (``watercraft_control.core.serial_lines.SerialLineReader``) opens the port,
    frames and parses the sentences (``watercraft_control.core.nmea``) and hands each accepted
    one over through a guard condition, so the executor is never blocked by the serial
    line.  The node starts whether or not the device is there, attaches when it appears
    and reattaches, with backoff, after it is lost.

    Publishes
    ---------
    compass/heading_deg : std_msgs/Float64, RELIABLE_SENSOR_QOS
        Heading in degrees clockwise from north (magnetic or true, ``heading_reference``),
        in [0, 360); one message per valid sentence, none older than ``timeout_s``.
    compass/imu : sensor_msgs/Imu, RELIABLE_SENSOR_QOS
        Orientation = ENU yaw (pi/2 - heading) about z, frame ``frame_id``, stamped with
        the reception time; orientation covariance: yaw from ``heading_stddev_deg``, roll
        and pitch huge (not measured); angular velocity and linear acceleration unknown
        (covariance[0] = -1).
    /diagnostics : diagnostic_msgs/DiagnosticArray, ~1 Hz
        Device state (ERROR when absent or lost, naming the fault), sentence rate, age of
        the last sentence, counts of every kind of rejected input.

    Parameters
    ----------
    From ``PARAMETERS``; read only while running, but ``allow_runtime_changes`` lets the
    ones not marked read only below change.

    port : str ('/dev/ttyUSB0'), read only
    baud : int (4800), read only; 8N1
    timeout_s : float (1.5)
        A heading older than this is never published; no valid sentence for this long is
        an ERROR diagnostic.
    heading_reference : str ('magnetic')
        ``magnetic`` or ``true``.
    magnetic_variation_deg : float (0.0)
        East positive; used when the sentence carries no variation.
    heading_stddev_deg : float (1.0)
    frame_id : str ('compass')
    sentences : str ('HDG,HDM,HDT')
        Sentence types to publish; others are counted as ignored (a device that sends both
        HDG and HDT each cycle would otherwise publish twice per cycle).
    read_timeout_s : float (0.1), read only
    reconnect_max_s : float (1.0), read only: the longest wait between two attempts to open.
    """

    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(PARAMETERS.node, **kwargs)
        self.params = p = PARAMETERS.declare(self, apply=self._apply_parameters)
        self._port = p['port']
        self._baud = p['baud']
        self._filter = compass.HeadingFilter(p['timeout_s'])
        self._apply_parameters(p, frozenset(p))

        self._heading_pub = self.create_publisher(Float64, topics.HEADING_DEG, RELIABLE_SENSOR_QOS)
        self._imu_pub = self.create_publisher(Imu, topics.COMPASS_IMU, RELIABLE_SENSOR_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)

        self._rate = compass.RateMeter(window_s=5.0)
        self.published = 0
        self._stale_dropped = 0
        self._ignored = 0
        self._reported_rejects = {}
        self._state = None
        self._state_detail = ''
        self._last_fault = ''
        self._since_s = self._now_s()
        self._queue = deque(maxlen=1000)
        self._guard = self.create_guard_condition(self._drain_callback)
        self._decoder = nmea.HeadingDecoder(on_reject=self._reject)
        self._reader = serial_lines.SerialLineReader(
            serial_lines.serial_opener(self._port, self._baud, p['read_timeout_s']),
            on_line=self._sentence_received, on_state=self._state_changed,
            splitter=self._decoder, backoff_s=0.1,
            max_backoff_s=p['reconnect_max_s'], clock=self._now_s,
            name='heading-serial')
        self._diag_timer = self.create_timer(1.0, self._diagnostics_callback)
        self._reader.start()

    # -- parameters
    def _apply_parameters(self, values, changed):
        # Validated already (params.py): nothing here can fail half-way.
        self._reference = values['heading_reference']
        self._variation = values['magnetic_variation_deg']
        self._filter.timeout_s = values['timeout_s']
        self._stddev = values['heading_stddev_deg']
        self._frame_id = values['frame_id']
        self._sentences = values['sentences']

    # -- reader thread side (must not block)
    def _now_s(self):
        return self.get_clock().now().nanoseconds * 1e-9

    def _sentence_received(self, sentence, stamp_s):
        self._queue.append((sentence, stamp_s))
        self._guard.trigger()

    def _reject(self, kind, message):
        if self._decoder.counts.get(kind) == 1:
            self.get_logger().warning(f'rejected input ({kind}): {message}; counting further '
                                      'ones of this kind silently')

    def _state_changed(self, state, detail):
        self._state, self._state_detail = state, detail
        self._since_s = self._now_s()
        logger = self.get_logger()
        if state == serial_lines.OPEN:
            logger.info(f'compass port {self._port} open at {self._baud} baud')
        elif state == serial_lines.LOST:
            self._last_fault = detail
            logger.error(f'compass on {self._port} lost ({detail}); reconnecting')
        elif state == serial_lines.ABSENT:
            logger.warning(f'compass port {self._port} not available ({detail}); retrying')

    # -- executor side
    def _drain_callback(self):
        now_s = self._now_s()
        while self._queue:
            sentence, stamp_s = self._queue.popleft()
            if sentence.sentence_id not in self._sentences:
                self._ignored += 1
                continue
            if not self._filter.is_fresh(stamp_s, now_s):
                self._stale_dropped += 1
                continue
            self._publish(sentence, stamp_s)

    def _publish(self, sentence, stamp_s):
        heading = compass.corrected_heading_deg(sentence, self._reference, self._variation)
        stamp = Time(nanoseconds=int(round(stamp_s * 1e9)),
                     clock_type=self.get_clock().clock_type).to_msg()
        self._heading_pub.publish(Float64(data=heading))
        imu = Imu()
        imu.header.stamp = stamp
        imu.header.frame_id = self._frame_id
        x, y, z, w = yaw_to_quaternion(compass.enu_yaw_rad(heading))
        imu.orientation.x, imu.orientation.y = x, y
        imu.orientation.z, imu.orientation.w = z, w
        imu.orientation_covariance = compass.orientation_covariance(self._stddev)
        imu.angular_velocity_covariance[0] = -1.0
        imu.linear_acceleration_covariance[0] = -1.0
        self._imu_pub.publish(imu)
        self._filter.update(compass.HeadingFix(stamp_s, heading, sentence.sentence_id))
        self._rate.add(stamp_s)
        self.published += 1

    def health(self, now_s=None):
        """The node's HealthReport now (also what /diagnostics carries)."""
        now_s = self._now_s() if now_s is None else now_s
        counts = dict(self._decoder.counts)
        if self._stale_dropped:
            counts[STALE] = self._stale_dropped
        age = self._filter.age_s(now_s)
        report = HealthReport(name='watercraft: heading_node', hardware_id=self._port)
        report.values.update({
            'device_state': self._state or 'starting',
            'port': self._port,
            'baud': self._baud,
            'heading_reference': self._reference,
            'rate_hz': f'{self._rate.rate_hz(now_s):.2f}',
            'last_sentence_age_s': 'never' if age is None else f'{age:.3f}',
            'accepted': self._decoder.accepted,
            'published': self.published,
            'ignored': self._ignored,
            'opens': self._reader.opens,
            'losses': self._reader.losses,
            'last_fault': self._last_fault or 'none',
        })
        report.values.update({f'errors.{k}': v for k, v in sorted(counts.items())})
        state, detail = self._state, self._state_detail
        if state == serial_lines.OPEN:
            fix = self._filter.current(now_s)
            if fix is not None:
                report.message = f'heading {fix.heading_deg:.1f} deg ({self._reference})'
            elif now_s - self._since_s <= self._filter.timeout_s and age is None:
                report.escalate(WARN, 'port open, waiting for the first valid sentence')
            else:
                silent = now_s - self._since_s if age is None else age
                report.escalate(ERROR, f'no valid heading for {silent:.1f} s '
                                       f'(timeout {self._filter.timeout_s:g} s)')
        elif state == serial_lines.LOST or (self._last_fault and state == serial_lines.ABSENT):
            report.escalate(ERROR, f'device lost ({self._last_fault}); reconnecting'
                                   + (f': {detail}' if state == serial_lines.ABSENT else ''))
        elif state == serial_lines.ABSENT:
            report.escalate(ERROR, f'device absent ({detail}); retrying')
        else:
            report.escalate(WARN, f'device {state or "starting"}')
        new = {k: v - self._reported_rejects.get(k, 0) for k, v in counts.items()
               if v > self._reported_rejects.get(k, 0)}
        if new:
            text = 'rejected input: ' + ', '.join(f'{k} +{v}' for k, v in sorted(new.items()))
            if report.level == OK:
                report.escalate(WARN, text)
            else:
                # Open but nothing valid while input is rejected: say what arrives (binary
                # and garbage at every sentence usually mean a wrong baud rate).
                report.message = f'{report.message}; {text}'
        return report, counts

    def _diagnostics_callback(self):
        report, counts = self.health()
        self._reported_rejects = counts
        self._diag_pub.publish(to_diagnostic_array([report], self.get_clock().now().to_msg()))

    # -- shutdown
    def on_shutdown(self):
        """Stop the reader thread and close the port."""
        self._reader.stop()

    def destroy_node(self):
        self._reader.stop()
        return super().destroy_node()


main = node_main_for(HeadingNode)
