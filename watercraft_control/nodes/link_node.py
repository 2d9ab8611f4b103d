"""link_node: the boat's end of the signed MAVLink 2 shore link (UDP), on the boat's graph.

Thin glue around ``watercraft_control.core.link`` (signing, protocol, telemetry).  Every
frame from the LAN is verified before anything reads it; only a signed ground-station
heartbeat becomes ``safety/heartbeat``, only a signed arm command calls ``safety/rearm``,
only signed MANUAL_CONTROL becomes ``cmd_vel`` (through the neutral-first gate).  Run:
``link_node --ros-args -p key_file:=~/.config/watercraft/shore_link.key``.
"""

import os
import select
import socket
import struct
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PolygonStamped
from geometry_msgs.msg import Twist
from pymavlink.dialects.v20 import common as mavlink
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Bool
from std_msgs.msg import Float64
from std_msgs.msg import Header
from std_msgs.msg import Int8MultiArray
from std_srvs.srv import Trigger

from watercraft_control.core.link.boat import BoatLinkConfig
from watercraft_control.core.link.boat import BoatProtocol
from watercraft_control.core.link.boat import DriveCommand
from watercraft_control.core.link.boat import KillRequest
from watercraft_control.core.link.boat import RearmRequest
from watercraft_control.core.link.boat import RelayReport
from watercraft_control.core.link.boat import Reply
from watercraft_control.core.link.boat import ShoreHeartbeat
from watercraft_control.core.link.keys import DEFAULT_KEY_FILE
from watercraft_control.core.link.keys import KeyFileError
from watercraft_control.core.link.keys import load_key
from watercraft_control.core.link.shore_view import ARMED_TEXT
from watercraft_control.core.link.shore_view import BLOCKED_PREFIX
from watercraft_control.core.link.shore_view import KILLED_PREFIX
from watercraft_control.core.link.signing import SignedLink
from watercraft_control.core.link.signing import TimestampStore
from watercraft_control.core.link.telemetry import BoatStatus
from watercraft_control.core.link.telemetry import horizon_attitude
from watercraft_control.core.link.telemetry import scan_to_sectors
from watercraft_control.core.link.telemetry import telemetry_messages
from watercraft_control.nodes.safety_node import heartbeat_qos
from watercraft_msgs_py import topics
from watercraft_msgs_py.diagnostics import ERROR
from watercraft_msgs_py.diagnostics import ErrorCounter
from watercraft_msgs_py.diagnostics import HealthReport
from watercraft_msgs_py.diagnostics import to_diagnostic_array
from watercraft_msgs_py.diagnostics import WARN
from watercraft_msgs_py.node_main import node_main_for
from watercraft_msgs_py.params import NodeParameters
from watercraft_msgs_py.params import Param
from watercraft_msgs_py.params import STARTUP
from watercraft_msgs_py.qos import CAMERA_INFO_SUB_QOS
from watercraft_msgs_py.qos import COMMAND_QOS
from watercraft_msgs_py.qos import LATCHED_QOS
from watercraft_msgs_py.qos import TOLERANT_SUB_QOS

STATUS_REPEAT_S = 3.0


def parse_peers(text):
    """``'10.0.0.2:14550, shore:14551'`` -> ``[('10.0.0.2', 14550), ('shore', 14551)]``."""
    peers = []
    for item in filter(None, (part.strip() for part in str(text).split(','))):
        host, _, port = item.rpartition(':')
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f'peer {item!r} is not host:port')
        peers.append((host, int(port)))
    return peers


def _check_peers(text):
    parse_peers(text)
    return text


# Everything here is built once at start (the socket, the key, the timers) and decides who
# may command the boat: all read only.
PARAMETERS = NodeParameters('link_node', (
    Param('port', 14550, 'UDP port the boat listens on for the shore (MAVLink 2, signed)',
          low=1, high=65535, change=STARTUP),
    Param('bind_address', '0.0.0.0', 'local address to bind (0.0.0.0 = every interface of '
          'the boat)', change=STARTUP),
    Param('peers', '', 'comma-separated host:port the telemetry always goes to (e.g. a ground '
          'station listening on 14550); senders of signed frames are added by themselves',
          check=_check_peers, change=STARTUP),
    Param('key_file', DEFAULT_KEY_FILE, 'the shared passphrase file (mode 0600; `watercraft '
          'shore keygen`)', change=STARTUP),
    Param('timestamp_file', '', 'where the signing timestamps persist; empty = key_file + '
          '".timestamps"', change=STARTUP),
    Param('system_id', 1, "the boat's MAVLink system id", low=1, high=255, change=STARTUP),
    Param('link_id', 0, "the boat's MAVLink signing link id", low=0, high=255,
          change=STARTUP),
    Param('max_delay_s', 1.0, 'a frame held back longer than this beyond the best transit '
          'time of its stream is stale (s)', low=0.0, high=60.0, low_open=True,
          change=STARTUP),
    Param('peer_timeout_s', 5.0, 'a sender that sent no signed frame for this long gets no '
          'telemetry (s)', low=0.0, high=3600.0, low_open=True, change=STARTUP),
    Param('telemetry_period_s', 0.2, 'period of HEARTBEAT, SYS_STATUS, ATTITUDE, VFR_HUD, '
          'detents, OBSTACLE_DISTANCE to the shore (s)', low=0.0, high=10.0, low_open=True,
          change=STARTUP),
    Param('heartbeat_deadline_s', 0.5, 'deadline offered on safety/heartbeat (s; at most '
          'safety_node heartbeat_timeout_s)', low=0.0, high=60.0, low_open=True,
          change=STARTUP),
    Param('max_surge_speed', 1.5, 'cmd_vel linear.x (m/s) of a full MANUAL_CONTROL x (as '
          'thrust_node)', low=0.0, high=20.0, low_open=True, change=STARTUP),
    Param('max_yaw_rate', 0.6, 'cmd_vel angular.z (rad/s) of a full MANUAL_CONTROL r (as '
          'thrust_node)', low=0.0, high=10.0, low_open=True, change=STARTUP),
    Param('neutral_band', 0.05, 'MANUAL_CONTROL within this fraction of full scale is '
          'neutral', low=0.0, high=0.5, change=STARTUP),
    Param('safety_diagnostic_name', 'safety_node', 'substring of the safety node status name '
          'on /diagnostics', change=STARTUP),
    Param('diagnostics_period_s', 1.0, 'period of the diagnostics on /diagnostics (s)',
          low=0.0, high=60.0, low_open=True, change=STARTUP),
))


class LinkNode(Node):
    """The boat's MAVLink vehicle: shore inputs onto the graph, the boat's state to the shore.

    Publishes
        ``safety/heartbeat`` (std_msgs/Header, one per signed GCS HEARTBEAT; reliable,
        depth 1, deadline ``heartbeat_deadline_s``); ``safety/relay_input`` (std_msgs/Bool;
        LATCHED_QOS) when the shore reports its relay; ``cmd_vel`` (geometry_msgs/Twist;
        COMMAND_QOS) per signed MANUAL_CONTROL, held at zero by the neutral-first rule;
        ``/diagnostics`` (frames accepted and refused by reason, peers, requests).
    Subscribes
        ``safety/kill``, ``compass/heading_deg``, ``vision/horizon``, ``camera/camera_info``,
        ``thrust/detents``, ``vision/obstacle_scan``, ``/diagnostics`` (the safety node's
        kill causes and re-arm blockers, sent on as STATUSTEXT).
    Calls
        ``safety/rearm`` on a signed arm command (COMMAND_ACK and STATUSTEXT answer it);
        ``safety/trigger_kill`` on a signed disarm or termination.
    Parameters
        See ``PARAMETERS`` (all read only): ``port`` (14550), ``bind_address``, ``peers``,
        ``key_file``, ``timestamp_file``, ``system_id`` (1), ``link_id``, ``max_delay_s``,
        ``peer_timeout_s``, ``telemetry_period_s``, ``heartbeat_deadline_s``,
        ``max_surge_speed``, ``max_yaw_rate``, ``neutral_band``, ``safety_diagnostic_name``,
        ``diagnostics_period_s``.
    """

    PARAMETERS = PARAMETERS

    def __init__(self, **kwargs):
        super().__init__(PARAMETERS.node, **kwargs)
        self.params = p = PARAMETERS.declare(self)
        self.errors = ErrorCounter()
        self._lock = threading.RLock()
        self.status = BoatStatus()
        self._fy_cy = None
        self._peers = {}                # address -> last signed frame (monotonic s)
        self._started_s = time.monotonic()
        self.requests = {'rearm': 0, 'rearm_refused': 0, 'kill': 0, 'drive': 0,
                         'heartbeats': 0, 'relay': 0}
        self._rearm_in_flight = None
        self._safety_causes = None
        self._safety_blockers = None
        self._texts_sent_s = -float('inf')
        self.link = None
        self.sock = None
        self.error = ''

        self.fixed_peers = parse_peers(p['peers'])
        try:
            key = load_key(p['key_file'])
            stamps = p['timestamp_file'] or os.path.expanduser(p['key_file']) + '.timestamps'
            self.link = SignedLink(key, p['system_id'], mavlink.MAV_COMP_ID_AUTOPILOT1,
                                   link_id=p['link_id'], store=TimestampStore(stamps),
                                   max_delay_s=p['max_delay_s'])
            self.protocol = BoatProtocol(self.link.mav, BoatLinkConfig(
                system_id=p['system_id'], neutral_band=p['neutral_band']))
        except (KeyFileError, ValueError) as exc:
            self._fail(f'no shore link: {exc}')

        self.heartbeat_pub = self.create_publisher(
            Header, topics.SAFETY_HEARTBEAT, heartbeat_qos(p['heartbeat_deadline_s']))
        self.relay_pub = self.create_publisher(Bool, topics.SAFETY_RELAY_INPUT, LATCHED_QOS)
        self.cmd_pub = self.create_publisher(Twist, topics.CMD_VEL, COMMAND_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.rearm_client = self.create_client(Trigger, topics.SAFETY_REARM)
        self.kill_client = self.create_client(Trigger, topics.SAFETY_TRIGGER_KILL)
        self.create_subscription(Bool, topics.SAFETY_KILL, self._kill_state, LATCHED_QOS)
        self.create_subscription(Float64, topics.HEADING_DEG, self._heading, TOLERANT_SUB_QOS)
        self.create_subscription(PolygonStamped, topics.HORIZON, self._horizon,
                                 TOLERANT_SUB_QOS)
        self.create_subscription(CameraInfo, topics.CAMERA_INFO, self._camera_info,
                                 CAMERA_INFO_SUB_QOS)
        self.create_subscription(Int8MultiArray, topics.THRUST_DETENTS, self._detents,
                                 TOLERANT_SUB_QOS)
        self.create_subscription(LaserScan, topics.OBSTACLE_SCAN, self._scan, TOLERANT_SUB_QOS)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._diagnostics, 10)
        self.create_timer(p['telemetry_period_s'], self._telemetry)
        self.create_timer(p['diagnostics_period_s'], self._publish_diagnostics)

        self._running = threading.Event()
        self._thread = None
        if self.link is not None:
            try:
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sock.bind((p['bind_address'], p['port']))
                self.sock = sock
            except OSError as exc:
                self._fail(f'cannot bind UDP {p["bind_address"]}:{p["port"]}: {exc.strerror}')
        if self.sock is not None:
            self._running.set()
            self._thread = threading.Thread(target=self._receive_loop, name='link-rx',
                                            daemon=True)
            self._thread.start()
            self.get_logger().info(
                f'shore link on UDP {p["bind_address"]}:{self.sock.getsockname()[1]}, system '
                f'id {p["system_id"]}, key {key.fingerprint}; only signed frames are read')

    def _fail(self, message):
        self.error = message
        self.errors.add('configuration')
        self.get_logger().error(message + ' (the boat stays killed: no shore heartbeat)')

    # -- the LAN -------------------------------------------------------------------------
    def _receive_loop(self):
        while self._running.is_set():
            try:
                ready, _, _ = select.select([self.sock], [], [], 0.1)
                if not ready:
                    continue
                data, address = self.sock.recvfrom(65535)
            except (OSError, ValueError):
                if self._running.is_set():
                    self.errors.add('socket')
                return
            try:
                self._datagram(data, address)
            except Exception as exc:  # noqa: BLE001 - a bad frame must not end the link
                if self.errors.add('handler'):
                    self.get_logger().error(f'shore frame from {address} failed: {exc!r}')

    def _datagram(self, data, address):
        with self._lock:
            msgs = self.link.receive(data)
            if not msgs:
                return
            self._peers[address] = time.monotonic()
            gate = self.protocol.gate.state
            actions = []
            for msg in msgs:
                actions += self.protocol.handle(msg, now_ns=time.monotonic_ns())
            gate_changed = gate != self.protocol.gate.state
        for action in actions:
            self._act(action, address)
        if gate_changed:
            self._telemetry()       # the station learns at once that the stick is live

    def _act(self, action, address):
        if isinstance(action, ShoreHeartbeat):
            self.requests['heartbeats'] += 1
            header = Header(frame_id=f'mavlink:{action.system_id}/{action.component_id}')
            header.stamp = self.get_clock().now().to_msg()
            self.heartbeat_pub.publish(header)
        elif isinstance(action, DriveCommand):
            self.requests['drive'] += 1
            twist = Twist()
            twist.linear.x = action.surge * self.params['max_surge_speed']
            twist.angular.z = action.yaw * self.params['max_yaw_rate']
            self.cmd_pub.publish(twist)
        elif isinstance(action, KillRequest):
            self._kill(action.reason)
        elif isinstance(action, RearmRequest):
            self._rearm(action)
        elif isinstance(action, RelayReport):
            self.requests['relay'] += 1
            self.relay_pub.publish(Bool(data=action.closed))
        elif isinstance(action, Reply):
            self._send([action.message], [address])

    def _kill(self, reason):
        self.requests['kill'] += 1
        with self._lock:
            self.protocol.gate.on_kill_state(True)
        self.cmd_pub.publish(Twist())
        if not self.kill_client.service_is_ready():
            self.errors.add('kill service unavailable')
        request = Trigger.Request()
        self.kill_client.call_async(request)
        self.get_logger().warn(f'kill: {reason}')

    def _rearm(self, request):
        with self._lock:
            if self._rearm_in_flight is not None:
                return          # one call at a time; its answer acknowledges the repeats
            self._rearm_in_flight = request
        self.requests['rearm'] += 1
        if not self.rearm_client.service_is_ready():
            self._rearm_done(request, False, 'rearm refused: safety_node not reachable')
            return
        future = self.rearm_client.call_async(Trigger.Request())

        def done(fut):
            try:
                result = fut.result()
                self._rearm_done(request, bool(result.success), result.message)
            except Exception as exc:  # noqa: BLE001 - report, never raise in a callback
                self._rearm_done(request, False, f'rearm refused: {exc}')

        future.add_done_callback(done)

    def _rearm_done(self, request, ok, message):
        with self._lock:
            self._rearm_in_flight = None
            if not ok:
                self.requests['rearm_refused'] += 1
            msgs = self.protocol.rearm_result(request, ok, message)
        self._send(msgs)
        self.get_logger().info(f'rearm from the shore: {message}')

    # -- out -----------------------------------------------------------------------------
    def _destinations(self):
        now = time.monotonic()
        timeout = self.params['peer_timeout_s']
        for address, seen in list(self._peers.items()):
            if now - seen > timeout:
                del self._peers[address]
        return list(dict.fromkeys(self.fixed_peers + list(self._peers)))

    def _send(self, msgs, destinations=None):
        # packed and sent under one lock: frames of two threads (the receiver's replies,
        # the telemetry timer) must leave in timestamp order, or the shore refuses the
        # older ones as replays
        with self._lock:
            sock = self.sock
            if sock is None:
                return
            frames = []
            for msg in msgs:
                try:
                    frames.append(self.link.pack(msg))
                except (struct.error, ValueError, TypeError) as exc:
                    # a value out of its MAVLink field's range: drop that message, report
                    # once, keep the link (and the rest of the telemetry) going
                    if self.errors.add('pack'):
                        self.get_logger().error(f'{msg.get_type()} not sent: {exc}')
            for address in destinations or self._destinations():
                for frame in frames:
                    try:
                        sock.sendto(frame, address)
                    except OSError:
                        self.errors.add('send')

    def _statustext(self, severity, text):
        with self._lock:
            msgs = self.protocol.statustext(severity, text)
        self._send(msgs)

    def _telemetry(self):
        if self.link is None:
            return
        with self._lock:
            self.status.link_counts = self.link.counts()
            self.status.drive_gate = self.protocol.gate.code
            boot_ms = int((time.monotonic() - self._started_s) * 1000)
            msgs = telemetry_messages(self.link.mav, self.status, boot_ms)
        self._send(msgs)

    # -- the graph -----------------------------------------------------------------------
    def _kill_state(self, msg):
        killed = bool(msg.data)
        with self._lock:
            changed = killed != self.status.killed
            self.status.killed = killed
            if self.link is not None:
                self.protocol.gate.on_kill_state(killed)
        if changed and self.link is not None:
            self._telemetry()   # the armed flag at once, not at the next period
            if not killed:
                self._safety_causes = self._safety_blockers = None
                self._statustext(mavlink.MAV_SEVERITY_NOTICE, ARMED_TEXT)

    def _heading(self, msg):
        with self._lock:
            self.status.heading_deg = float(msg.data)

    def _camera_info(self, msg):
        if msg.k[4] > 0:
            self._fy_cy = (float(msg.k[4]), float(msg.k[5]))

    def _horizon(self, msg):
        if self._fy_cy is None:
            return
        points = [(p.x, p.y) for p in msg.polygon.points]
        attitude = horizon_attitude(points, *self._fy_cy)
        with self._lock:
            self.status.roll_rad, self.status.pitch_rad = attitude or (None, None)

    def _detents(self, msg):
        if len(msg.data) == 2:
            with self._lock:
                self.status.detents = (int(msg.data[0]), int(msg.data[1]))

    def _scan(self, msg):
        fields = scan_to_sectors(msg.angle_min, msg.angle_increment, list(msg.ranges),
                                 msg.range_max)
        with self._lock:
            self.status.scan = fields

    def _diagnostics(self, msg):
        name = self.params['safety_diagnostic_name']
        for status in msg.status:
            if name not in status.name:
                continue
            values = {kv.key: kv.value for kv in status.values}
            if values.get('killed') != 'True':
                return
            causes = values.get('causes', '')
            blockers = values.get('rearm_blockers', '')
            # on a change, and again now and then: a text sent while the link was down is
            # lost, and a station that comes later must learn why the boat is killed
            now = time.monotonic()
            repeat = now - self._texts_sent_s > STATUS_REPEAT_S
            if causes != self._safety_causes or repeat:
                self._safety_causes = causes
                self._statustext(mavlink.MAV_SEVERITY_CRITICAL, KILLED_PREFIX + causes)
            if blockers != self._safety_blockers or repeat:
                self._safety_blockers = blockers
                self._statustext(mavlink.MAV_SEVERITY_WARNING, BLOCKED_PREFIX + blockers)
            if repeat:
                self._texts_sent_s = now

    # -- health --------------------------------------------------------------------------
    def health(self):
        report = HealthReport(name='watercraft: link_node',
                              hardware_id=f'udp:{self.params["port"]}')
        with self._lock:
            if self.link is not None:
                report.values.update(self.link.counts())
            report.values.update({f'requests.{k}': v for k, v in self.requests.items()})
            report.values['peers'] = ', '.join(f'{h}:{p}' for h, p in self._destinations()) \
                or 'none'
            report.values['drive_held'] = self.protocol.gate.held if self.link else 0
            report.values['drive_gate'] = self.protocol.gate.state if self.link else 'off'
        report.values.update(self.errors.as_values())
        if self.error:
            report.escalate(ERROR, self.error)
            return report
        refused = sum(v for k, v in report.values.items() if k.startswith('dropped_'))
        if refused:
            report.escalate(WARN, f'{refused} frame(s) refused (unsigned, forged, replayed or '
                            'stale)')
        return report

    def _publish_diagnostics(self):
        self.diag_pub.publish(to_diagnostic_array([self.health()],
                                                  self.get_clock().now().to_msg()))

    def on_shutdown(self):
        """Stop the receiver, save the timestamps, close the socket."""
        self._running.clear()
        if self._thread is not None:
            self._thread.join(1.0)
            self._thread = None
        if self.link is not None:
            try:
                self.link.flush()
            except OSError as exc:
                self.get_logger().error(f'signing timestamps not saved: {exc}')
        with self._lock:
            if self.sock is not None:
                self.sock.close()
                self.sock = None

    def destroy_node(self):
        self.on_shutdown()
        return super().destroy_node()


main = node_main_for(LinkNode)
