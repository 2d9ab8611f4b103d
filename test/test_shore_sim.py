"""The simulated shore station: script parsing, heartbeat rate and cues, CLI in a process."""

import io
import os
import signal
import subprocess
import sys
import time

import pytest

from watercraft_control.sim.shore_sim import default_deadline_s
from watercraft_control.sim.shore_sim import parse_script
from watercraft_control.sim.shore_sim import run_interactive
from watercraft_control.sim.shore_sim import run_script
from watercraft_control.sim.shore_sim import ShoreSimulator
from watercraft_msgs_py import topics
from watercraft_msgs_py.qos import LATCHED_QOS
from watercraft_msgs_py.testing import spin_until


def test_parse_script_sorted_with_aliases_and_comments():
    steps = parse_script('5 open; 1 rearm  # first\n 6.5 CLOSE\n2 stop_heartbeat;;')
    assert steps == [(1.0, 'rearm'), (2.0, 'stop'), (5.0, 'open'), (6.5, 'close')]


@pytest.mark.parametrize('text, match', [
    ('open', 'expected'), ('x open', 'not a time'), ('-1 open', '>= 0'),
    ('1 dance', 'unknown action'), ('1 open now', 'expected')])
def test_parse_script_errors_quote_the_step(text, match):
    with pytest.raises(ValueError, match=match):
        parse_script(text)


def test_default_deadline_below_the_boat_timeout():
    assert default_deadline_s(10.0) == pytest.approx(0.25)
    assert default_deadline_s(2.0) == pytest.approx(0.5)


class RecordingSim:
    """Stands in for ShoreSimulator in the pure script/key runners."""

    def __init__(self):
        self.actions = []

    def do(self, action):
        self.actions.append(action)
        return action

    def status_line(self):
        return 'status'

    def watch_status(self, out):
        out(self.status_line())

    def show_status_change(self):
        pass


def test_run_script_waits_until_each_time():
    clock = [0.0]
    sim = RecordingSim()
    lines = []
    run_script(sim, parse_script('0.5 open; 1.5 close; 2 quit; 3 kill'), out=lines.append,
               clock=lambda: clock[0], sleep=lambda s: clock.__setitem__(0, clock[0] + s))
    assert sim.actions == ['open', 'close', 'quit']
    assert lines[0].strip().startswith('0.50 s')


def test_interactive_keys_from_a_stream():
    sim = RecordingSim()
    assert run_interactive(sim, stream=io.StringIO('o\nh\nx\nk r\nq\nc\n'),
                           out=lambda line: None) == 'quit'
    assert sim.actions == ['open', 'toggle', 'kill', 'rearm', 'quit']
    assert run_interactive(sim, stream=io.StringIO('c'), out=lambda line: None) == 'eof'


def make_listener(executor, context):
    import rclpy
    from std_msgs.msg import Bool
    from std_msgs.msg import Header

    from watercraft_msgs_py.qos import heartbeat_qos

    node = rclpy.create_node('shore_listener', context=context)
    seen = {'heartbeat': [], 'relay': []}
    node.create_subscription(Header, topics.SAFETY_HEARTBEAT,
                             lambda m: seen['heartbeat'].append(time.monotonic()),
                             heartbeat_qos(0.5))
    node.create_subscription(Bool, topics.SAFETY_RELAY_INPUT,
                             lambda m: seen['relay'].append(m.data), LATCHED_QOS)
    executor.add_node(node)
    return seen


@pytest.mark.graph
def test_heartbeat_at_rate_and_cues(executor, ros_context):
    seen = make_listener(executor, ros_context)
    with ShoreSimulator(context=ros_context, rate_hz=20.0) as sim:
        spin_until(executor, lambda: len(seen['heartbeat']) >= 11, 5.0, 'heartbeats')
        beats = seen['heartbeat'][-10:]
        period = (beats[-1] - beats[0]) / 9
        assert 0.025 < period < 0.1                # 20 Hz, loose for a loaded machine
        assert seen['relay'] and seen['relay'][-1] is True
        sim.open_relay()
        spin_until(executor, lambda: seen['relay'][-1] is False, 5.0, 'relay open')
        sim.stop_heartbeat()
        count = sim.heartbeats_sent
        stopped_at = time.monotonic()
        spin_until(executor, lambda: time.monotonic() - stopped_at > 0.3, 5.0, 'a while')
        assert sim.heartbeats_sent == count
        sim.start_heartbeat()
        spin_until(executor, lambda: seen['heartbeat'][-1] > stopped_at + 0.3, 5.0,
                   'heartbeat again')


@pytest.mark.graph
def test_services_against_a_real_safety_node(executor, ros_context):
    from rclpy.parameter import Parameter

    from watercraft_control.nodes.safety_node import SafetyNode

    # No hold-off here: this test is about the calls, not the timing of re-arms.
    node = SafetyNode(context=ros_context,
                      parameter_overrides=[Parameter('rearm_holdoff_s', value=0.0)])
    executor.add_node(node)
    with ShoreSimulator(context=ros_context) as sim:
        # The safety node spins in the test's executor; the sim's calls wait in this thread,
        # so drive the executor while the sim waits for its answer in another thread.
        import threading
        result = {}

        def call(name):
            result[name] = getattr(sim, name)(timeout_s=5.0)

        spin_until(executor, lambda: node.heartbeats > 0 and node.latch.relay_closed, 5.0,
                   'heartbeat and relay seen')
        for name in ('rearm', 'trigger_kill', 'rearm'):
            thread = threading.Thread(target=call, args=(name,))
            thread.start()
            spin_until(executor, lambda: not thread.is_alive(), 10.0, f'{name} answered')
            assert result[name][0], result[name]
            if name == 'trigger_kill':
                spin_until(executor, lambda: sim.killed is True, 5.0, 'sim sees the kill')
        spin_until(executor, lambda: sim.killed is False, 5.0, 'sim sees the boat armed')
        sim.open_relay()
        thread = threading.Thread(target=call, args=('rearm',))
        thread.start()
        spin_until(executor, lambda: not thread.is_alive(), 10.0, 'refused rearm answered')
        ok, message = result['rearm']
        assert not ok and 'relay open' in message


@pytest.mark.graph
def test_cli_script_in_a_process(executor, ros_context):
    seen = make_listener(executor, ros_context)
    proc = subprocess.Popen(
        [sys.executable, '-m', 'watercraft_vision.tools.cli', 'sim', 'shore', '--namespace', '/',
         '--rate', '20', '--script', '4 open; 8 quit'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    try:
        # the script gives discovery 4 s before it acts (a loaded machine starts slowly)
        spin_until(executor, lambda: seen['heartbeat'] and seen['relay'], 30.0,
                   'heartbeat and relay from the CLI')
        spin_until(executor, lambda: seen['relay'][-1] is False, 20.0, 'scripted open')
        # The script's quit ends the process by itself.
        spin_until(executor, lambda: proc.poll() is not None, 30.0, 'scripted quit')
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert 'open   -> relay OPEN' in out
    assert 'quit' in out


@pytest.mark.graph
def test_status_line_follows_the_boat_without_a_key(executor, ros_context):
    from rclpy.parameter import Parameter

    from watercraft_control.nodes.safety_node import SafetyNode

    node = SafetyNode(context=ros_context, parameter_overrides=[
        Parameter('rearm_holdoff_s', value=0.0), Parameter('diagnostics_period_s', value=0.2)])
    executor.add_node(node)
    lines = []
    with ShoreSimulator(context=ros_context) as sim:
        sim.watch_status(lines.append)
        # the first line: nothing heard yet, or (the latched state may already be in) killed
        assert lines[0].startswith(('boat: unknown (no safety/kill heard yet)',
                                    'boat: KILLED')), lines[0]
        # the start-up kill and its cause reach the line by themselves
        spin_until(executor, lambda: any(line.startswith('boat: KILLED (start-up')
                                         for line in lines), 20.0, 'start-up kill shown')
        spin_until(executor, lambda: node.heartbeats > 0 and node.latch.relay_closed, 5.0,
                   'heartbeat and relay seen')
        import threading
        answer = []
        thread = threading.Thread(target=lambda: answer.append(sim.rearm(timeout_s=10.0)))
        thread.start()
        spin_until(executor, lambda: not thread.is_alive(), 20.0, 'rearm answered')
        assert answer[0][0], answer
        spin_until(executor, lambda: lines[-1].startswith('boat: armed'), 10.0, 'armed shown')
        # the boat kills itself on the lost heartbeat: no key, the line says so and why
        sim.stop_heartbeat()
        spin_until(executor, lambda: lines[-1].startswith('boat: KILLED (heartbeat'), 10.0,
                   'the own kill of the boat and its cause shown')
        assert len(lines) == len(set(lines)), 'each line once'
