"""Soak test of ``watercraft run --sim``: a scripted operator for minutes, unrequested kills.

``python -m watercraft_control.tools.sim_soak --minutes 10`` starts ``watercraft run --sim``
(every default node, the camera bag looped, the built-in shore station beating) as a child
process and drives it as an operator would, in cycles: re-arm (``safety/rearm``), teleop
(``TeleopPublisher``: faster, turns, slower, stop), then a kill of its own
(``safety/trigger_kill``), and again.  Every ``safety/kill`` false -> true that the
operator did not ask for is counted, with the causes safety_node reported on /diagnostics;
the shipped settings must give none.  Printed: cycles, re-arms, requested and unrequested
kills, the time the switches were commanded away from off, the load average.
"""

import argparse
import json
import os
import sys
import threading
import time

from watercraft_control.tools.teleop import TeleopState
from watercraft_msgs_py.spin_thread import start_spin_thread

# (seconds into a cycle, teleop action) after the re-arm; the kill comes at CYCLE_S.
DRIVE = ((1.0, 'faster'), (1.5, 'faster'), (2.0, 'faster'), (5.0, 'left'), (8.0, 'right'),
         (8.5, 'right'), (11.0, 'left'), (13.0, 'slower'), (15.0, 'stop'))
CYCLE_S = 17.0
REQUEST_GRACE_S = 2.0       # a kill this soon after the operator's trigger is the operator's


class SoakOperator:
    """Drives a running graph and counts its kills (its own rclpy context)."""

    def __init__(self, namespace):
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Bool
        from std_msgs.msg import Int8MultiArray

        from watercraft_control.sim.shore_sim import ShoreSimulator
        from watercraft_control.tools.teleop import TeleopPublisher
        from watercraft_msgs_py import topics
        from watercraft_msgs_py.qos import COMMAND_QOS
        from watercraft_msgs_py.qos import LATCHED_QOS

        self.context = Context()
        rclpy.init(context=self.context)
        self._lock = threading.Lock()
        self.requested_s = -1e9
        self.kills_requested = 0
        self.unrequested = []           # (time into the soak s, causes)
        self.killed = None
        self.causes = ''
        self.moving_s = 0.0
        self._moving_since = None
        self.cycle_moving_s = []        # seconds away from off, per cycle
        self.stop_reasons = {}          # thrust_node's reasons to hold off while driving
        self.driving = False
        self.recentred = 0              # times the operator centred the stick to go on
        self.start_s = time.monotonic()
        # services only: the heartbeat and the relay are run --sim's own shore station
        self.shore = ShoreSimulator(namespace=namespace, heartbeat=False, relay_closed=None,
                                    context=self.context, node_name='soak_shore').start()
        self.state = TeleopState()
        self.teleop = TeleopPublisher(self.state, namespace=namespace, context=self.context)
        self.node = rclpy.create_node('soak_watch', namespace=namespace, context=self.context)
        self.node.create_subscription(Bool, topics.SAFETY_KILL, self._kill, LATCHED_QOS)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._diag, 10)
        self.node.create_subscription(Int8MultiArray, topics.THRUST_DETENTS, self._detents,
                                      COMMAND_QOS)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = start_spin_thread(self.executor, self.context, 'sim_soak')

    def _kill(self, msg):
        now = time.monotonic()
        with self._lock:
            if msg.data and self.killed is False and now - self.requested_s > REQUEST_GRACE_S:
                self.unrequested.append([round(now - self.start_s, 2), self.causes])
            self.killed = bool(msg.data)

    def _diag(self, msg):
        for status in msg.status:
            if 'thrust_node' in status.name and self.driving:
                values = {kv.key: kv.value for kv in status.values}
                reason = values.get('stopped_reason', '?')
                if reason != 'moving allowed':
                    reason = reason.split(' (')[0]
                    with self._lock:
                        self.stop_reasons[reason] = self.stop_reasons.get(reason, 0) + 1
            if 'safety_node' in status.name:
                values = {kv.key: kv.value for kv in status.values}
                with self._lock:
                    self.causes = values.get('causes', self.causes)
                if self.unrequested and self.unrequested[-1][1] in ('', 'none'):
                    self.unrequested[-1][1] = values.get('causes', '')

    def _detents(self, msg):
        now = time.monotonic()
        moving = any(d != 0 for d in msg.data)
        with self._lock:
            if moving and self._moving_since is None:
                self._moving_since = now
            elif not moving and self._moving_since is not None:
                self.moving_s += now - self._moving_since
                self._moving_since = None

    def drive_until(self, until_s):
        """Wait until ``until_s`` as a driving operator: when teleop shows that the boat
        waits for a neutral command (teleop paused past cmd_timeout_s on a starved machine,
        and neutral-first holds the switches off), centre the stick, then push on."""
        while time.monotonic() < until_s:
            if self.driving and self.state.hint():
                held = (self.state.surge, self.state.yaw_rate)
                self.teleop.apply('stop')
                self.recentred += 1
                deadline = min(until_s, time.monotonic() + 2.0)
                while self.state.hint() and time.monotonic() < deadline:
                    time.sleep(0.05)
                if held[0] > 0:
                    self.teleop.apply('faster')
            time.sleep(min(0.05, max(0.0, until_s - time.monotonic())))

    def rearm(self, deadline_s):
        while time.monotonic() < deadline_s:
            ok, message = self.shore.rearm(timeout_s=1.0)
            if ok:
                return True
            time.sleep(0.2)             # an operator pressing r again (hold-off, discovery)
        return False

    def kill(self):
        with self._lock:
            self.requested_s = time.monotonic()
            self.kills_requested += 1
        self.shore.trigger_kill(timeout_s=2.0)

    def close(self):
        import rclpy
        self.teleop.close()
        self.shore.stop()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def run_soak(seconds, namespace='/watercraft', log_dir=None, progress=None):
    """Soak ``watercraft run --sim`` for ``seconds``; return the figures (a dict)."""
    from watercraft_msgs_py.procs import NodeProcess
    from watercraft_msgs_py.ros_env import apply_isolated_ros_env

    apply_isolated_ros_env()
    proc = NodeProcess(['watercraft', 'run', '--sim', '--namespace', namespace],
                       name='run_sim', log_dir=log_dir).start()
    operator = None
    cycles = rearms = 0
    try:
        operator = SoakOperator(namespace)
        end = time.monotonic() + seconds
        first = True
        while time.monotonic() < end:
            proc.check_running()
            if not operator.rearm(min(end, time.monotonic() + (60.0 if first else 20.0))):
                if first:
                    raise RuntimeError('run --sim could not be re-armed within 60 s: '
                                       + proc.tail())
                break
            first = False
            rearms += 1
            cycle_start = time.monotonic()
            moved_before = operator.moving_s
            operator.driving = True
            for when, action in DRIVE:
                operator.drive_until(cycle_start + when)
                operator.teleop.apply(action)
            operator.drive_until(cycle_start + CYCLE_S)
            operator.driving = False
            operator.kill()
            operator.cycle_moving_s.append(round(operator.moving_s - moved_before, 1))
            cycles += 1
            if progress is not None:
                progress(cycles, operator)
        proc.check_running()
    finally:
        if operator is not None:
            operator.close()
        code = proc.stop()
    return {'seconds': seconds, 'cycles': cycles, 'rearms': rearms,
            'kills_requested': operator.kills_requested,
            'unrequested_kills': len(operator.unrequested),
            'unrequested_detail': operator.unrequested,
            'moving_s': round(operator.moving_s, 1), 'exit_code': code,
            'cycles_without_motion': sum(1 for m in operator.cycle_moving_s if m <= 0.0),
            'recentred': operator.recentred,
            'cycle_moving_s': operator.cycle_moving_s,
            'thrust_stop_reasons_while_driving': operator.stop_reasons,
            'load_average': tuple(round(v, 2) for v in os.getloadavg()),
            'cpus': os.cpu_count()}


def format_result(result):
    lines = [f'run --sim soak: {result["seconds"]:.0f} s, {result["cycles"]} cycles, '
             f'{result["rearms"]} re-arms, {result["kills_requested"]} kills asked for, '
             f'{result["unrequested_kills"]} kill(s) nobody asked for; switches away from '
             f'off {result["moving_s"]:.0f} s; exit {result["exit_code"]}; load average '
             f'{result["load_average"]} on {result["cpus"]} CPUs']
    lines.append(f'  cycles without motion: {result["cycles_without_motion"]}; stick '
                 f'centred again to go on: {result["recentred"]}; thrust_node '
                 'holding off while driven (diagnostics samples): '
                 f'{result["thrust_stop_reasons_while_driving"] or "never"}')
    for when, causes in result['unrequested_detail']:
        lines.append(f'  unrequested kill at {when:.1f} s: {causes}')
    return '\n'.join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(prog='python -m watercraft_control.tools.sim_soak',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--json', help='write the figures to this JSON file')
    args = parser.parse_args(argv)
    if not args.minutes > 0:
        parser.error('--minutes must be > 0')

    def progress(cycles, operator):
        print(f'  cycle {cycles}: unrequested kills so far {len(operator.unrequested)}',
              file=sys.stderr, flush=True)

    result = run_soak(args.minutes * 60.0, progress=progress)
    print(format_result(result))
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as stream:
            json.dump(result, stream, indent=2)
    return 0 if result['unrequested_kills'] == 0 and result['cycles'] > 0 else 1


if __name__ == '__main__':
    sys.exit(main())
