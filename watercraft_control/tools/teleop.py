"""``watercraft teleop``: drive the boat from a keyboard (or a script) by ``cmd_vel``.

Keys: w / s surge faster / slower (astern below zero), a / d turn left / right, space or x
all stop, q quit.  The command is republished at 10 Hz, as thrust_node drops commands older
than ``cmd_timeout_s``; quitting (or losing this program) therefore stops the boat within
that timeout.  Kill and re-arm are the shore station's (``watercraft sim shore`` keys k / r,
or the ``safety/trigger_kill`` and ``safety/rearm`` services).  On a kill teleop drops its
command to zero and shows it; after the re-arm the boat moves on the next key (thrust_node
moves only on a command that follows a neutral one, and teleop says so when thrust_node
reports that it waits for one).
"""

import argparse
from dataclasses import dataclass
import sys
import threading
import time

from watercraft_control.tools.terminal_keys import terminal_keys
from watercraft_msgs_py import topics as T
from watercraft_msgs_py.cli import plain_text
from watercraft_msgs_py.spin_thread import start_spin_thread

KEYS = {'w': 'faster', 's': 'slower', 'a': 'left', 'd': 'right', ' ': 'stop', 'x': 'stop',
        'q': 'quit'}


@dataclass
class TeleopState:
    """The operator's command; pure, so its steps and limits are tested alone.

    Surge in m/s and yaw rate in rad/s (REP 103: positive yaw turns left), clamped to the
    limits, moved by one step per key.
    """

    max_surge_speed: float = 1.0
    max_yaw_rate: float = 0.5
    surge_step: float = 0.2
    yaw_step: float = 0.1
    surge: float = 0.0
    yaw_rate: float = 0.0
    killed: bool = None           # safety/kill as last heard (None: not heard yet)
    thrust_reason: str = None     # thrust_node's stopped_reason from /diagnostics

    def apply(self, action):
        if action == 'faster':
            self.surge = min(self.max_surge_speed, round(self.surge + self.surge_step, 6))
        elif action == 'slower':
            self.surge = max(-self.max_surge_speed, round(self.surge - self.surge_step, 6))
        elif action == 'left':
            self.yaw_rate = min(self.max_yaw_rate, round(self.yaw_rate + self.yaw_step, 6))
        elif action == 'right':
            self.yaw_rate = max(-self.max_yaw_rate, round(self.yaw_rate - self.yaw_step, 6))
        elif action == 'stop':
            self.surge = self.yaw_rate = 0.0
        elif action != 'quit':
            raise ValueError(f'unknown teleop action {action!r}')
        return self

    def on_kill_state(self, killed):
        """The boat's kill state; a kill drops the command to zero. True if it changed."""
        killed = bool(killed)
        changed = killed != self.killed
        self.killed = killed
        if killed:
            self.surge = self.yaw_rate = 0.0
        return changed

    def on_thrust_reason(self, reason):
        """thrust_node's reported stop reason ('moving allowed' when free). True if the hint
        shown to the operator changed."""
        before = self.hint()
        self.thrust_reason = str(reason)
        return self.hint() != before

    def hint(self):
        """What the operator must do before a key moves the boat ('' when nothing)."""
        if self.killed is False and self.thrust_reason and 'neutral' in self.thrust_reason:
            # teleop paused longer than cmd_timeout_s, or a re-arm came while a key held a
            # command: thrust_node holds the switches off until the command is zero a while
            return 'the boat waits for a neutral command: press space'
        return ''

    def describe(self):
        state = {None: 'kill state unknown', True: 'KILLED', False: 'armed'}[self.killed]
        hint = self.hint()
        return (f'cmd_vel: surge {self.surge:+.2f} m/s, yaw rate {self.yaw_rate:+.2f} rad/s '
                f'[{state}]' + (f' {hint}' if hint else ''))


def parse_script(text):
    """``"0 faster; 1.5 left; 4 stop; 5 quit"`` -> [(0.0, 'faster'), ...] sorted by time."""
    steps = []
    for part in filter(None, (p.strip() for p in text.replace('\n', ';').split(';'))):
        try:
            when, action = part.split()
            steps.append((float(when), action))
        except ValueError:
            raise ValueError(f'bad script step {part!r} (want "<seconds> <action>")') from None
        if action not in KEYS.values():
            raise ValueError(f'unknown action {action!r} in {part!r}')
    return sorted(steps)


class TeleopPublisher:
    """Publishes a TeleopState as geometry_msgs/Twist on ``cmd_vel`` at ``rate_hz``."""

    def __init__(self, state, namespace=T.DEFAULT_NAMESPACE, rate_hz=10.0, context=None,
                 on_kill_change=None):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Twist
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Bool

        from watercraft_msgs_py.qos import COMMAND_QOS
        from watercraft_msgs_py.qos import LATCHED_QOS

        self.state = state
        self._own_context = context is None
        if context is None:
            from rclpy.context import Context
            context = Context()
            rclpy.init(context=context)
        self.context = context
        self.node = rclpy.create_node('teleop', namespace=namespace, context=context)
        self._twist = Twist
        self.publisher = self.node.create_publisher(Twist, T.CMD_VEL, COMMAND_QOS)
        self.sent = 0
        self._lock = threading.Lock()
        self.on_kill_change = on_kill_change
        self.node.create_subscription(Bool, T.SAFETY_KILL, self._kill, LATCHED_QOS)
        self.node.create_subscription(DiagnosticArray, T.DIAGNOSTICS, self._diagnostics, 10)
        self.node.create_timer(1.0 / rate_hz, self._publish)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._thread = start_spin_thread(self.executor, context, 'teleop')

    def _kill(self, msg):
        with self._lock:
            changed = self.state.on_kill_state(msg.data)
        if msg.data:
            self._publish()             # the zero goes out at once, not at the next tick
        if changed and self.on_kill_change is not None:
            self.on_kill_change(self.state)

    def _diagnostics(self, msg):
        for status in msg.status:
            if 'thrust_node' not in status.name:
                continue
            reason = next((kv.value for kv in status.values if kv.key == 'stopped_reason'),
                          None)
            if reason is None:
                continue
            with self._lock:
                changed = self.state.on_thrust_reason(reason)
            if changed and self.on_kill_change is not None:
                self.on_kill_change(self.state)

    def apply(self, action):
        """Apply a key's action to the state (under the lock the kill callback takes)."""
        with self._lock:
            return self.state.apply(action)

    def _publish(self):
        msg = self._twist()
        with self._lock:
            msg.linear.x = float(self.state.surge)
            msg.angular.z = float(self.state.yaw_rate)
        self.publisher.publish(msg)
        self.sent += 1

    def close(self):
        import rclpy
        self.state.apply('stop')
        self._publish()  # a last explicit stop rather than waiting for the timeout
        self.executor.shutdown()
        self._thread.join()
        self.node.destroy_node()
        if self._own_context:
            rclpy.try_shutdown(context=self.context)
            self.context.destroy()


def teleop_command(args):
    from watercraft_msgs_py.cli import CommandError

    # Like any ROS tool, teleop uses the environment's ROS_DOMAIN_ID and discovery range
    # (`./bootstrap shell` sets both for this machine; on the shore laptop, the LAN's).
    state = TeleopState(max_surge_speed=args.max_surge_speed, max_yaw_rate=args.max_yaw_rate)
    try:
        steps = parse_script(args.script) if args.script else None
    except ValueError as exc:
        raise CommandError(str(exc)) from None

    def show(state):
        print(state.describe(), flush=True)

    publisher = TeleopPublisher(state, namespace=args.namespace, on_kill_change=show)
    try:
        if steps is not None:
            start = time.monotonic()
            for when, action in steps:
                time.sleep(max(0.0, start + when - time.monotonic()))
                publisher.apply(action)
                print(f'{time.monotonic() - start:6.2f} s {action:7s} {state.describe()}',
                      flush=True)
                if action == 'quit':
                    break
        else:
            print(plain_text(__doc__.split('\n\n')[1]), flush=True)
            for key in terminal_keys(sys.stdin):
                action = KEYS.get(key.lower())
                if action is None:
                    continue
                publisher.apply(action)
                if action == 'quit':
                    break
                print(state.describe(), flush=True)
    finally:
        publisher.close()
    return 0


def register(subparsers):
    parser = subparsers.add_parser(
        'teleop', help='drive the boat by cmd_vel from the keyboard or a script',
        description=plain_text(__doc__), formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--namespace', default=T.DEFAULT_NAMESPACE)
    parser.add_argument('--max-surge-speed', type=float, default=1.0, help='m/s')
    parser.add_argument('--max-yaw-rate', type=float, default=0.5, help='rad/s')
    parser.add_argument('--script', help='timed actions instead of keys, e.g. '
                        '"0 faster; 2 left; 4 stop; 5 quit"')
    parser.set_defaults(handler=teleop_command)
