"""NodeProcess and the graph waits: children in the isolated domain, stopped by PID."""

import os
import sys
import textwrap

from graph_fixtures import bag_player  # noqa: F401 - fixture
from graph_fixtures import graph_node  # noqa: F401 - fixture
from graph_fixtures import node_processes  # noqa: F401 - fixture
from graph_fixtures import topic_collector  # noqa: F401 - fixture
from graph_fixtures import topic_recorder  # noqa: F401 - fixture
import pytest

from watercraft_msgs_py.procs import NodeProcess
from watercraft_msgs_py.procs import NodeProcessError
from watercraft_msgs_py.procs import resolve_command
from watercraft_msgs_py.procs import wait_for_node
from watercraft_msgs_py.procs import wait_for_subscribers
from watercraft_msgs_py.procs import wait_for_topic
from watercraft_msgs_py.testing import wait_for

pytestmark = pytest.mark.graph

# A small talker node: publishes std_msgs/String on /procs_test/chatter until SIGINT/SIGTERM,
# exiting 0 on either (as the project's node mains do).
TALKER = textwrap.dedent("""
    import signal, sys
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import String

    def on_term(signum, frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, on_term)
    rclpy.init(args=sys.argv)
    node = rclpy.create_node('procs_talker')
    pub = node.create_publisher(String, '/procs_test/chatter', 10)
    sub = node.create_subscription(String, '/procs_test/listen', lambda m: None, 10)
    count = [0]
    def tick():
        count[0] += 1
        pub.publish(String(data=f'hello {count[0]}'))
    node.create_timer(0.05, tick)
    print('talker up', flush=True)
    sys.stderr.write('talker log line\\n')
    sys.stderr.flush()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print('talker stopped cleanly', flush=True)
""")


def talker(name='talker'):
    return [sys.executable, '-c', TALKER, '--ros-args', '-r', f'__node:={name}']


def test_child_runs_in_our_isolated_domain(node_processes):  # noqa: F811
    code = ('import os; print(os.environ["ROS_DOMAIN_ID"], '
            'os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"], os.getpgid(0) == os.getpid())')
    proc = node_processes([sys.executable, '-c', code], name='envcheck')
    assert proc.wait(30) == 0
    domain, discovery, own_group = proc.stdout_text().split()
    assert domain == os.environ['ROS_DOMAIN_ID']
    assert discovery == 'LOCALHOST'
    assert own_group == 'True'


def test_extra_env_is_passed(node_processes):  # noqa: F811
    proc = node_processes([sys.executable, '-c', 'import os; print(os.environ["WC_X"])'],
                          env={'WC_X': 'forty-two'})
    assert proc.wait(30) == 0
    assert proc.stdout_text().strip() == 'forty-two'


def test_talker_seen_in_graph_and_stopped_by_sigint(graph_node, topic_collector,  # noqa: F811
                                                    tmp_path):
    from std_msgs.msg import String

    proc = NodeProcess(talker('procs_talker'), name='talker', log_dir=tmp_path)
    with proc:
        assert proc.running and proc.pid > 0
        types = wait_for_topic(graph_node, '/procs_test/chatter', timeout_s=20,
                               msgtype='std_msgs/msg/String', processes=[proc])
        assert types == ['std_msgs/msg/String']
        wait_for_node(graph_node, 'procs_talker', timeout_s=20, processes=[proc])
        wait_for_subscribers(graph_node, '/procs_test/listen', timeout_s=20, processes=[proc])
        collector = topic_collector('/procs_test/chatter', String)
        msgs = collector.wait_for_count(3, timeout_s=20)
        assert all(m.data.startswith('hello ') for m in msgs)
        status = proc.stop(timeout=15)
    assert status == 0
    assert 'talker stopped cleanly' in proc.stdout_text()
    assert 'talker log line' in proc.stderr_text()
    assert proc.stderr_path.parent == tmp_path


def test_sigterm_when_sigint_is_ignored(tmp_path):
    code = ('import signal, sys, time\n'
            'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
            'def term(s, f):\n'
            '    print("got SIGTERM", flush=True); sys.exit(3)\n'
            'signal.signal(signal.SIGTERM, term)\n'
            'print("ready", flush=True)\n'
            'while True:\n'
            '    time.sleep(1)\n')
    proc = NodeProcess([sys.executable, '-c', code], name='stubborn', log_dir=tmp_path).start()
    wait_for(lambda: 'ready' in proc.stdout_text(), 20, description='child ready')
    assert proc.stop(timeout=1.0) == 3
    assert 'got SIGTERM' in proc.stdout_text()


def test_process_that_ignores_both_is_reported_not_killed(tmp_path):
    release = tmp_path / 'release'
    code = ('import os, signal, time\n'
            'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
            'signal.signal(signal.SIGTERM, signal.SIG_IGN)\n'
            'print("ready", flush=True)\n'
            f'while not os.path.exists({str(release)!r}):\n'
            '    time.sleep(0.02)\n')
    proc = NodeProcess([sys.executable, '-c', code], name='deaf', log_dir=tmp_path).start()
    try:
        wait_for(lambda: 'ready' in proc.stdout_text(), 20, description='child ready')
        with pytest.raises(NodeProcessError, match='did not stop'):
            proc.stop(timeout=0.3)
        assert proc.running
    finally:
        release.touch()  # the test double ends itself: never SIGKILL
        assert proc.wait(20) == 0


def test_dead_child_is_reported_with_its_stderr(graph_node, tmp_path):  # noqa: F811
    code = 'import sys; sys.stderr.write("boom: no camera\\n"); sys.exit(4)'
    proc = NodeProcess([sys.executable, '-c', code], name='crasher', log_dir=tmp_path).start()
    with pytest.raises(NodeProcessError, match='boom: no camera'):
        wait_for_topic(graph_node, '/never/there', timeout_s=20, processes=[proc])
    assert proc.returncode == 4


def test_wait_for_topic_times_out(graph_node):  # noqa: F811
    with pytest.raises(TimeoutError, match='/procs_test/absent'):
        wait_for_topic(graph_node, '/procs_test/absent', timeout_s=0.2)


def test_unknown_command():
    with pytest.raises(NodeProcessError, match='not found'):
        resolve_command(['no_such_watercraft_node_xyz'])
    assert resolve_command(['watercraft', '--help'])[0].endswith('watercraft')


# A relay node as a separate process: /wc_graph/in -> '<data> seen' on /wc_graph/out.
RELAY = textwrap.dedent("""
    import sys
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    rclpy.init(args=sys.argv)
    node = rclpy.create_node('relay')
    qos = QoSProfile(depth=100, history=HistoryPolicy.KEEP_ALL,
                     reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(String, '/wc_graph/out', qos)
    node.create_subscription(String, '/wc_graph/in',
                             lambda m: pub.publish(String(data=m.data + ' seen')), qos)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
""")


def test_graph_harness_play_into_node_and_record(tmp_path, node_processes,  # noqa: F811
                                                 graph_node, bag_player,  # noqa: F811
                                                 topic_recorder):  # noqa: F811
    """The pattern of the graph tests: node process, bag in, recorded output, stop by PID."""
    from std_msgs.msg import String

    from watercraft_msgs_py.bag import BagWriter
    from watercraft_msgs_py.bag import read_messages

    src = tmp_path / 'in'
    with BagWriter(src) as bag:
        bag.add_topic('/wc_graph/in', 'std_msgs/msg/String')
        for i in range(30):
            bag.write('/wc_graph/in', 1_700_000_000_000_000_000 + i * 1_000_000,
                      String(data=f'frame {i}'))
    relay = node_processes([sys.executable, '-c', RELAY], name='relay')
    wait_for_topic(graph_node, '/wc_graph/out', timeout_s=30, processes=[relay])
    recorder = topic_recorder(tmp_path / 'out', ['/wc_graph/out'])
    wait_for(lambda: recorder.subscribed == ['/wc_graph/out'], 30,
             description='recorder subscribed')
    wait_for_subscribers(graph_node, '/wc_graph/out', timeout_s=30, processes=[relay])
    player = bag_player(src, as_fast_as_subscribers=True, subscriber_timeout_s=30)
    assert player.wait(60) and player.published == 30
    wait_for(lambda: recorder.count == 30, 30, description='30 relayed messages recorded')
    assert recorder.stop() == 30
    assert relay.stop(timeout=15) == 0
    out = [m.data for _, _, _, m in read_messages(tmp_path / 'out')]
    assert out == [f'frame {i} seen' for i in range(30)]


# A slow best-effort depth-1 node, like the vision nodes: drops what arrives while busy.
SLOW_RELAY = textwrap.dedent("""
    import sys, time
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    rclpy.init(args=sys.argv)
    node = rclpy.create_node('slow_relay')
    pub = node.create_publisher(String, '/wc_pace/out', 10)
    def work(msg):
        time.sleep(0.02)  # stands for 20 ms of image processing
        pub.publish(String(data=msg.data + ' done'))
    node.create_subscription(String, '/wc_pace/in', work,
                             QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
""")


def test_output_pacer_feeds_a_slow_best_effort_node_without_loss(
        tmp_path, ros_context, node_processes, graph_node, bag_player,  # noqa: F811
        topic_collector):  # noqa: F811
    from std_msgs.msg import String

    from watercraft_msgs_py.bag import BagWriter
    from watercraft_msgs_py.bag.play import OutputPacer

    src = tmp_path / 'in'
    with BagWriter(src) as bag:
        bag.add_topic('/wc_pace/in', 'std_msgs/msg/String')
        for i in range(25):
            bag.write('/wc_pace/in', 1_700_000_000_000_000_000 + i, String(data=f'f{i}'))
    relay = node_processes([sys.executable, '-c', SLOW_RELAY], name='slow_relay')
    wait_for_topic(graph_node, '/wc_pace/out', timeout_s=30, processes=[relay])
    collector = topic_collector('/wc_pace/out', String)
    pacer = OutputPacer(ros_context, '/wc_pace/in', '/wc_pace/out', 'std_msgs/msg/String',
                        timeout_s=2.0)
    try:
        pacer.wait_for_publisher(30)
        collector.wait_for_publisher(30)
        player = bag_player(src, as_fast_as_subscribers=True, on_publish=pacer,
                            subscriber_timeout_s=30)
        assert player.wait(120)
        msgs = collector.wait_for_count(25, timeout_s=30)
    finally:
        pacer.close()
    assert [m.data for m in msgs] == [f'f{i} done' for i in range(25)]
    assert pacer.received == 25
    assert player.published == 25 + pacer.resent


def test_a_pacer_group_resends_what_any_output_missed_and_asks_every_pacer():
    from watercraft_msgs_py.bag.play import PacerGroup

    class Scripted:
        def __init__(self, answers):
            self.answers, self.calls, self.resent, self.timeouts = list(answers), 0, 0, 0

        def __call__(self, topic, timestamp_ns, index):
            self.calls += 1
            answer = self.answers.pop(0)
            if answer is False:
                self.resent += 1
                self.timeouts += 1
            return answer

    overlay = Scripted([None, None, None])
    obstacles = Scripted([False, None, None])       # missed the first frame once
    group = PacerGroup([overlay, obstacles])
    assert group('/in', 1, 0) is False              # published again
    assert group('/in', 1, 0) is None
    assert group('/in', 2, 1) is None
    # every pacer saw every publication, so each one's sent/received counts stay in step
    assert overlay.calls == obstacles.calls == 3
    assert (group.resent, group.timeouts) == (1, 1)
