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

from watercraft_control.core.calibration import CalibrationError
from watercraft_control.core.calibration import load_calibration
from watercraft_control.core.calibration import SIDES
from watercraft_control.core.kta290 import open_serial
from watercraft_control.core.kta290 import ProtocolConfig
from watercraft_control.core.kta290 import SwitchDrive
from watercraft_control.core.mixer import mix_skid_steer
from watercraft_control.core.mixer import twist_to_throttle_steering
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
from watercraft_msgs_py.qos import RELIABLE_SENSOR_QOS

def _below_half(value):
    if value >= 0.5:
        raise ValueError(f'hysteresis must be below 0.5 detent, got {value!r}')
    return value


# Everything the controller and the serial drive are built from is read only (held by them
# from the start); the cmd_vel scaling and mixing are guarded (read per command).
PARAMETERS = NodeParameters('thrust_node', (
    Param('port', '/dev/ttyUSB0',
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
    Param('update_period_s', 0.05, 'period of the control update (slew, timeouts), steady '
          'clock (s)', low=0.0, high=1.0, low_open=True, change=STARTUP),
    Param('poll_period_s', 0.2, 'period of the PSTT position poll, also the liveness check (s)',
          low=0.0, high=10.0, low_open=True, change=STARTUP),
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
        ``update_period_s``, ``poll_period_s``, ``reply_timeout_s``, ``retries``,
        ``diagnostics_period_s``: read only; ``max_surge_speed``, ``max_yaw_rate``,
        ``steering_throttle_mix`` and ``thrust_asymmetry`` also, unless
        ``allow_runtime_changes``.

    Safety: starts stopped and killed until a ``safety/kill`` false is heard; stops at once
    (overriding the slew) on a kill, on a kill state unheard for ``kill_timeout_s``, on a
    command older than ``cmd_timeout_s`` and when the controller is lost; after any of the
    first and the last it moves only on a command newer than the clear.  A kill is handed to
    the serial thread from the subscription callback itself (not the next timer tick).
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
            hysteresis=float(p['hysteresis'])))
        self.calibration = None
        self.calibration_error = ''
        self.drive = None
        self._sent = None
        self._relay_closed = None
        self._last_detents_pub_s = -math.inf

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
        self.create_subscription(Twist, topics.CMD_VEL, self._cmd_vel_callback, COMMAND_QOS)
        self.create_subscription(Float32MultiArray, topics.THRUST_DIFFERENTIAL,
                                 self._differential_callback, COMMAND_QOS)
        self.create_subscription(Bool, topics.SAFETY_KILL, self._kill_callback, LATCHED_QOS)
        self.create_subscription(Bool, topics.SAFETY_RELAY, self._relay_callback, LATCHED_QOS)

        if self.calibration is not None:
            protocol = ProtocolConfig(reply_timeout_s=float(p['reply_timeout_s']),
                                      retries=int(p['retries']))
            port_name, baud = p['port'], int(p['baud'])
            self.drive = SwitchDrive(
                open_port or (lambda: open_serial(port_name, baud)), self.calibration,
                protocol=protocol, poll_interval_s=float(p['poll_period_s']),
                on_state=self._drive_state, on_positions=self._drive_positions)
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
    def _command(self, port, starboard, kind):
        if not self.controller.on_command(self._now(), port, starboard):
            if self.errors.add(kind):
                self.get_logger().warn(f'{kind}: [{port}, {starboard}] refused (counted)')
            return
        self._apply(self.controller.update(self._now()))

    def _cmd_vel_callback(self, msg):
        try:
            throttle, steering = twist_to_throttle_steering(
                msg.linear.x, msg.angular.z, self.params['max_surge_speed'],
                self.params['max_yaw_rate'])
        except ValueError:
            self.controller.rejected += 1
            if self.errors.add('bad cmd_vel'):
                self.get_logger().warn('cmd_vel with a non-finite value refused (counted)')
            return
        mix = mix_skid_steer(throttle, steering, self.params['steering_throttle_mix'],
                             self.params['thrust_asymmetry'])
        self._command(mix.port, mix.starboard, 'bad cmd_vel')

    def _differential_callback(self, msg):
        if len(msg.data) != 2:
            self.controller.rejected += 1
            if self.errors.add('bad differential'):
                self.get_logger().warn('thrust/differential needs [port, starboard] (counted)')
            return
        self._command(msg.data[0], msg.data[1], 'bad differential')

    def _kill_callback(self, msg):
        now = self._now()
        was_killed = self.controller.killed
        self.controller.on_kill_state(now, bool(msg.data))
        if msg.data and (not was_killed or self._sent != (0, 0)):
            # straight to the serial thread: a kill must not wait for the next tick (the
            # state is republished periodically; only a change or motion needs the wire)
            if self.drive is not None:
                self.drive.stop_now()
            self._sent = (0, 0)
            self._publish_detents((0, 0))
        self._apply(self.controller.update(now))

    def _relay_callback(self, msg):
        closed = bool(msg.data)
        if closed and self._relay_closed is False:
            self.get_logger().warn('relay closed again: re-establishing switch positions')
            self.controller.on_power_restored(self._now())
            if self.drive is not None:
                self.drive.reestablish()
            self._sent = (0, 0)
        self._relay_closed = closed

    # --- from the serial thread ---------------------------------------------------------
    def _drive_state(self, state, message):
        with self._lock:
            self._events.append((state, message))

    def _drive_positions(self, positions):
        with self._lock:
            self._positions = positions

    # --- outputs -------------------------------------------------------------------------
    def _apply(self, detents):
        detents = tuple(int(d) for d in detents)
        if detents != self._sent:
            if self.drive is not None:
                if detents == (0, 0) and self.controller.stopped_reason:
                    self.drive.stop_now()
                else:
                    self.drive.command(*detents)
            self._sent = detents
            self._publish_detents(detents)

    def _publish_detents(self, detents):
        self._last_detents_pub_s = self._now()
        self.detents_pub.publish(Int8MultiArray(data=list(detents)))

    def _update_callback(self):
        now = self._now()
        with self._lock:
            events, self._events = self._events, []
            positions, self._positions = self._positions, None
        for state, message in events:
            if state == 'failed':
                if self.controller.positions_known:
                    self.get_logger().error(message)
                self.controller.on_device_lost(now)
                self._sent = (0, 0)
            elif state == 'ready':
                self.get_logger().info(f'stepper controller ready on {self.params["port"]}')
                if not self.controller.positions_known:
                    self.controller.on_positions_established(now)
                self._sent = (0, 0)    # the drive has just put both at off
        self._apply(self.controller.update(now))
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
            'rejected_commands': c.rejected, 'calibration_file': self.calibration_path})
        report.values.update(self.errors.as_values())
        if self.calibration is None:
            report.escalate(diagnostics.ERROR, f'calibration unusable: {self.calibration_error}')
            return report
        drive = self.drive
        report.values.update({'device_state': drive.state, 'device_message': drive.message,
                              'connects': drive.connects, 'device_failures': drive.failures})
        if drive.state == 'failed':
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
