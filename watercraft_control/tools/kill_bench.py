"""Kill-latency benchmark: from each kill cause to both switches commanded off, on the wire.

The real ``safety_node`` and ``thrust_node`` run as processes (their console scripts) and
talk over DDS on this machine only (localhost discovery, a domain of the run's own); the
stepper controller is the simulator on a pty; the shore station is ``ShoreSimulator``.  A
trial arms the boat, drives both switches ahead (``thrust/differential`` at 20 Hz), waits
until the simulated controller has received a move of both axes away from off, then causes a
kill, and measures the time until the controller has received ``AMOV`` to the off target of
BOTH axes (the bytes on the wire, time-stamped by the simulator as they arrive):

- ``trigger``: the ``safety/trigger_kill`` service is called (t0 = the call);
- ``relay``: the shore relay opens (t0 = ``safety/relay_input`` false published);
- ``heartbeat``: the shore heartbeat stops (t0 = the last heartbeat sent).

Targets: <= 100 ms from a trigger or a relay opening; <= heartbeat_timeout_s + 100 ms from
a lost heartbeat.  ``run_kill_bench()`` returns a dict (for ``watercraft bench``) and
``format_table()`` prints it; ``python -m watercraft_control.tools.kill_bench --trials 100``.

``KillChain`` is the same set-up as a harness for graph tests (test_kill_chain.py).
"""

import argparse
import bisect
import json
import os
import random
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time

CAUSES = ('trigger', 'relay', 'heartbeat')
TARGET_MS = 100.0
COMMAND = (0.6, 0.6)
COMMAND_RATE_HZ = 20.0
# After a re-arm the commander sends zero this long first: thrust_node moves only on a
# command that follows a neutral one held for its neutral_hold_s (0.2 s by default).
NEUTRAL_S = 0.4


def _console_script(name):
    candidate = os.path.join(os.path.dirname(sys.executable), name)
    if os.path.exists(candidate):
        return [candidate]
    found = shutil.which(name)
    if found:
        return [found]
    # Not installed as a script: run the node module's main.
    module = f'watercraft_control.nodes.{name}'
    return [sys.executable, '-c', f'import sys; from {module} import main; sys.exit(main())']


class KillChain:
    """Stepper simulator, shore station, commander and the two node processes.

    Parameters
    ----------
    heartbeat_timeout_s : float
        safety_node's heartbeat timeout.
    kill_timeout_s : float
        thrust_node's kill-state timeout.
    power_cycle : bool
        Also cut the simulated controller's power while the relay is open (the real relay
        does); slower, since the drive then reconnects.
    namespace : str
        Namespace of the graph.
    log_dir : str, optional
        Where the node processes' logs go (default: a temporary folder).
    flood_hz : float
        Also flood ``cmd_vel`` at this rate (``cmd_flood`` process, following the
        commander) to load thrust_node; 0 = no flood.
    """

    def __init__(self, heartbeat_timeout_s=0.5, kill_timeout_s=0.5, power_cycle=False,
                 namespace='/watercraft', log_dir=None, flood_hz=0.0):
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.kill_timeout_s = float(kill_timeout_s)
        self.power_cycle = power_cycle
        self.flood_hz = float(flood_hz)
        self.flood_report = None
        self.namespace = namespace
        self.tmp = tempfile.mkdtemp(prefix='watercraft_kill_bench_')
        self.log_dir = log_dir or self.tmp
        self.procs = {}
        self.stepper = None
        self.shore = None
        self.context = None
        self._commanding = threading.Event()
        self._armed_at = 0.0
        self._node = None
        self._executor = None
        self._thread = None
        self.off_targets = None
        # The wire as the simulated controller received it: (monotonic time, line), appended
        # from its serial thread through ``on_line``; searched without the simulator's lock
        # so that watching the wire does not slow the controller down.
        self._wire_cond = threading.Condition()
        self._wire_times = []
        self._wire_lines = []

    # -- set-up --------------------------------------------------------------------------
    def start(self):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Float32MultiArray

        from watercraft_control.core.calibration import load_calibration
        from watercraft_control.core.switch_drive import off_counts_on_wire
        from watercraft_control.sim.shore_sim import ShoreSimulator
        from watercraft_control.sim.stepper_sim import StepperSimulator
        from watercraft_msgs_py import topics
        from watercraft_msgs_py.paths import find_share_file
        from watercraft_msgs_py.qos import COMMAND_QOS
        from watercraft_msgs_py.ros_env import isolated_ros_env
        from watercraft_msgs_py.spin_thread import start_spin_thread

        calibration_file = str(find_share_file('config', 'rotary_switches.yaml'))
        calibration = load_calibration(calibration_file)
        # as on the wire: thrust_node runs with the default count offset
        self.off_targets = off_counts_on_wire(calibration)
        # A coarse motion tick: the bench needs the bytes, not fine shaft motion, and a 2 ms
        # Python loop in this process would compete with the wire time-stamping.
        self.stepper = StepperSimulator(link=os.path.join(self.tmp, 'steppers'), tick_s=0.01)
        self.stepper.on_line = self._on_wire
        self.stepper.start()

        domain_id = random.SystemRandom().randint(101, 200)
        env = isolated_ros_env(domain_id=domain_id)
        env['ROS_LOG_DIR'] = self.log_dir
        # This process talks on the same domain, localhost only.
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.env = env
        self.domain_id = domain_id
        ros = ['--ros-args', '-r', f'__ns:={self.namespace}']
        self._spawn('safety_node', ros + [
            '-p', f'heartbeat_timeout_s:={self.heartbeat_timeout_s}'])
        self._spawn('thrust_node', ros + [
            '-p', f'port:={self.stepper.port}', '-p', f'calibration_file:={calibration_file}',
            '-p', f'kill_timeout_s:={self.kill_timeout_s}'])
        if self.flood_hz > 0:
            self._spawn('cmd_flood', [sys.executable, '-m', 'watercraft_control.tools.cmd_flood',
                                      '--rate', str(self.flood_hz)] + ros, script=False)

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.shore = ShoreSimulator(namespace=self.namespace, context=self.context,
                                    rate_hz=20.0).start()
        node = rclpy.create_node('kill_bench', namespace=self.namespace, context=self.context)
        publisher = node.create_publisher(Float32MultiArray, topics.THRUST_DIFFERENTIAL,
                                          COMMAND_QOS)

        def command():
            if self._commanding.is_set():
                neutral = time.monotonic() - self._armed_at < NEUTRAL_S
                publisher.publish(Float32MultiArray(data=[0.0, 0.0] if neutral
                                                    else list(COMMAND)))

        node.create_timer(1.0 / COMMAND_RATE_HZ, command)
        from std_msgs.msg import Int8MultiArray
        self._detents_off = []          # times thrust/detents [0, 0] arrived (monotonic s)

        def detents(msg):
            if list(msg.data) == [0, 0]:
                self._detents_off.append(time.monotonic())

        node.create_subscription(Int8MultiArray, topics.THRUST_DETENTS, detents, COMMAND_QOS)
        from std_msgs.msg import Bool

        from watercraft_msgs_py.qos import LATCHED_QOS
        self._kill_true = []            # times safety/kill true arrived (republished 10 Hz)

        def kill(msg):
            if msg.data:
                self._kill_true.append(time.monotonic())

        node.create_subscription(Bool, topics.SAFETY_KILL, kill, LATCHED_QOS)
        self._node = node
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(node)
        self._thread = start_spin_thread(self._executor, self.context, 'kill_bench')
        return self

    def _spawn(self, name, args, script=True):
        log = open(os.path.join(self.log_dir, f'{name}.log'), 'w')
        command = (_console_script(name) if script else []) + args
        self.procs[name] = (subprocess.Popen(command, env=self.env, stdout=log,
                                             stderr=subprocess.STDOUT), log)

    def stop(self):
        """Stop everything this harness started (children by PID, SIGINT then SIGTERM)."""
        self._commanding.clear()
        for name, (proc, log) in list(self.procs.items()):
            self.end_process(name)
            if name == 'cmd_flood':
                self.flood_report = next((line for line in self.log_text(name).splitlines()
                                          if line.startswith('cmd_flood:')), None)
        if self.shore is not None:
            self.shore.stop()
            self.shore = None
        if self._executor is not None:
            self._executor.shutdown(timeout_sec=1.0)
            self._thread.join(2.0)
            self._node.destroy_node()
            self._executor = None
        if self.context is not None:
            import rclpy
            rclpy.try_shutdown(context=self.context)
            self.context = None
        if self.stepper is not None:
            self.stepper.stop()
            self.stepper = None

    def end_process(self, name, sig=signal.SIGINT):
        """Stop one node process by its PID (SIGCONT first, in case it was frozen)."""
        proc, log = self.procs.pop(name)
        if proc.poll() is None:
            proc.send_signal(signal.SIGCONT)
            proc.send_signal(sig)
            try:
                proc.wait(10.0)
            except subprocess.TimeoutExpired:
                proc.terminate()
                proc.wait(10.0)
        log.close()
        return proc.returncode

    def pid(self, name):
        return self.procs[name][0].pid

    def cpu_seconds(self, name):
        """User + system CPU time of a node process so far (s; Linux /proc), or None."""
        try:
            with open(f'/proc/{self.pid(name)}/stat', encoding='ascii') as stream:
                fields = stream.read().rsplit(')', 1)[1].split()
        except (OSError, KeyError, IndexError):
            return None
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')

    def log_text(self, name):
        with open(os.path.join(self.log_dir, f'{name}.log'), encoding='utf-8',
                  errors='replace') as stream:
            return stream.read()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # -- the wire ------------------------------------------------------------------------
    def _on_wire(self, line, t):
        with self._wire_cond:
            self._wire_times.append(t)
            self._wire_lines.append(line)
            self._wire_cond.notify_all()

    def first_line_time(self, predicate, since_s):
        """Time of the first line received at or after ``since_s`` matching ``predicate``."""
        with self._wire_cond:
            start = bisect.bisect_left(self._wire_times, since_s)
            times, lines = self._wire_times[start:], self._wire_lines[start:]
        for t, line in zip(times, lines):
            if predicate(line):
                return t
        return None

    def _both_axes(self, since_s, matches):
        times = []
        for axis, off in self.off_targets.items():
            prefix = f'@{axis} AMOV '

            def wanted(line, prefix=prefix, off=off):
                return line.startswith(prefix) and matches(line[len(prefix):], str(off))

            t = self.first_line_time(wanted, since_s)
            if t is None:
                return None
            times.append(t)
        return max(times)

    def motion_since(self, since_s):
        """Time both axes had been commanded away from off after ``since_s``, or None."""
        return self._both_axes(since_s, lambda steps, off: steps != off)

    def off_since(self, since_s):
        """Time both axes had been commanded to off after ``since_s``, or None."""
        return self._both_axes(since_s, lambda steps, off: steps == off)

    def wait(self, predicate, timeout_s, what):
        """Wait for ``predicate()`` to be truthy, woken by each line on the wire."""
        deadline = time.monotonic() + timeout_s
        with self._wire_cond:
            while True:
                value = predicate()
                if value:
                    return value
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    raise TimeoutError(
                        f'kill chain: {what} not seen within {timeout_s:.1f} s')
                self._wire_cond.wait(min(remaining, 0.05))

    # -- trials --------------------------------------------------------------------------
    def arm_and_drive(self, timeout_s=20.0):
        """Relay closed, heartbeat on, re-armed, commands flowing, motion on the wire.

        Returns the time (monotonic s) the wire showed both axes moving.
        """
        shore = self.shore
        if not shore.relay_closed:
            shore.close_relay()
            if self.power_cycle:
                self.stepper.power_on()
        if not shore.heartbeat_on:
            shore.start_heartbeat()
        deadline = time.monotonic() + timeout_s
        message = 'no answer'
        while time.monotonic() < deadline:
            # Short waits: a reply lost just after discovery (a known DDS race) is retried;
            # a re-arm is idempotent.
            ok, message = shore.rearm(timeout_s=min(1.0, max(0.1, deadline - time.monotonic())))
            if not ok:
                time.sleep(0.02)
                continue
            armed_at = self._armed_at = time.monotonic()
            self._commanding.set()
            # The boat can be killed again meanwhile (a stall of a loaded machine trips the
            # safety node's own watchdog): then re-arm and wait again.

            def moving_or_killed():
                moving = self.motion_since(armed_at)
                if moving:
                    return ('moving', moving)
                if shore.killed and (shore.killed_seen_s or 0.0) > armed_at:
                    return ('killed', None)
                return None

            try:
                state, moving = self.wait(
                    moving_or_killed, max(0.5, min(5.0, deadline - time.monotonic())),
                    'motion after the re-arm')
            except TimeoutError:
                message = 'no motion on the wire after the re-arm'
                continue
            if state == 'moving':
                return moving
            message = 'killed again after the re-arm'
        raise TimeoutError(f'kill chain: not armed and moving within {timeout_s:.0f} s: '
                           f'{message}')

    def trial(self, cause, timeout_s=5.0):
        """One kill from ``cause``; returns ``{'latency_ms', 'stop_ms'}`` (wire times)."""
        shore = self.shore
        self.arm_and_drive()
        if cause == 'trigger':
            t0 = time.monotonic()
            shore.trigger_kill_async()
        elif cause == 'relay':
            shore.open_relay()
            t0 = shore.relay_changed_s
        elif cause == 'heartbeat':
            shore.stop_heartbeat()
            t0 = shore.last_heartbeat_sent_s
        else:
            raise ValueError(f'unknown kill cause {cause!r}; known: {", ".join(CAUSES)}')
        t1 = self.wait(lambda: self.off_since(t0), timeout_s, f'both off after {cause}')
        if cause == 'heartbeat':
            t0 = shore.last_heartbeat_sent_s     # a beat in flight at the stop counts
        stop = self.first_line_time(lambda line: line.endswith('STOP'), t0)
        if cause == 'relay' and self.power_cycle:
            self.stepper.power_off()
        self.shore.wait_for_kill_state(True, timeout_s)
        self._commanding.clear()
        seen = next((t for t in list(self._kill_true) if t >= t0), None)
        detents_off = next((t for t in list(self._detents_off) if t >= t0), None)
        return {'latency_ms': (t1 - t0) * 1e3,
                # thrust/detents [0, 0] heard: thrust_node's kill callback has run
                'detents_ms': None if detents_off is None else (detents_off - t0) * 1e3,
                'stop_ms': None if stop is None else (stop - t0) * 1e3,
                # safety/kill true heard here: splits safety_node from thrust_node
                'kill_msg_ms': None if seen is None else (seen - t0) * 1e3}


def percentile(values, q):
    """The ``q`` quantile (0..1) of ``values`` by linear interpolation; None when empty."""
    if not values:
        return None
    ordered = sorted(values)
    position = q * (len(ordered) - 1)
    low = int(position)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (position - low)


def _load_average():
    try:
        return tuple(round(value, 2) for value in os.getloadavg())
    except OSError:
        return None


def summarise(latencies_ms, target_ms):
    """Median, 95th percentile, worst and pass/fail of a list of latencies (ms)."""
    if not latencies_ms:
        return {'trials': 0, 'median_ms': None, 'p95_ms': None, 'worst_ms': None,
                'target_ms': target_ms, 'over_target': 0, 'meets_target': False}
    worst = max(latencies_ms)
    return {'trials': len(latencies_ms), 'median_ms': statistics.median(latencies_ms),
            'p95_ms': percentile(latencies_ms, 0.95), 'worst_ms': worst,
            'target_ms': target_ms,
            'over_target': sum(1 for value in latencies_ms if value > target_ms),
            'meets_target': worst <= target_ms}


def run_kill_bench(trials=100, causes=CAUSES, heartbeat_timeout_s=0.5, power_cycle=False,
                   progress=None, flood_hz=0.0):
    """Run ``trials`` kills per cause through the real nodes; return the figures.

    Parameters
    ----------
    trials : int
        Trials per cause (100 for the documented figures).
    causes : sequence of str
        Among ``'trigger'``, ``'relay'``, ``'heartbeat'``.
    heartbeat_timeout_s : float
        safety_node's heartbeat timeout (s); the heartbeat target is this + 100 ms.
    power_cycle : bool
        Cut the simulated controller's power while the relay is open.
    progress : callable, optional
        ``progress(cause, i, result)`` after each trial.
    flood_hz : float
        Flood ``cmd_vel`` at this rate meanwhile (0 = none); the rate reached is reported.

    Returns
    -------
    dict
        ``{'kill_latency': {cause: {'trials', 'median_ms', 'p95_ms', 'worst_ms',
        'target_ms', 'over_target', 'meets_target', 'stop_median_ms', 'kill_msg_median_ms',
        'kill_msg_worst_ms', 'failures', 'failure_messages', 'latencies_ms'}},
        'heartbeat_timeout_s': ..., 'load_average': (1, 5, 15 min),
        'measured': 'AMOV to off on both axes received by the simulated controller'}``.
        The load average is there because the tail depends on what else runs.
    """
    results = {}
    chain = KillChain(heartbeat_timeout_s=heartbeat_timeout_s, power_cycle=power_cycle,
                      flood_hz=flood_hz)
    with chain:
        # Warm-up, not measured: process start-up, DDS discovery, the drive's first set-up.
        chain.arm_and_drive(timeout_s=60.0)
        chain.trial('trigger', timeout_s=10.0)
        cpu_start, wall_start = chain.cpu_seconds('thrust_node'), time.monotonic()
        for cause in causes:
            latencies, stops, messages, failures, details = [], [], [], [], []
            target = TARGET_MS + (heartbeat_timeout_s * 1e3 if cause == 'heartbeat' else 0.0)
            for i in range(int(trials)):
                try:
                    result = chain.trial(cause)
                except TimeoutError as exc:
                    failures.append(str(exc))
                    result = None
                else:
                    details.append({key: None if value is None else round(value, 3)
                                    for key, value in result.items()})
                    latencies.append(result['latency_ms'])
                    if result['stop_ms'] is not None:
                        stops.append(result['stop_ms'])
                    if result['kill_msg_ms'] is not None:
                        messages.append(result['kill_msg_ms'])
                if progress is not None:
                    progress(cause, i, result)
            summary = summarise(latencies, target)
            summary['stop_median_ms'] = statistics.median(stops) if stops else None
            summary['kill_msg_median_ms'] = statistics.median(messages) if messages else None
            summary['kill_msg_worst_ms'] = max(messages) if messages else None
            summary['latencies_ms'] = [round(value, 3) for value in latencies]
            summary['trials_detail'] = details
            summary['failures'] = len(failures)
            summary['failure_messages'] = sorted(set(failures))[:5]
            if failures:
                summary['meets_target'] = False
            results[cause] = summary
        cpu_end = chain.cpu_seconds('thrust_node')
        thrust_cpu = (None if cpu_start is None or cpu_end is None else round(
            100.0 * (cpu_end - cpu_start) / (time.monotonic() - wall_start), 1))
    return {'kill_latency': results, 'heartbeat_timeout_s': heartbeat_timeout_s,
            'thrust_node_cpu_percent': thrust_cpu,
            'load_average': _load_average(), 'flood_hz': flood_hz,
            'flood': chain.flood_report,
            'measured': 'AMOV to off on both axes received by the simulated controller'}


def format_table(result):
    """The benchmark figures as a text table."""
    lines = ['kill latency: cause -> both switches commanded off (on the wire); '
             'kill msg = safety/kill true heard by the bench',
             f'{"cause":<10} {"trials":>6} {"median ms":>10} {"p95 ms":>7} {"worst ms":>9} '
             f'{"STOP ms":>8} {"kill msg ms":>12} {"target ms":>9}  result']
    for cause, s in result['kill_latency'].items():
        def fmt(value):
            return '-' if value is None else f'{value:.1f}'
        verdict = 'ok' if s['meets_target'] else f'MISSED ({s["over_target"]} over)'
        if s.get('failures'):
            verdict += f' ({s["failures"]} failed)'
        kill_msg = f'{fmt(s.get("kill_msg_median_ms"))}/{fmt(s.get("kill_msg_worst_ms"))}'
        lines.append(f'{cause:<10} {s["trials"]:>6} {fmt(s["median_ms"]):>10} '
                     f'{fmt(s["p95_ms"]):>7} {fmt(s["worst_ms"]):>9} '
                     f'{fmt(s.get("stop_median_ms")):>8} {kill_msg:>12} '
                     f'{s["target_ms"]:>9.0f}  {verdict}')
    for cause, s in result['kill_latency'].items():
        for message in s.get('failure_messages', []):
            lines.append(f'{cause} failure: {message}')
    if result.get('flood'):
        lines.append(f'(under a cmd_vel flood: {result["flood"]})')
    if result.get('thrust_node_cpu_percent') is not None:
        lines.append(f'(thrust_node CPU during the trials: {result["thrust_node_cpu_percent"]}'
                     ' % of a core)')
    if result.get('load_average'):
        lines.append(f'(load average during the run: {result["load_average"]}, '
                     f'{os.cpu_count()} CPUs)')
    return '\n'.join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog='python -m watercraft_control.tools.kill_bench',
        description='Kill latency through the real safety_node and thrust_node processes.')
    parser.add_argument('--trials', type=int, default=100, help='trials per cause')
    parser.add_argument('--causes', default=','.join(CAUSES),
                        help='comma-separated subset of ' + ', '.join(CAUSES))
    parser.add_argument('--heartbeat-timeout', type=float, default=0.5)
    parser.add_argument('--power-cycle', action='store_true',
                        help='cut the simulated controller power while the relay is open')
    parser.add_argument('--flood', type=float, default=0.0, metavar='HZ',
                        help='flood cmd_vel at HZ meanwhile (e.g. 5000)')
    parser.add_argument('--json', help='write the figures to this JSON file')
    args = parser.parse_args(argv)
    causes = [c.strip() for c in args.causes.split(',') if c.strip()]
    unknown = set(causes) - set(CAUSES)
    if unknown or args.trials < 1:
        parser.error(f'bad --causes {sorted(unknown)} or --trials {args.trials}')
    from watercraft_msgs_py.ros_env import apply_isolated_ros_env
    apply_isolated_ros_env()

    def progress(cause, i, result):
        if (i + 1) % 10 == 0 or result is None:
            print(f'  {cause}: {i + 1}/{args.trials}', file=sys.stderr, flush=True)

    result = run_kill_bench(args.trials, causes, args.heartbeat_timeout, args.power_cycle,
                            progress=progress, flood_hz=args.flood)
    print(format_table(result))
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as stream:
            json.dump(result, stream, indent=2)
    return 0 if all(s['meets_target'] for s in result['kill_latency'].values()) else 1


if __name__ == '__main__':
    sys.exit(main())
