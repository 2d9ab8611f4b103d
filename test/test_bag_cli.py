"""``watercraft bag info | play | record`` and the in-process player and recorder."""

import signal

from graph_fixtures import bag_player  # noqa: F401 - fixture
from graph_fixtures import graph_node  # noqa: F401 - fixture
from graph_fixtures import node_processes  # noqa: F401 - fixture
from graph_fixtures import topic_collector  # noqa: F401 - fixture
from graph_fixtures import topic_recorder  # noqa: F401 - fixture
import pytest

from watercraft_msgs_py.bag import BagWriter
from watercraft_msgs_py.bag import read_messages
from watercraft_msgs_py.bag import read_metadata
from watercraft_msgs_py.procs import wait_for_matched
from watercraft_msgs_py.testing import wait_for
from watercraft_vision.tools.cli import main as watercraft_main

# Most of these start processes and talk over DDS.
pytestmark = pytest.mark.graph

T0 = 1_700_000_000_000_000_000
# The console script users run (``python -m watercraft_vision.tools.cli`` would work as well).
WATERCRAFT = ['watercraft']


def write_chatter_bag(path, n=11, period_ns=100_000_000, topic='/wc_test/chatter'):
    from std_msgs.msg import String

    from watercraft_msgs_py.qos import COMMAND_QOS

    with BagWriter(path) as bag:
        bag.add_topic(topic, 'std_msgs/msg/String', qos=COMMAND_QOS)
        for i in range(n):
            bag.write(topic, T0 + i * period_ns, String(data=f'msg {i}'))
    return path


# -- info ------------------------------------------------------------------------------------


def test_info_prints_topics_types_counts_duration_rate(tmp_path, capsys):
    from sensor_msgs.msg import Image

    path = write_chatter_bag(tmp_path / 'b', n=11, period_ns=100_000_000)
    with BagWriter(tmp_path / 'img') as bag:
        bag.add_topic('/cam', 'sensor_msgs/msg/Image')
        for i in range(5):
            bag.write('/cam', T0 + i * 250_000_000, Image(width=2, height=1, step=2,
                                                          encoding='mono8', data=b'ab'))
    assert watercraft_main(['bag', 'info', str(path)]) == 0
    out = capsys.readouterr().out
    assert 'metadata version 9' in out
    assert 'Duration:     1.000 s' in out
    assert 'Messages:     11' in out
    line = next(ln for ln in out.splitlines() if '/wc_test/chatter' in ln)
    assert 'std_msgs/msg/String' in line and ' 11 msgs' in line and '10.00 Hz' in line
    assert watercraft_main(['bag', 'info', '--json', str(tmp_path / 'img')]) == 0
    import json

    info = json.loads(capsys.readouterr().out)
    assert info['message_count'] == 5 and info['duration_s'] == pytest.approx(1.0)
    assert info['topics'] == [{'name': '/cam', 'type': 'sensor_msgs/msg/Image', 'count': 5,
                               'rate_hz': pytest.approx(4.0)}]


@pytest.mark.parametrize('make, expected', [
    (lambda p: p / 'missing', 'no bag at'),
    (lambda p: (p / 'x.txt').write_text('hi') and p / 'x.txt', 'not a bag'),
    (lambda p: (p / 'e.mcap').write_bytes(b'') is not None and p / 'e.mcap', 'empty'),
])
def test_info_errors_are_one_line_not_a_traceback(tmp_path, capsys, make, expected):
    path = make(tmp_path)
    assert watercraft_main(['bag', 'info', str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith('watercraft: error: ') and expected in err
    assert 'Traceback' not in err


def test_info_truncated_bag_in_a_subprocess(tmp_path, node_processes):  # noqa: F811
    path = write_chatter_bag(tmp_path / 'b')
    mcap = next(path.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[:-40])
    proc = node_processes(WATERCRAFT + ['bag', 'info', str(path)], name='info')
    assert proc.wait(60) == 2
    err = proc.stderr_text()
    assert 'truncated' in err and 'Traceback' not in err


# -- record ------------------------------------------------------------------------------------


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_record_interrupted_keeps_every_acknowledged_message(
        tmp_path, graph_node, node_processes, sig):  # noqa: F811
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from watercraft_msgs_py.qos import COMMAND_QOS
    from watercraft_msgs_py.qos import IMAGE_RELIABLE_QOS
    from watercraft_msgs_py.qos import LATCHED_QOS

    # The latched publisher exists before the recorder: its one message must still be caught.
    latched = graph_node.create_publisher(String, '/wc_rec/state', LATCHED_QOS)
    latched.publish(String(data='armed'))
    chatter = graph_node.create_publisher(String, '/wc_rec/chatter', COMMAND_QOS)
    images = graph_node.create_publisher(Image, '/wc_rec/image', IMAGE_RELIABLE_QOS)
    out = tmp_path / 'recorded'
    proc = node_processes(WATERCRAFT + ['bag', 'record', str(out), '/wc_rec/chatter',
                                        'wc_rec/image', '/wc_rec/state'], name='recorder')
    for pub in (latched, chatter, images):
        wait_for_matched(pub, 1, timeout_s=30, processes=[proc])
    sent = [f'message {i}' for i in range(50)]
    for text in sent:
        chatter.publish(String(data=text))
    frame = Image(width=640, height=480, encoding='rgb8', step=1920,
                  data=bytes(range(256)) * 3600)
    for _ in range(4):
        images.publish(frame)
        assert images.wait_for_all_acked()
    assert chatter.wait_for_all_acked()
    proc.send_signal(sig)
    assert proc.wait(30) == 0, proc.tail()
    stdout = proc.stdout_text()
    recorded = int(stdout.strip().splitlines()[-1].split()[1])  # 'recorded N messages ...'
    got = list(read_messages(out))
    assert recorded == len(got) == len(sent) + 4 + 1
    by_topic = {}
    for topic, _, _, msg in got:
        by_topic.setdefault(topic, []).append(msg)
    assert [m.data for m in by_topic['/wc_rec/chatter']] == sent
    assert [m.data for m in by_topic['/wc_rec/state']] == ['armed']
    assert all(m == frame for m in by_topic['/wc_rec/image']) and \
        len(by_topic['/wc_rec/image']) == 4
    stamps = [t for _, _, t, _ in got]
    assert stamps == sorted(stamps)
    meta = read_metadata(out)
    assert meta['version'] == 9
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
           for t in meta['topics_with_message_count']}
    assert qos['/wc_rec/state'][0]['durability'] == 'transient_local'
    assert qos['/wc_rec/chatter'][0]['reliability'] == 'reliable'
    assert '/wc_rec/chatter: 50' in stdout


def test_record_needs_topics(capsys, tmp_path):
    assert watercraft_main(['bag', 'record', str(tmp_path / 'x')]) == 2
    assert 'give the topics' in capsys.readouterr().err


def test_record_refuses_existing_output(capsys, tmp_path):
    (tmp_path / 'x').mkdir()
    assert watercraft_main(['bag', 'record', str(tmp_path / 'x'), '/a']) == 2
    assert 'exists already' in capsys.readouterr().err


# -- play --------------------------------------------------------------------------------------


@pytest.mark.parametrize('rate', [1.0, 2.5])
def test_play_keeps_recorded_timing_at_rate(tmp_path, node_processes,  # noqa: F811
                                            topic_collector, rate):  # noqa: F811
    from std_msgs.msg import String

    path = write_chatter_bag(tmp_path / 'b', n=11, period_ns=100_000_000,
                             topic='/wc_play/chatter')
    collector = topic_collector('/wc_play/chatter', String)
    proc = node_processes(WATERCRAFT + ['bag', 'play', str(path), '--rate', str(rate),
                                        '--wait-for-subscribers', '1'], name='player')
    msgs = collector.wait_for_count(11, timeout_s=60)
    assert [m.data for m in msgs] == [f'msg {i}' for i in range(11)]
    assert proc.wait(30) == 0, proc.tail()
    assert 'played 11 messages' in proc.stdout_text()
    # Judged by the send times (the publisher's source timestamps): a receiving thread
    # starved on a loaded machine takes the first message late and shortens its own span.
    sent = collector.source_times
    span = sent[10] - sent[0]
    expected = 1.0 / rate
    # Never early; late by scheduling only (generous bound for a loaded 2-core machine).
    assert expected * 0.95 <= span <= expected + 1.5, span
    # Paced, not bunched: the median gap is the recorded one (the player's thread of a
    # loaded machine may send two messages together now and then, so not every gap).
    gaps = sorted(b - a for a, b in zip(sent, sent[1:]))
    assert gaps[len(gaps) // 2] > 0.1 / rate * 0.8, gaps


def test_play_as_fast_as_subscribers_ignores_timing(tmp_path, node_processes,  # noqa: F811
                                                    topic_collector):  # noqa: F811
    from std_msgs.msg import String

    # 200 messages recorded 10 s apart: 33 minutes at the recorded timing.
    path = write_chatter_bag(tmp_path / 'b', n=200, period_ns=10_000_000_000,
                             topic='/wc_fast/chatter')
    collector = topic_collector('/wc_fast/chatter', String, qos=200)
    proc = node_processes(WATERCRAFT + ['bag', 'play', str(path), '--as-fast-as-subscribers'],
                          name='player')
    msgs = collector.wait_for_count(200, timeout_s=60)
    assert [m.data for m in msgs] == [f'msg {i}' for i in range(200)]
    assert proc.wait(30) == 0, proc.tail()


def test_play_publishes_clock(tmp_path, node_processes, topic_collector):  # noqa: F811
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    path = write_chatter_bag(tmp_path / 'b', n=6, period_ns=100_000_000,
                             topic='/wc_clock/chatter')
    clock = topic_collector('/clock', Clock, qos=1000)
    chatter = topic_collector('/wc_clock/chatter', String)
    node_processes(WATERCRAFT + ['bag', 'play', str(path), '--clock', '50',
                                 '--wait-for-subscribers', '1'], name='player')
    chatter.wait_for_count(6, timeout_s=60)

    def stamps():
        return [m.clock.sec * 1_000_000_000 + m.clock.nanosec for m in list(clock.messages)]

    # the clock is set to each message's time: the last message's time arrives too (on its
    # own topic, so possibly just after the last chatter message)
    wait_for(lambda: T0 + 5 * 100_000_000 in stamps(), 30, description='last clock tick')
    seen = stamps()
    assert seen == sorted(seen)
    assert T0 <= seen[0] and seen[-1] <= T0 + 5 * 100_000_000


def test_play_unknown_topic_is_an_error(tmp_path, capsys):
    path = write_chatter_bag(tmp_path / 'b')
    assert watercraft_main(['bag', 'play', str(path), '--topics', '/nope']) == 2
    assert 'no topic /nope' in capsys.readouterr().err


# -- in process: player into recorder through DDS -------------------------------------------


def test_player_into_recorder_in_process(tmp_path, bag_player, topic_recorder):  # noqa: F811
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from watercraft_msgs_py.qos import IMAGE_QOS
    from watercraft_msgs_py.qos import LATCHED_QOS

    src = tmp_path / 'src'
    with BagWriter(src) as bag:
        bag.add_topic('/wc_ip/image', 'sensor_msgs/msg/Image', qos=IMAGE_QOS)
        bag.add_topic('/wc_ip/info', 'std_msgs/msg/String', qos=LATCHED_QOS)
        bag.write('/wc_ip/info', T0, String(data='camera 0'))
        for i in range(20):
            bag.write('/wc_ip/image', T0 + (i + 1) * 50_000_000,
                      Image(width=4, height=2, step=4, encoding='mono8', data=bytes([i] * 8)))
    recorder = topic_recorder(tmp_path / 'copy', ['/wc_ip/image', '/wc_ip/info'])
    player = bag_player(src, as_fast_as_subscribers=True, subscriber_timeout_s=30)
    assert player.wait(60)
    assert player.published == 21
    wait_for(lambda: recorder.count == 21, 30, description='21 messages recorded')
    assert recorder.stop() == 21
    original = [(t, d) for t, _, _, d in read_messages(src, deserialize=False)]
    copied = [(t, d) for t, _, _, d in read_messages(tmp_path / 'copy', deserialize=False)]
    assert sorted(copied) == sorted(original)
    assert [d for t, d in copied if t == '/wc_ip/image'] == \
        [d for t, d in original if t == '/wc_ip/image']
    # Played as fast as subscribers: reliable, so the copy says what the player offered.
    meta = read_metadata(tmp_path / 'copy')
    offered = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles'][0]
               for t in meta['topics_with_message_count']}
    assert offered['/wc_ip/image']['reliability'] == 'reliable'
    assert offered['/wc_ip/info']['durability'] == 'transient_local'


def test_player_loop_and_remap(tmp_path, bag_player, topic_collector):  # noqa: F811
    from std_msgs.msg import String

    path = write_chatter_bag(tmp_path / 'b', n=3, period_ns=10_000_000, topic='/wc_loop/a')
    collector = topic_collector('/wc_loop/renamed', String)
    player = bag_player(path, loop=True, rate=4.0, wait_for_subscribers=1,
                        remap={'/wc_loop/a': '/wc_loop/renamed'})
    assert player.topics == {'/wc_loop/a': '/wc_loop/renamed'}
    msgs = collector.wait_for_count(7, timeout_s=30)  # more than one pass through the bag
    assert [m.data for m in msgs[:7]] == ['msg 0', 'msg 1', 'msg 2'] * 2 + ['msg 0']
    assert not player.done.is_set()
    player.stop()
    assert player.wait(10)


def test_recorder_all_topics_with_exclude(tmp_path, graph_node, topic_recorder):  # noqa: F811
    from std_msgs.msg import Bool
    from std_msgs.msg import String

    keep = graph_node.create_publisher(String, '/wc_all/keep', 10)
    drop = graph_node.create_publisher(Bool, '/wc_all/drop', 10)
    hidden = graph_node.create_publisher(Bool, '/wc_all/_hidden', 10)
    recorder = topic_recorder(tmp_path / 'all', all_topics=True,
                              exclude=r'^/(rosout|parameter_events)$|/drop$')
    wait_for_matched(keep, 1, timeout_s=30)
    keep.publish(String(data='kept'))
    drop.publish(Bool(data=True))
    hidden.publish(Bool(data=True))
    wait_for(lambda: recorder.count >= 1, 30, description='a message recorded')
    assert recorder.stop() == 1
    assert drop.get_subscription_count() == 0 and hidden.get_subscription_count() == 0
    assert [(t, m.data) for t, _, _, m in read_messages(tmp_path / 'all')] == \
        [('/wc_all/keep', 'kept')]


def test_recover_command(tmp_path, capsys):
    path = write_chatter_bag(tmp_path / 'b', n=5)
    mcap = next(path.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[:-30])  # footer gone
    # only the summary is cut: every message is kept (exit status 0), the damage reported
    assert watercraft_main(['bag', 'recover', str(path), str(tmp_path / 'fixed')]) == 0
    captured = capsys.readouterr()
    assert 'recovered 5 messages' in captured.out and 'damaged' in captured.out
    assert 'DAMAGE (no message lost)' in captured.err and 'summary' in captured.err
    assert [m.data for _, _, _, m in read_messages(tmp_path / 'fixed')] == \
        [f'msg {i}' for i in range(5)]


def test_record_killed_keeps_what_is_older_than_the_chunk_interval(
        tmp_path, graph_node, node_processes):  # noqa: F811
    """SIGKILL of `bag record` during a 1 kHz stream: the file holds the older messages."""
    import time

    from std_msgs.msg import UInt64

    from watercraft_msgs_py.bag import recover_bag
    from watercraft_msgs_py.qos import COMMAND_QOS

    interval = 0.3
    pub = graph_node.create_publisher(UInt64, '/wc_kill/counter', COMMAND_QOS)
    out = tmp_path / 'killed'
    proc = node_processes(WATERCRAFT + ['bag', 'record', str(out), '/wc_kill/counter',
                                        '--max-chunk-interval', str(interval)],
                          name='recorder')
    wait_for_matched(pub, 1, timeout_s=30, processes=[proc])
    sent_at = []
    start = time.monotonic()
    i = 0
    while time.monotonic() - start < 2.0:  # a 1 kHz stream, generated in this thread
        pub.publish(UInt64(data=i))
        sent_at.append(time.monotonic())
        i += 1
        time.sleep(max(0.0, start + i * 1e-3 - time.monotonic()))
    proc.send_signal(signal.SIGKILL)
    killed_at = time.monotonic()
    proc.wait(30)
    result = recover_bag(out, tmp_path / 'recovered')
    assert result.lost_anything  # the file was never closed
    got = [m.data for _, _, _, m in read_messages(tmp_path / 'recovered')]
    assert got and got == sorted(set(got))
    # The file holds the stream up to the interval before the kill (and a second for
    # delivery and scheduling on a loaded machine); a size-only writer keeps none of it.
    assert sent_at[got[-1]] >= killed_at - interval - 1.0


def test_play_refuses_a_fifo_at_once(tmp_path, capsys):
    """A FIFO named like a bag would block the player's open (and SIGTERM with it)."""
    import os

    os.mkfifo(tmp_path / 'x.mcap')
    assert watercraft_main(['bag', 'play', str(tmp_path / 'x.mcap')]) == 2
    assert 'FIFO, not a regular file or a bag folder' in capsys.readouterr().err
