"""The simulated shore station: heartbeat, shore relay, kill and re-arm buttons.

``watercraft sim shore`` publishes the shore heartbeat (std_msgs/Header on
``safety/heartbeat``) at a rate, drives the relay line (``safety/relay_input``; a pty has no
modem-status lines to toggle) and can stop the heartbeat, trigger a kill or ask for a
re-arm, on keys or from a script.  ``ShoreSimulator`` is the same station as a Python API
for tests, benchmarks and ``watercraft run --sim``.

Script syntax (``--script``): ``;`` or newline separated steps ``<t> <action>``, ``t`` in
seconds from the start, actions ``open``, ``close`` (relay), ``stop``, ``start``
(heartbeat), ``kill``, ``rearm``, ``quit``; ``#`` starts a comment.  Example:
``1 rearm; 5 open; 6 close; 6.5 rearm; 9 stop; 10 quit``.
"""

import math
import sys
import threading
import time

from watercraft_control.tools.terminal_keys import terminal_keys
from watercraft_msgs_py.spin_thread import start_spin_thread

DEFAULT_RATE_HZ = 10.0

ACTIONS = ('open', 'close', 'stop', 'start', 'kill', 'rearm', 'quit')
ACTION_ALIASES = {
    'open_relay': 'open', 'close_relay': 'close', 'stop_heartbeat': 'stop',
    'start_heartbeat': 'start', 'trigger': 'kill', 'trigger_kill': 'kill', 'exit': 'quit',
}
KEYS = {
    'o': 'open', 'c': 'close', 'h': 'toggle', 'k': 'kill', 'r': 'rearm', 'q': 'quit',
}
HELP = ('keys: o = open relay, c = close relay, h = stop/start heartbeat, k = trigger kill, '
        'r = re-arm, q = quit')


def parse_script(text):
    """Parse a shore script into ``[(t_s, action), ...]`` sorted by time.

    Parameters
    ----------
    text : str
        Steps ``<t> <action>`` separated by ``;`` or newlines (see the module docstring).

    Returns
    -------
    list of (float, str)
        Times in seconds from the start (stable order for equal times).

    Raises
    ------
    ValueError
        On a step that is not ``<non-negative number> <known action>``; the message quotes it.
    """
    steps = []
    for raw_line in text.replace(';', '\n').splitlines():
        line = raw_line.split('#', 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2:
            raise ValueError(f'script step {line!r}: expected "<seconds> <action>"')
        try:
            t = float(parts[0])
        except ValueError:
            raise ValueError(f'script step {line!r}: {parts[0]!r} is not a time') from None
        if not math.isfinite(t) or t < 0.0:
            raise ValueError(f'script step {line!r}: time must be >= 0')
        action = ACTION_ALIASES.get(parts[1].lower(), parts[1].lower())
        if action not in ACTIONS:
            raise ValueError(
                f'script step {line!r}: unknown action; known: {", ".join(ACTIONS)}')
        steps.append((t, action))
    return sorted(steps, key=lambda step: step[0])


def default_deadline_s(rate_hz, boat_timeout_s=0.5):
    """Deadline the heartbeat publisher offers: 2.5 periods, at most the boat's timeout."""
    return min(2.5 / float(rate_hz), float(boat_timeout_s))


class ShoreSimulator:
    """A shore station on its own rclpy node and executor thread.

    Parameters
    ----------
    namespace : str, optional
        Namespace of the boat's graph (e.g. ``'/watercraft'``); none by default.
    rate_hz : float
        Heartbeat rate (Hz).
    heartbeat : bool
        Start with the heartbeat on.
    relay_closed : bool or None
        Relay state to publish at start (None: publish nothing until ``set_relay``).
    deadline_s : float, optional
        Deadline offered on the heartbeat publisher; default ``default_deadline_s(rate_hz)``;
        0 for none (then the safety node needs ``heartbeat_qos_deadline: false``).
    context : rclpy.context.Context, optional
        An initialised context to use; by default a private one is created and shut down.

    Notes
    -----
    ``relay_input`` is published on every change and again with every heartbeat period (so
    a safety node with ``relay_input_timeout_s`` set sees it fresh).  Times recorded for
    benchmarks (``last_heartbeat_sent_s``, ``relay_changed_s``) are ``time.monotonic()``.
    """

    def __init__(self, namespace=None, rate_hz=DEFAULT_RATE_HZ, heartbeat=True,
                 relay_closed=True, deadline_s=None, context=None, node_name='shore_sim'):
        rate_hz = float(rate_hz)
        if not math.isfinite(rate_hz) or rate_hz <= 0.0:
            raise ValueError(f'heartbeat rate must be > 0 Hz, got {rate_hz!r}')
        self.namespace = namespace
        self.rate_hz = rate_hz
        self.deadline_s = default_deadline_s(rate_hz) if deadline_s is None else deadline_s
        self.node_name = node_name
        self._heartbeat_on = bool(heartbeat)
        self._relay_closed = relay_closed
        self._context = context
        self._own_context = context is None
        self._lock = threading.Lock()
        self._kill_event = threading.Condition(self._lock)
        self.killed = None                 # last safety/kill seen (None = none yet)
        self.killed_seen_s = None          # when safety/kill last turned true (monotonic)
        self.kill_causes = None            # the safety node's causes (its /diagnostics)
        self.relay_state = None            # last safety/relay seen
        self._status_out = None            # where status changes are shown (watch_status)
        self._status_shown = None
        self.heartbeats_sent = 0
        self.last_heartbeat_sent_s = None
        self.relay_changed_s = None
        self.node = None
        self._executor = None
        self._thread = None

    # -- life cycle ----------------------------------------------------------------------
    def start(self):
        """Create the node and start publishing; returns self."""
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from rclpy.clock import Clock
        from rclpy.clock import ClockType
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Bool
        from std_msgs.msg import Header
        from std_srvs.srv import Trigger

        from watercraft_msgs_py import topics
        from watercraft_msgs_py.qos import heartbeat_qos
        from watercraft_msgs_py.qos import LATCHED_QOS

        if self.node is not None:
            return self
        if self._context is None:
            self._context = Context()
            rclpy.init(context=self._context)
        kwargs = {'context': self._context}
        if self.namespace:
            kwargs['namespace'] = self.namespace
        node = rclpy.create_node(self.node_name, **kwargs)
        self._Bool, self._Header = Bool, Header
        self._hb_pub = node.create_publisher(
            Header, topics.SAFETY_HEARTBEAT, heartbeat_qos(self.deadline_s or None))
        self._relay_pub = node.create_publisher(Bool, topics.SAFETY_RELAY_INPUT, LATCHED_QOS)
        node.create_subscription(Bool, topics.SAFETY_KILL, self._kill_callback, LATCHED_QOS)
        node.create_subscription(Bool, topics.SAFETY_RELAY, self._relay_callback, LATCHED_QOS)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                 self._diagnostics_callback, 10)
        self._trigger_client = node.create_client(Trigger, topics.SAFETY_TRIGGER_KILL)
        self._rearm_client = node.create_client(Trigger, topics.SAFETY_REARM)
        self._Trigger = Trigger
        node.create_timer(1.0 / self.rate_hz, self._tick,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.node = node
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(node)
        if self._relay_closed is not None:
            self.set_relay(self._relay_closed)
        if self._heartbeat_on:
            self._send_heartbeat()
        self._thread = start_spin_thread(self._executor, self._context, 'shore_sim')
        return self

    def stop(self):
        """Stop publishing (the boat then loses the heartbeat) and destroy the node."""
        import rclpy
        if self.node is None:
            return
        self._heartbeat_on = False
        self._executor.shutdown(timeout_sec=1.0)
        if self._thread is not None:
            self._thread.join(2.0)
        self.node.destroy_node()
        self.node = None
        if self._own_context:
            rclpy.try_shutdown(context=self._context)
            self._context = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # -- cues ----------------------------------------------------------------------------
    def _tick(self):
        if self._heartbeat_on:
            self._send_heartbeat()
        if self._relay_closed is not None:
            self._relay_pub.publish(self._Bool(data=bool(self._relay_closed)))

    def _send_heartbeat(self):
        header = self._Header(frame_id='shore')
        header.stamp = self.node.get_clock().now().to_msg()
        self._hb_pub.publish(header)
        self.last_heartbeat_sent_s = time.monotonic()
        self.heartbeats_sent += 1

    @property
    def heartbeat_on(self):
        return self._heartbeat_on

    @property
    def relay_closed(self):
        return self._relay_closed

    def set_relay(self, closed):
        """Close (True) or open (False) the shore relay; published at once."""
        self._relay_closed = bool(closed)
        self.relay_changed_s = time.monotonic()
        self._relay_pub.publish(self._Bool(data=self._relay_closed))

    def open_relay(self):
        self.set_relay(False)

    def close_relay(self):
        self.set_relay(True)

    def stop_heartbeat(self):
        """Stop the heartbeat (as a cut LAN cable or a crashed shore laptop would)."""
        self._heartbeat_on = False

    def start_heartbeat(self):
        """Start the heartbeat again, with one beat at once."""
        if not self._heartbeat_on:
            self._heartbeat_on = True
            self._send_heartbeat()

    def _call(self, client, timeout_s):
        if not client.wait_for_service(timeout_sec=timeout_s):
            return False, f'service {client.srv_name} not available'
        done = threading.Event()
        future = client.call_async(self._Trigger.Request())
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout_s):
            client.remove_pending_request(future)
            return False, f'no answer from {client.srv_name} within {timeout_s:.1f} s'
        result = future.result()
        return bool(result.success), result.message

    def trigger_kill(self, timeout_s=2.0):
        """Call ``safety/trigger_kill``; returns ``(ok, message)``."""
        return self._call(self._trigger_client, timeout_s)

    def trigger_kill_async(self):
        """Send ``safety/trigger_kill`` without waiting (for latency measurements)."""
        return self._trigger_client.call_async(self._Trigger.Request())

    def rearm(self, timeout_s=2.0):
        """Call ``safety/rearm``; returns ``(ok, message)`` (the refusal's reason if refused)."""
        return self._call(self._rearm_client, timeout_s)

    # -- what the boat says --------------------------------------------------------------
    def _kill_callback(self, msg):
        now = time.monotonic()
        with self._kill_event:
            killed = bool(msg.data)
            if killed and self.killed is not True:
                self.killed_seen_s = now
            self.killed = killed
            self._kill_event.notify_all()
        self.show_status_change()

    def _relay_callback(self, msg):
        self.relay_state = bool(msg.data)

    def _diagnostics_callback(self, msg):
        for status in msg.status:
            if not status.name.endswith('safety_node'):
                continue
            values = {kv.key: kv.value for kv in status.values}
            if 'causes' in values:
                self.kill_causes = values['causes']
                self.show_status_change()

    def watch_status(self, out):
        """Show the status line now with ``out`` and again whenever it changes.

        The boat's own kills (a lost heartbeat, the relay, a stalled node) and their causes
        arrive on ``safety/kill`` and ``/diagnostics`` without any key being pressed; the
        line is shown from the executor's thread as they come.
        """
        with self._lock:
            self._status_out = out
            self._status_shown = None
        self.show_status_change()

    def show_status_change(self):
        """Show the status line if it differs from the one shown last (see watch_status)."""
        with self._lock:
            out = self._status_out
            line = self.status_line()
            if out is None or line == self._status_shown:
                return
            self._status_shown = line
        out(line)

    def wait_for_kill_state(self, killed, timeout_s=2.0):
        """Wait until ``safety/kill`` says ``killed``; returns True if it did in time."""
        deadline = time.monotonic() + timeout_s
        with self._kill_event:
            while self.killed is not killed:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return False
                self._kill_event.wait(remaining)
            return True

    def do(self, action):
        """Perform one script/key action; returns a line to show the operator."""
        action = ACTION_ALIASES.get(action, action)
        if action == 'open':
            self.open_relay()
            return 'relay OPEN'
        if action == 'close':
            self.close_relay()
            return 'relay closed'
        if action == 'stop':
            self.stop_heartbeat()
            return 'heartbeat STOPPED'
        if action == 'start':
            self.start_heartbeat()
            return 'heartbeat on'
        if action == 'toggle':
            return self.do('stop' if self._heartbeat_on else 'start')
        if action == 'kill':
            ok, message = self.trigger_kill()
            return f'kill: {message}'
        if action == 'rearm':
            ok, message = self.rearm()
            return f'rearm {"accepted" if ok else "REFUSED"}: {message}'
        if action == 'quit':
            return 'quit'
        raise ValueError(f'unknown action {action!r}')

    def status_line(self):
        if self.killed is None:
            kill = 'unknown (no safety/kill heard yet)'
        elif self.killed:
            # the causes come with the safety node's diagnostics (about 1 Hz), after the kill
            known = self.kill_causes not in (None, '', 'none')
            kill = f'KILLED ({self.kill_causes})' if known else 'KILLED'
        else:
            kill = 'armed'
        relay = 'closed' if self._relay_closed else 'OPEN'
        heartbeat = f'on ({self.rate_hz:g} Hz)' if self._heartbeat_on else 'STOPPED'
        return f'boat: {kill} | relay: {relay} | heartbeat: {heartbeat}'


def run_script(sim, steps, out=print, clock=time.monotonic, sleep=time.sleep):
    """Run parsed ``steps`` against ``sim`` on wall time; stops at ``quit`` or the end."""
    start = clock()
    for t, action in steps:
        delay = start + t - clock()
        if delay > 0:
            sleep(delay)
        out(f'{clock() - start:7.2f} s  {action:6s} -> {sim.do(action)}')
        if action == 'quit':
            return
        sim.show_status_change()
    sim.show_status_change()


def run_interactive(sim, stream=None, out=print):
    """Read keys from ``stream`` (stdin: single keys on a terminal, else lines) until q.

    Returns ``'quit'`` after the q key, ``'eof'`` when the stream ends.
    """
    stream = stream or sys.stdin
    out(HELP)
    sim.watch_status(out)
    keys = terminal_keys(stream)
    try:
        for key in keys:
            key = key.strip().lower()
            if not key:
                continue
            action = KEYS.get(key)
            if action is None:
                out(HELP)
                continue
            result = sim.do(action)
            if action == 'quit':
                return 'quit'
            out(result)
            sim.show_status_change()
        return 'eof'
    finally:
        keys.close()        # restores the terminal


def shore_command(args):
    from watercraft_msgs_py import topics
    from watercraft_msgs_py.cli import CommandError

    steps = None
    if args.script_file:
        try:
            with open(args.script_file, encoding='utf-8') as stream:
                text = stream.read()
        except OSError as exc:
            raise CommandError(f'cannot read script: {exc}') from None
        args.script = text
    if args.script:
        try:
            steps = parse_script(args.script)
        except ValueError as exc:
            raise CommandError(str(exc)) from None
    if args.rate <= 0:
        raise CommandError('--rate must be > 0')
    sim = ShoreSimulator(namespace=args.namespace, rate_hz=args.rate,
                         heartbeat=not args.no_heartbeat,
                         relay_closed=args.relay == 'closed',
                         deadline_s=args.deadline)
    with sim:
        prefix = args.namespace.rstrip('/')
        print(f'shore station: heartbeat on {prefix}/{topics.SAFETY_HEARTBEAT} at '
              f'{args.rate:g} Hz, relay on {prefix}/{topics.SAFETY_RELAY_INPUT}', flush=True)
        if steps is not None:
            sim.watch_status(lambda line: print(line, flush=True))
        if args.rearm:
            sim.wait_for_kill_state(True, timeout_s=5.0)
            print(sim.do('rearm'), flush=True)
        try:
            if steps is not None:
                run_script(sim, steps, out=lambda line: print(line, flush=True))
            elif run_interactive(sim, out=lambda line: print(line, flush=True)) == 'eof':
                # No keyboard (stdin closed or redirected): keep beating until Ctrl-C/SIGTERM.
                print('stdin closed: heartbeat runs until interrupted', flush=True)
                threading.Event().wait()
        except KeyboardInterrupt:
            pass
    return 0


def register(subparsers):
    from watercraft_msgs_py.topics import DEFAULT_NAMESPACE

    parser = subparsers.add_parser(
        'shore', help='simulated shore station: heartbeat, relay, kill and re-arm',
        description='Publish the shore heartbeat and drive the shore relay line of the boat '
        '(safety/relay_input), on keys (o/c relay, h heartbeat, k kill, r re-arm, q quit) '
        'or from a script ("1 rearm; 5 open; 6 close; 6.5 rearm; 9 stop; 10 quit").')
    parser.add_argument('--namespace', default=DEFAULT_NAMESPACE,
                        help='namespace of the boat graph (default: %(default)s)')
    parser.add_argument('--rate', type=float, default=DEFAULT_RATE_HZ,
                        help='heartbeat rate in Hz (default: %(default)s)')
    parser.add_argument('--deadline', type=float, default=None,
                        help='deadline offered on the heartbeat, s (default: 2.5 periods, at '
                        'most 0.5; 0 = none)')
    parser.add_argument('--relay', choices=('closed', 'open'), default='closed',
                        help='relay state at start (default: %(default)s)')
    parser.add_argument('--no-heartbeat', action='store_true',
                        help='start with the heartbeat stopped')
    parser.add_argument('--rearm', action='store_true',
                        help='ask the boat to re-arm once at start')
    group = parser.add_mutually_exclusive_group()
    group.add_argument('--script', help='scripted cues instead of keys, e.g. "5 open; 6 quit"')
    group.add_argument('--script-file', help='file with one "<seconds> <action>" per line')
    parser.set_defaults(handler=shore_command)
