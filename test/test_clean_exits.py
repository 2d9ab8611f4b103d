"""Commands stopped by a key, a script's quit, Ctrl-C or SIGTERM exit 0, close what they
write and leave no Fast DDS shared-memory segment behind."""

from pathlib import Path
import shutil
import signal

from exit_probe import ExitProbe
import pytest

ROOT = Path(__file__).resolve().parent.parent


def _watercraft():
    return shutil.which('watercraft')


@pytest.mark.parametrize('how', ['q', 'script quit', 'SIGINT', 'SIGTERM'])
def test_teleop_exits_cleanly(how):
    command = [_watercraft(), 'teleop']
    if how == 'script quit':
        command += ['--script', '0 faster; 0.3 quit']
    probe = ExitProbe(command)
    if how != 'script quit':
        probe.wait_output('Keys:')
    if how == 'q':
        probe.send('wq')
    elif how != 'script quit':
        probe.stop(getattr(signal, how))
    code, text, left = probe.finish()
    assert code == 0, text
    assert 'terminate called' not in text
    assert left == [], f'shared-memory segments left: {left}'


def test_replay_interrupted_closes_its_bag_and_leaves_nothing_beside_it(tmp_path):
    out = tmp_path / 'interrupted'
    # a tenth of the recorded rate: the replay is surely still playing when interrupted
    probe = ExitProbe([_watercraft(), 'replay', str(ROOT / 'bags' / 'turn_crossing'),
                       '--out', str(out), '--rate', '0.1'])
    probe.wait_output('replay: playing', timeout_s=120)
    probe.stop(signal.SIGINT)
    code, text, left = probe.finish(timeout_s=120)
    assert code == 0, text
    assert 'terminate called' not in text
    assert 'INTERRUPTED' in text
    assert (out / 'metadata.yaml').is_file() and (out / 'replay_summary.json').is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['interrupted'], 'nothing beside'
    assert (out / 'logs' / 'psi_node.stderr.log').is_file()
    assert left == [], f'shared-memory segments left: {left}'


def test_run_sim_stops_on_sigint_without_a_failed_callback():
    probe = ExitProbe([_watercraft(), 'run', '--sim'])
    probe.wait_output('the boat starts KILLED')
    # the nodes are up and publishing once the safety node has said it started killed
    probe.wait_output('killed at start-up')
    probe.stop(signal.SIGINT)
    code, text, left = probe.finish()
    assert code == 0, text
    assert 'never retrieved' not in text and 'callback failed' not in text, text
    assert 'sim camera stopped' not in text, text
    assert left == [], f'shared-memory segments left: {left}'


SLOW_CALLBACK_NODE = r"""
import gc, sys, threading
from rclpy.node import Node
from std_msgs.msg import Bool
from watercraft_msgs_py.node_main import spin_nodes

ended = threading.Event()

class Slow(Node):
    def __init__(self, **kwargs):
        super().__init__('slow_callback', **kwargs)
        self.pub = self.create_publisher(Bool, 'slow', 1)
        self.create_timer(0.05, self.tick)

    def tick(self):
        try:
            print('in callback', flush=True)
            threading.Event().wait(0.5)        # a long callback, running at the interrupt
            self.pub.publish(Bool(data=True))  # needs its node: not destroyed under it
        finally:
            ended.set()

class Ticking(Node):
    # keeps the spin waking up (so it sees the interrupt) while the slow callback runs
    def __init__(self, **kwargs):
        super().__init__('ticking', **kwargs)
        self.create_timer(0.01, lambda: None)

code = spin_nodes([Slow, Ticking], args=['x'])
ended.wait(5.0)
gc.collect()   # a failed callback's task reports here, as in a longer-lived process
sys.exit(code)
"""


def test_an_interrupt_lets_running_callbacks_finish_before_the_nodes_go():
    import sys
    probe = ExitProbe([sys.executable, '-c', SLOW_CALLBACK_NODE])
    probe.wait_output('in callback')
    probe.stop(signal.SIGINT)
    code, text, left = probe.finish()
    assert code == 0, text
    assert 'never retrieved' not in text and 'failed' not in text, text
    assert left == []


FLOODED_NODE = r"""
import sys
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from watercraft_msgs_py.node_main import spin_nodes

class Flooded(Node):
    # taking messages of many nested parts all the time: a signal lands while rclpy's C++
    # take calls back into Python to build them
    def __init__(self, **kwargs):
        super().__init__('flooded', **kwargs)
        self.pub = self.create_publisher(DiagnosticArray, 'flood', 100)
        self.create_subscription(DiagnosticArray, 'flood', lambda m: None, 100)
        self.msg = DiagnosticArray(status=[DiagnosticStatus(
            name=str(i), values=[KeyValue(key='k', value='v')] * 20) for i in range(20)])
        self.create_timer(0.001, lambda: self.pub.publish(self.msg))
        self.create_timer(0.2, lambda: print('flooding', flush=True))

    def on_shutdown(self):
        print('shutdown hook ran', flush=True)

sys.exit(spin_nodes([Flooded], args=['x'], multithreaded=False))
"""


@pytest.mark.parametrize('trial', range(10))
def test_a_signal_while_a_message_is_taken_still_ends_the_node_cleanly(trial):
    import sys
    probe = ExitProbe([sys.executable, '-c', FLOODED_NODE])
    probe.wait_output('flooding')
    probe.stop(signal.SIGINT if trial % 2 else signal.SIGTERM)
    code, text, left = probe.finish()
    assert code == 0, text
    assert 'shutdown hook ran' in text, text
    assert 'Unable to convert' not in text and 'Traceback' not in text, text
    assert left == []


@pytest.mark.parametrize('how', ['SIGINT', 'SIGTERM'])
@pytest.mark.parametrize('command, ready', [
    (['sim', 'shore'], 'shore station: heartbeat on'),
    (['bag', 'record', '{tmp}/rec', '--all'], 'recording into'),
])
def test_device_and_bag_commands_exit_cleanly(command, ready, how, tmp_path):
    probe = ExitProbe([_watercraft()] + [c.format(tmp=tmp_path) for c in command])
    probe.wait_output(ready)
    probe.stop(getattr(signal, how))
    code, text, left = probe.finish()
    assert code == 0, text
    assert 'terminate called' not in text
    assert left == [], f'shared-memory segments left: {left}'
