"""Pytest fixtures for graph tests: node processes, bag playback, recording, collecting.

Import the fixtures you use into a test module (pytest then finds them there)::

    from graph_fixtures import bag_player, graph_node, node_processes, topic_recorder  # noqa

    def test_psi_graph(node_processes, graph_node, bag_player, topic_recorder, tmp_path):
        psi = node_processes(['psi_node', '--ros-args', '-r', '__ns:=/watercraft'])
        wait_for_subscribers(graph_node, '/watercraft/camera/image_raw', processes=[psi])
        recorder = topic_recorder(tmp_path / 'out', ['/watercraft/vision/psi'])
        player = bag_player(bag_path, as_fast_as_subscribers=True)
        player.wait(30)
        count = recorder.stop()  # the bag at recorder.path is complete now

Every process is a console script started with the isolated environment (conftest set it
for this run), stopped at teardown with SIGINT by its own PID (then SIGTERM). The in-process
player and recorder run on the test's private rclpy context (``ros_context``). Waiting is on
conditions with deadlines (``watercraft_msgs_py.procs``); nothing sleeps for a fixed time.
"""

import itertools
import threading
import time

import pytest

from watercraft_msgs_py.procs import NodeProcess
from watercraft_msgs_py.procs import wait_for_matched
from watercraft_msgs_py.procs import wait_for_node  # noqa: F401 - re-exported for tests
from watercraft_msgs_py.procs import wait_for_subscribers  # noqa: F401
from watercraft_msgs_py.procs import wait_for_topic  # noqa: F401

_collector_ids = itertools.count()


@pytest.fixture
def node_processes(tmp_path):
    """Factory ``start(command, name=None, env=None) -> NodeProcess`` (started).

    All processes are stopped at teardown (SIGINT by PID, SIGTERM after 10 s); a process
    that had died on its own, or exited with a failure status, has its stderr printed.
    """
    started = []

    def start(command, name=None, env=None):
        proc = NodeProcess(command, env=env, name=name or f'proc{len(started)}',
                           log_dir=tmp_path / 'proc_logs')
        started.append(proc)
        return proc.start()

    yield start
    problems = []
    for proc in reversed(started):
        already_dead = proc.poll() is not None
        status = proc.stop(timeout=10.0)
        if already_dead or status not in (0, None, -2, 130):
            problems.append(f'--- {proc.name} (pid {proc.pid}) exit {status} '
                            f'{"(died by itself)" if already_dead else ""}\n{proc.tail(40)}')
    if problems:
        print('\n'.join(problems))


@pytest.fixture
def graph_node(ros_context):
    """A plain node on the private context for graph queries and test publishers.

    Not spun: spin it with the ``executor`` fixture (``spin_until``) or a ``TopicCollector``.
    """
    from rclpy.node import Node

    node = Node('graph_probe', context=ros_context)
    yield node
    node.destroy_node()


@pytest.fixture
def bag_player(ros_context):
    """Factory ``play(path, **BagPlayer kwargs) -> BagPlayer`` already playing in a thread.

    ``player.wait(timeout)`` waits for the end; players are stopped and closed at teardown.
    """
    from watercraft_msgs_py.bag.play import BagPlayer

    players = []

    def play(path, **kwargs):
        player = BagPlayer(ros_context, path, **kwargs)
        players.append(player)
        return player.start()

    yield play
    for player in players:
        player.close()


@pytest.fixture
def topic_recorder(ros_context):
    """Factory ``record(out_path, topics, **BagRecorder kwargs) -> BagRecorder`` (running).

    ``recorder.stop()`` closes the bag and returns the message count; teardown stops the
    rest.
    """
    from watercraft_msgs_py.bag.record import BagRecorder

    recorders = []

    def record(out_path, topics=(), **kwargs):
        recorder = BagRecorder(out_path, topics, node_or_context=ros_context, **kwargs)
        recorders.append(recorder)
        return recorder.start()

    yield record
    for recorder in recorders:
        recorder.stop()


class TopicCollector:
    """Collect the messages of one topic in memory, spinning its own node in a thread.

    Parameters
    ----------
    context : rclpy Context
    topic : str
    msg_class : type
        rclpy message class (e.g. ``sensor_msgs.msg.Image``).
    qos : QoSProfile or int
        Subscription QoS (default: reliable, depth 100).
    """

    def __init__(self, context, topic, msg_class, qos=100):
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.topic = topic
        self.messages = []
        self.times = []  # time.monotonic() at each callback
        # the publisher's send time of each (DDS source timestamp, s, system clock): what a
        # sender's pacing is judged by, whatever this thread's scheduling
        self.source_times = []
        self._cond = threading.Condition()
        self.node = Node(f'collector_{next(_collector_ids)}', context=context)
        self.subscription = self.node.create_subscription(msg_class, topic, self._callback, qos)
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.05)

    def _callback(self, msg, info):
        with self._cond:
            self.times.append(time.monotonic())
            self.source_times.append(info['source_timestamp'] / 1e9)
            self.messages.append(msg)
            self._cond.notify_all()

    def wait_for_count(self, count, timeout_s=10.0):
        """Wait until ``count`` messages arrived; return them (TimeoutError otherwise)."""
        with self._cond:
            if not self._cond.wait_for(lambda: len(self.messages) >= count, timeout_s):
                raise TimeoutError(f'{len(self.messages)} of {count} messages on '
                                   f'{self.topic} within {timeout_s:.1f} s')
            return list(self.messages)

    def wait_for_publisher(self, timeout_s=10.0):
        """Wait until a publisher is matched with this subscription."""
        wait_for_matched(self.subscription, 1, timeout_s)

    def close(self):
        self._stop.set()
        self._thread.join(5.0)
        self._executor.remove_node(self.node)
        self._executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def topic_collector(ros_context):
    """Factory ``collect(topic, msg_class, qos=100) -> TopicCollector``; closed at teardown."""
    collectors = []

    def collect(topic, msg_class, qos=100):
        collector = TopicCollector(ros_context, topic, msg_class, qos)
        collectors.append(collector)
        return collector

    yield collect
    for collector in collectors:
        collector.close()
