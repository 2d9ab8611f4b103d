"""thrust_node: differential thrust onto the two rotary speed switches.

Thin glue: messages and parameters go into the pure ``ThrustController`` (thrust_logic) and
mixer; the serial work happens in ``SwitchDrive``'s own thread (kta290), never on the
executor.  Run: ``thrust_node --ros-args -p port:=/dev/ttyUSB0`` or, against the simulator,
``watercraft sim steppers`` and ``-p port:=/tmp/watercraft_steppers``.
"""

import math
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_msgs.msg import Float32MultiArray
from std_msgs.msg import Int8MultiArray
from std_srvs.srv import Trigger

from watercraft_control.core.calibration import CalibrationError
from watercraft_control.core.calibration import load_calibration
from watercraft_control.core.calibration import SIDES
from watercraft_control.core.kta290 import open_serial
from watercraft_control.core.kta290 import ProtocolConfig
from watercraft_control.core.mixer import mix_skid_steer
from watercraft_control.core.mixer import twist_to_throttle_steering
from watercraft_control.core.switch_drive import COUNT_LIMIT_STEPS
from watercraft_control.core.switch_drive import DEFAULT_COUNT_OFFSET_STEPS
from watercraft_control.core.switch_drive import SwitchDrive
from watercraft_control.core.thrust_logic import ThrustConfig
from watercraft_control.core.thrust_logic import ThrustController
from watercraft_msgs_py import diagnostics
from watercraft_msgs_py import topics
from watercraft_msgs_py.diagnostics import ErrorCounter
from watercraft_msgs_py.diagnostics import HealthReport
from watercraft_msgs_py.diagnostics import to_diagnostic_array
from watercraft_msgs_py.node_main import node_main_for
from watercraft_msgs_py.params import GUARDED
from watercraft_msgs_py.params import NodeParameters
from watercraft_msgs_py.params import Param
from watercraft_msgs_py.params import STARTUP
from watercraft_msgs_py.qos import COMMAND_QOS
from watercraft_msgs_py.qos import LATCHED_QOS
from watercraft_msgs_py.qos import LATEST_COMMAND_QOS
from watercraft_msgs_py.qos import RELIABLE_SENSOR_QOS


def _below_half(value):
    if value >= 0.5:
        raise ValueError(f'hysteresis must be below 0.5 detent, got {value!r}')
    return value


def _nonzero_offset(value):
    # with 0 a reset controller's count 0 lies among the switch positions; the drive also
    # checks the offset against the calibration it is built with
    if value == 0:
        raise ValueError('count_offset_steps must not be 0: a reset controller counts from 0')
    return value


# Everything the controller and the serial drive are built from is read only (held by them
# from the start); the cmd_vel scaling and mixing are guarded (read per command).
PARAMETERS = NodeParameters('thrust_node', (
    Param('port', '/dev/serial/by-id/SET-ME-stepper-controller',
          'serial port of the stepper controller (KTA-290 style, port axis 1, starboard 2)',
          change=STARTUP),
    Param('baud', 57600, 'baud rate of the stepper controller, 8N1', low=50, high=4_000_000,
          change=STARTUP),
    Param('calibration_file', '', 'rotary switch calibration YAML; empty = the installed '
          'config/rotary_switches.yaml', change=STARTUP),
    Param('max_surge_speed', 1.5, 'cmd_vel linear.x (m/s) that means full throttle',
          low=0.0, high=20.0, low_open=True, change=GUARDED),
    Param('max_yaw_rate', 0.6, 'cmd_vel angular.z (rad/s, left positive) that means full '
          'steering', low=0.0, high=10.0, low_open=True, change=GUARDED),
    Param('steering_throttle_mix', 0.5, 'priority on saturation, 0..1: 0.5 fair, 1 steering '
          'first, 0 throttle first (as ArduPilot MOT_STR_THR_MIX)', low=0.0, high=1.0,
          change=GUARDED),
    Param('thrust_asymmetry', 2.5, 'ahead over astern thrust at full command (MOT_THST_ASYM); '
          '5 ahead and 2 astern detents give 2.5', low=0.1, high=10.0, change=GUARDED),
    Param('cmd_timeout_s', 0.5, 'commands older than this stop both switches (s)',
          low=0.0, high=10.0, low_open=True, change=STARTUP),
    Param('kill_timeout_s', 0.5, 'a kill state not heard for this long stops both switches (s)',
          low=0.0, high=10.0, low_open=True, change=STARTUP),
    Param('detent_interval_s', 0.25, 'at most one detent step per switch per this interval (s)',
          low=0.0, high=10.0, change=STARTUP),
    Param('reverse_delay_s', 1.0, 'rest at off before reversing (s), as ArduPilot '
          'MOT_REV_DELAY', low=0.0, high=60.0, change=STARTUP),
    Param('hysteresis', 0.2, 'extra band, in detents, before the quantiser leaves a detent '
          '(0..0.5)', low=0.0, high=0.5, check=_below_half, change=STARTUP),
    Param('neutral_hold_s', 0.2, 'after a kill, re-arm, timeout or refusal, the command must '
          'be neutral this long before a non-zero one moves the switches (s, < cmd_timeout_s)',
          low=0.0, high=5.0, change=STARTUP),
    Param('command_refuse_ratio', 1.5, 'cmd_vel beyond this many times max_surge_speed / '
          'max_yaw_rate is refused (and stops) instead of saturating', low=1.0, high=1e6,
          change=GUARDED),
    Param('command_min_interval_s', 0.01, 'commands are processed at most this often (s); the '
          'latest of a faster stream is taken at the next update, the rest dropped',
          low=0.0, high=1.0, change=STARTUP),
    Param('update_period_s', 0.05, 'period of the control update (slew, timeouts), steady '
          'clock (s)', low=0.0, high=1.0, low_open=True, change=STARTUP),
    Param('poll_period_s', 0.2, 'period of the PSTT position poll, also the liveness check (s)',
          low=0.0, high=10.0, low_open=True, change=STARTUP),
    Param('count_offset_steps', DEFAULT_COUNT_OFFSET_STEPS, 'added to every step count sent '
          'to the controller and taken off every count read, so that the count 0 of a reset '
          'controller lies far from any switch position (more than a turn beyond the '
          'calibration; signed 16 bit)', low=-COUNT_LIMIT_STEPS, high=COUNT_LIMIT_STEPS,
          check=_nonzero_offset, change=STARTUP),
    Param('reply_timeout_s', 0.1, 'wait for one reply line from the controller (s)',
          low=0.0, high=10.0, low_open=True, change=STARTUP),
    Param('retries', 2, 'retries of a command before the controller counts as lost',
          low=0, high=100, change=STARTUP),
    Param('diagnostics_period_s', 1.0, 'period of the diagnostics on /diagnostics (s)',
          low=0.0, high=60.0, low_open=True, change=STARTUP),
))


class ThrustNode(Node):
    """Both trolling motors' speed switches, from cmd_vel or a direct differential command.

    Subscribes
        ``cmd_vel`` (geometry_msgs/Twist; COMMAND_QOS: linear.x m/s, angular.z rad/s left
        positive, scaled by ``max_surge_speed`` / ``max_yaw_rate`` and mixed);
        ``thrust/differential`` (std_msgs/Float32MultiArray [port, starboard] in [-1, 1];
        COMMAND_QOS); ``safety/kill`` (std_msgs/Bool; LATCHED_QOS); ``safety/relay``
        (std_msgs/Bool, true = closed; LATCHED_QOS; false -> true = controllers were
        power-cycled, positions are re-established before any motion).
    Publishes
        ``thrust/detents`` (std_msgs/Int8MultiArray [port, starboard], -2..5, the detents
        commanded; COMMAND_QOS) on change and every ``diagnostics_period_s``;
        ``thrust/joint_states`` (sensor_msgs/JointState, ``port_rotary_switch`` and
        ``starboard_rotary_switch``, positions = shaft angles in rad from the controller's
        step count; RELIABLE_SENSOR_QOS) after each poll; ``/diagnostics`` at ~1 Hz.
    Parameters
        See ``PARAMETERS``: ``port``, ``baud`` (57600),
        ``calibration_file``, ``max_surge_speed``, ``max_yaw_rate``,
        ``steering_throttle_mix``, ``thrust_asymmetry``, ``cmd_timeout_s`` (0.5),
        ``kill_timeout_s`` (0.5), ``detent_interval_s``, ``reverse_delay_s``, ``hysteresis``,
        ``update_period_s``, ``poll_period_s``, ``count_offset_steps`` (10000),
        ``reply_timeout_s``, ``retries``,
        ``diagnostics_period_s``: read only; ``max_surge_speed``, ``max_yaw_rate``,
        ``steering_throttle_mix`` and ``thrust_asymmetry`` also, unless
        ``allow_runtime_changes``.

    Safety: starts stopped and killed until a ``safety/kill`` false is heard; stops at once
    (overriding the slew) on a kill, on a kill state unheard for ``kill_timeout_s``, on a
    command older than ``cmd_timeout_s`` and when the controller is lost; after any of the
    first and the last it moves only on a command newer than the clear, and after every stop
    (a re-arm, a timeout, a refused command included) only once the command has been neutral
    for ``neutral_hold_s`` first.  A kill is handed to the serial thread from the
    subscription callback itself (not the next timer tick).  Commands are processed at most
    every ``command_min_interval_s`` (the newest wins), so a flood cannot starve the kill.
    ``safety/kill`` is the safety node's alone: while the graph shows more than one
    publisher on it the boat is killed (whatever they say) and ``safety/trigger_kill`` is
    called, so the kill stays latched until a re-arm.
    """

    PARAMETERS = PARAMETERS

    def __init__(self, open_port=None, **kwargs):
        super().__init__(PARAMETERS.node, **kwargs)
        self.params = p = PARAMETERS.declare(self)
        self._lock = threading.Lock()
        self._events = []           # drive events from the serial thread, handled in ticks
        self._positions = None
        self.errors = ErrorCounter()
        self.controller = ThrustController(ThrustConfig(
            detent_interval_s=float(p['detent_interval_s']),
            reverse_delay_s=float(p['reverse_delay_s']),
            cmd_timeout_s=float(p['cmd_timeout_s']),
            kill_timeout_s=float(p['kill_timeout_s']),
            hysteresis=float(p['hysteresis']),
            neutral_hold_s=float(p['neutral_hold_s'])))
        self._pending = None        # the latest command not processed yet (rate limit)
        self._last_command_s = -math.inf
        self.commands_dropped = 0
        self.calibration = None
        self.calibration_error = ''
        self.drive = None
        self._sent = None
        self._drive_epoch = None     # the drive's epoch at the last 'ready' handled here
        self._relay_closed = None
        self._last_detents_pub_s = -math.inf
        self._logged_reason = None

        path = p['calibration_file']
        try:
            if not path:
                from watercraft_msgs_py.paths import find_share_file
                path = str(find_share_file('config', 'rotary_switches.yaml'))
            self.calibration = load_calibration(path)
        except (CalibrationError, FileNotFoundError) as exc:
            self.calibration_error = str(exc)
            self.get_logger().error(f'no usable calibration, switches stay still: {exc}')
        self.calibration_path = path

        self.detents_pub = self.create_publisher(Int8MultiArray, topics.THRUST_DETENTS,
                                                 COMMAND_QOS)
        self.joint_pub = self.create_publisher(JointState, topics.THRUST_JOINT_STATES,
                                               RELIABLE_SENSOR_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        # Depth 1: under a flood the middleware keeps only the newest command, so the
        # executor never works through a backlog in front of a kill.
        self.create_subscription(Twist, topics.CMD_VEL, self._cmd_vel_callback,
                                 LATEST_COMMAND_QOS)
        self.create_subscription(Float32MultiArray, topics.THRUST_DIFFERENTIAL,
                                 self._differential_callback, LATEST_COMMAND_QOS)
        self.create_subscription(Bool, topics.SAFETY_KILL, self._kill_callback, LATCHED_QOS)
        self._kill_topic = self.resolve_topic_name(topics.SAFETY_KILL)
        self.kill_publisher_problem = ''
        self.trigger_client = self.create_client(Trigger, topics.SAFETY_TRIGGER_KILL)
        self.create_subscription(Bool, topics.SAFETY_RELAY, self._relay_callback, LATCHED_QOS)
        self.create_service(Trigger, topics.THRUST_SWITCHES_AT_OFF, self._switches_at_off)

        if self.calibration is not None:
            protocol = ProtocolConfig(reply_timeout_s=float(p['reply_timeout_s']),
                                      retries=int(p['retries']))
            port_name, baud = p['port'], int(p['baud'])
            try:
                self.drive = SwitchDrive(
                    open_port or (lambda: open_serial(port_name, baud)), self.calibration,
                    protocol=protocol, poll_interval_s=float(p['poll_period_s']),
                    on_state=self._drive_state, on_positions=self._drive_positions,
                    count_offset_steps=int(p['count_offset_steps']))
            except ValueError as exc:
                # the offset does not clear this calibration: as unusable as a bad file
                self.calibration, self.calibration_error = None, str(exc)
                self.get_logger().error(f'no usable calibration, switches stay still: {exc}')
        if self.drive is not None:
            # positions are defined by the drive once connected: no motion before that
            self.controller.on_device_lost(self._now())
            self.drive.start()
        self.create_timer(float(p['update_period_s']), self._update_callback)
        self.create_timer(float(p['diagnostics_period_s']), self._diagnostics_callback)

    @staticmethod
    def _now():
        # Steady clock for the safety timing: simulated or wall time must not stretch it.
        return time.monotonic()

    # --- inputs ---------------------------------------------------------------------------
    def _cmd_vel_callback(self, msg):
        self._take(self._cmd_vel, msg)

    def _differential_callback(self, msg):
        self._take(self._differential, msg)

    def _take(self, handler, msg):
        # Cheap under a flood: within command_min_interval_s of the last processed command
        # the message only replaces the pending one (the update timer takes it).
        now = self._now()
        if now - self._last_command_s < self.params['command_min_interval_s']:
            if self._pending is not None:
                self.commands_dropped += 1
            self._pending = (handler, msg)
            return
        self._pending = None
        self._last_command_s = now
        handler(msg)

    def _take_pending(self):
        pending, self._pending = self._pending, None
        if pending is not None:
            self._last_command_s = self._now()
            pending[0](pending[1])

    def _command(self, port, starboard, kind):
        if not self.controller.on_command(self._now(), port, starboard):
            if self.errors.add(kind):
                self.get_logger().warn(f'{kind}: [{port}, {starboard}] refused (counted); '
                                       'stopped')
        self._apply(self.controller.update(self._now()))

    def _refuse(self, kind, message):
        self.controller.refuse(self._now(), kind)
        if self.errors.add(kind):
            self.get_logger().warn(f'{message}: refused (counted); stopped')
        self._apply(self.controller.update(self._now()))

    def _cmd_vel(self, msg):
        try:
            throttle, steering = twist_to_throttle_steering(
                msg.linear.x, msg.angular.z, self.params['max_surge_speed'],
                self.params['max_yaw_rate'], self.params['command_refuse_ratio'])
        except ValueError as exc:
            self._refuse('bad cmd_vel', f'cmd_vel {exc}')
            return
        mix = mix_skid_steer(throttle, steering, self.params['steering_throttle_mix'],
                             self.params['thrust_asymmetry'])
        self._command(mix.port, mix.starboard, 'bad cmd_vel')

    def _differential(self, msg):
        if len(msg.data) != 2:
            self._refuse('bad differential', 'thrust/differential needs [port, starboard]')
            return
        self._command(msg.data[0], msg.data[1], 'bad differential')

    def _kill_callback(self, msg):
        problem = self._check_kill_publishers()
        self._kill_state(bool(msg.data) or bool(problem))

    def _kill_state(self, killed):
        now = self._now()
        was_killed = self.controller.killed
        self.controller.on_kill_state(now, killed)
        if killed and (not was_killed or self._sent != (0, 0)):
            # straight to the serial thread: a kill must not wait for the next tick (the
            # state is republished periodically; only a change or motion needs the wire)
            if self.drive is not None:
                self.drive.stop_now()
            self._sent = (0, 0)
            self._publish_detents((0, 0))
        self._apply(self.controller.update(now))

    def _check_kill_publishers(self):
        """'' while safety/kill has at most one publisher; else why that is a kill.

        Only the safety node may say whether the boat is killed: a second publisher (a
        second safety node, or anything saying "not killed") is a kill, latched boat-wide
        through safety/trigger_kill, until it is gone and the boat is re-armed.
        """
        infos = self.get_publishers_info_by_topic(self._kill_topic)
        problem = ''
        if len(infos) > 1:
            names = sorted(f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos)
            problem = (f'{len(infos)} publishers on {self._kill_topic} ({", ".join(names)}): '
                       'only the safety node may publish it')
        if problem and problem != self.kill_publisher_problem:
            self.errors.add('second safety/kill publisher')
            self.get_logger().error(f'killed: {problem}')
            if self.trigger_client.service_is_ready():
                self.trigger_client.call_async(Trigger.Request())
        self.kill_publisher_problem = problem
        return problem

    def _relay_callback(self, msg):
        closed = bool(msg.data)
        if not closed and self._relay_closed is not False and self.drive is not None:
            # the controller's power goes with the relay: a reset count until it closes
            # again is the cut's
            self.drive.power_cut()
        if closed and self._relay_closed is False:
            self.get_logger().warn('relay closed again: re-establishing switch positions')
            self.controller.on_power_restored(self._now())
            if self.drive is not None:
                self.drive.reestablish()
            self._sent = (0, 0)
        self._relay_closed = closed

    def _switches_at_off(self, request, response):
        # The documented way back after a controller reset: someone has checked (or turned)
        # both switches to off with the boat killed; the drive defines the counts there.
        if self.drive is None:
            response.success, response.message = False, 'no stepper drive (no calibration)'
        elif not self.controller.killed:
            response.success = False
            response.message = 'refused: kill the boat first, then set both switches to off'
        else:
            self.drive.switches_at_off()
            self.get_logger().warn('switches declared at off: positions defined there')
            response.success = True
            response.message = 'positions defined at off; re-arm, then neutral, then drive'
        return response

    # --- from the serial thread ---------------------------------------------------------
    def _drive_state(self, state, message):
        # the epoch is read here, in the drive's thread, as the state it belongs to is set
        epoch = self.drive.epoch if self.drive is not None else None
        with self._lock:
            self._events.append((state, message, epoch))

    def _drive_positions(self, positions):
        with self._lock:
            self._positions = positions

    # --- outputs -------------------------------------------------------------------------
    def _apply(self, detents):
        self._log_stop_reason()
        detents = tuple(int(d) for d in detents)
        if detents != self._sent:
            if self.drive is not None:
                if detents == (0, 0) and self.controller.stopped_reason:
                    self.drive.stop_now()
                else:
                    self.drive.command(*detents, epoch=self._drive_epoch)
            self._sent = detents
            self._publish_detents(detents)

    def _log_stop_reason(self):
        # One line per change of why the switches are held (or that they may move): the
        # boat's log then tells why it did not move when an operator expected it to.
        reason = self.controller.stopped_reason
        if reason != self._logged_reason:
            self._logged_reason = reason
            self.get_logger().info(f'held at off: {reason}' if reason else 'free to move')

    def _publish_detents(self, detents):
        self._last_detents_pub_s = self._now()
        self.detents_pub.publish(Int8MultiArray(data=list(detents)))

    def _update_callback(self):
        if self._check_kill_publishers() and not self.controller.killed:
            self._kill_state(True)      # a second publisher that says nothing kills too
        self._take_pending()
        now = self._now()
        with self._lock:
            events, self._events = self._events, []
            positions, self._positions = self._positions, None
        for state, message, epoch in events:
            if state in ('failed', 'untrusted'):
                if self.controller.positions_known or state == 'untrusted':
                    self.get_logger().error(message)
                self.controller.on_device_lost(now)
                self._sent = (0, 0)
            elif state == 'ready':
                self.get_logger().info(f'stepper controller ready on {self.params["port"]}')
                if not self.controller.positions_known:
                    self.controller.on_positions_established(now)
                self._drive_epoch = epoch
                self._sent = (0, 0)    # the drive has just put both at off
        self._apply(self.controller.update(now))
        if self.drive is not None and self._sent is not None:
            # level-triggered: the drive is told the current target on every update, so it
            # converges to it whatever it was doing when the target changed
            self.drive.command(*self._sent, epoch=self._drive_epoch)
        if now - self._last_detents_pub_s >= float(self.params['diagnostics_period_s']):
            self._publish_detents(self.controller.detents)
        if positions is not None and self.calibration is not None:
            msg = JointState()
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.name = [topics.PORT_SWITCH_JOINT, topics.STARBOARD_SWITCH_JOINT]
            msg.position = [self.calibration.steps_to_rad(positions[s]) for s in SIDES]
            self.joint_pub.publish(msg)

    def health(self):
        """This node's HealthReport (device, calibration, stop reason, counts)."""
        report = HealthReport(name='watercraft: thrust_node', hardware_id=self.params['port'])
        c = self.controller
        report.values.update({
            'detents': list(c.detents), 'killed': c.killed,
            'stopped_reason': c.stopped_reason or 'moving allowed',
            'rejected_commands': c.rejected, 'commands_dropped': self.commands_dropped,
            'calibration_file': self.calibration_path,
            'kill_publishers': self.kill_publisher_problem or 'one'})
        report.values.update(self.errors.as_values())
        if self.kill_publisher_problem:
            report.escalate(diagnostics.ERROR, self.kill_publisher_problem)
        if self.calibration is None:
            report.escalate(diagnostics.ERROR, f'calibration unusable: {self.calibration_error}')
            return report
        drive = self.drive
        report.values.update({'device_state': drive.state, 'device_message': drive.message,
                              'connects': drive.connects, 'device_failures': drive.failures})
        if drive.state in ('failed', 'untrusted'):
            report.escalate(diagnostics.ERROR, drive.message)
        elif drive.state != 'ready':
            report.escalate(diagnostics.WARN, drive.message)
        if c.rejected:
            report.escalate(diagnostics.WARN, f'{c.rejected} command(s) refused')
        if report.level == diagnostics.OK:
            report.message = c.stopped_reason or 'ok'
        return report

    def _diagnostics_callback(self):
        self.diag_pub.publish(to_diagnostic_array([self.health()],
                                                  self.get_clock().now().to_msg()))

    def on_shutdown(self):
        """Switches to off and the port closed (called by node_main and tests)."""
        if self.drive is not None:
            self.drive.close()
            self.drive = None

    def destroy_node(self):
        self.on_shutdown()
        return super().destroy_node()


main = node_main_for(ThrustNode)
