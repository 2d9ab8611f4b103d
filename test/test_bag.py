"""The bag layer: what BagWriter writes is a Jazzy rosbag2 bag that rosbags and mcap read back."""

import json
from pathlib import Path
import sys

import pytest

from watercraft_msgs_py.bag import bag_info
from watercraft_msgs_py.bag import BagError
from watercraft_msgs_py.bag import BagWriter
from watercraft_msgs_py.bag import ensure_type
from watercraft_msgs_py.bag import jazzy_typestore
from watercraft_msgs_py.bag import read_messages
from watercraft_msgs_py.bag import read_metadata

T0 = 1_700_000_000_000_000_000  # ns since the epoch


def sample_messages():
    """A list of (topic, msgtype, rclpy message) covering many field kinds."""
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray
    from diagnostic_msgs.msg import DiagnosticStatus
    from diagnostic_msgs.msg import KeyValue
    from geometry_msgs.msg import Point32
    from geometry_msgs.msg import PolygonStamped
    from geometry_msgs.msg import Twist
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import CameraInfo
    from sensor_msgs.msg import Image
    from sensor_msgs.msg import Imu
    from std_msgs.msg import Bool
    from std_msgs.msg import Float32MultiArray
    from std_msgs.msg import Header
    from std_msgs.msg import String

    def header(i):
        return Header(stamp=Time(sec=1_700_000_000 + i, nanosec=123 + i), frame_id='camera')

    msgs = []
    for i in range(3):
        rgb = Image(header=header(i), height=4, width=5, encoding='rgb8', step=15,
                    data=bytes((j * 7 + i) % 256 for j in range(60)))
        mono16 = Image(header=header(i), height=2, width=3, encoding='mono16',
                       is_bigendian=1, step=6, data=bytes(range(i, i + 6)))
        msgs.append(('/watercraft/camera/image_raw', 'sensor_msgs/msg/Image', rgb))
        msgs.append(('/watercraft/vision/psi', 'sensor_msgs/msg/Image', mono16))
    info = CameraInfo(header=header(0), height=480, width=640, distortion_model='plumb_bob',
                      d=[0.1, -0.2, 0.0, 0.0, 0.01],
                      k=[500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0])
    msgs.append(('/watercraft/camera/camera_info', 'sensor_msgs/msg/CameraInfo', info))
    msgs.append(('/watercraft/safety/kill', 'std_msgs/msg/Bool', Bool(data=True)))
    msgs.append(('/watercraft/text', 'std_msgs/msg/String', String(data='héllo, boat')))
    msgs.append(('/watercraft/cmd_vel', 'geometry_msgs/msg/Twist', Twist()))
    twist = Twist()
    twist.linear.x = 1.5
    twist.angular.z = -0.25
    msgs.append(('/watercraft/cmd_vel', 'geometry_msgs/msg/Twist', twist))
    poly = PolygonStamped(header=header(1))
    poly.polygon.points = [Point32(x=float(x), y=2.0 * x, z=0.0) for x in range(5)]
    msgs.append(('/watercraft/vision/horizon', 'geometry_msgs/msg/PolygonStamped', poly))
    diag = DiagnosticArray(header=header(2), status=[
        DiagnosticStatus(level=DiagnosticStatus.WARN, name='psi_node', message='slow',
                         hardware_id='cam0', values=[KeyValue(key='fps', value='4.5')]),
        DiagnosticStatus(level=DiagnosticStatus.OK, name='thrust_node', message='ok')])
    msgs.append(('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', diag))
    imu = Imu(header=header(3))
    imu.orientation.w = 1.0
    imu.orientation_covariance = [float(i) for i in range(9)]
    msgs.append(('/watercraft/imu', 'sensor_msgs/msg/Imu', imu))
    msgs.append(('/clock', 'rosgraph_msgs/msg/Clock', Clock(clock=Time(sec=5, nanosec=6))))
    arr = Float32MultiArray(data=[0.5, -1.0, 3.25])
    msgs.append(('/watercraft/array', 'std_msgs/msg/Float32MultiArray', arr))
    return msgs


def write_sample(path, msgs, qos_by_topic=None):
    qos_by_topic = qos_by_topic or {}
    with BagWriter(path) as bag:
        for topic, msgtype, _ in msgs:
            bag.add_topic(topic, msgtype, qos=qos_by_topic.get(topic))
        for i, (topic, _, msg) in enumerate(msgs):
            bag.write(topic, T0 + i * 10_000_000, msg)
    return path


@pytest.fixture
def sample_bag(tmp_path):
    msgs = sample_messages()
    return write_sample(tmp_path / 'sample', msgs), msgs


def test_round_trip_through_rclpy(sample_bag):
    path, msgs = sample_bag
    got = list(read_messages(path))
    assert len(got) == len(msgs)
    for i, ((topic, msgtype, msg), (rtopic, rtype, stamp, rmsg)) in enumerate(zip(msgs, got)):
        assert (rtopic, rtype, stamp) == (topic, msgtype, T0 + i * 10_000_000)
        assert rmsg == msg, f'message {i} on {topic} differs after the round trip'


def test_raw_bytes_are_rclpy_cdr(sample_bag):
    from rclpy.serialization import deserialize_message

    path, msgs = sample_bag
    raw = [m for _, _, _, m in read_messages(path, deserialize=False)]
    assert all(isinstance(m, bytes) for m in raw)
    # little-endian CDR encapsulation, as rclpy and rosbag2 write it
    assert all(m[:4] == b'\x00\x01\x00\x00' for m in raw)
    # rclpy leaves CDR padding bytes uninitialised, so two serialisations of one message may
    # differ in those bytes: compare what the bytes decode to, field by field
    assert [deserialize_message(r, type(m)) for r, (_, _, m) in zip(raw, msgs)] == \
        [m for _, _, m in msgs]


def test_rosbags_reads_the_same_messages(sample_bag):
    """rosbags' own Reader and CDR decoder see every field as rclpy wrote it."""
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader

    from watercraft_msgs_py.bag import message_class

    path, msgs = sample_bag
    store = jazzy_typestore()
    with Reader(path) as reader:
        assert reader.message_count == len(msgs)
        decoded = [(c.topic, c.msgtype, t, store.deserialize_cdr(d, c.msgtype))
                   for c, t, d in reader.messages()]
    assert [(t, ty) for t, ty, _, _ in decoded] == [(t, ty) for t, ty, _ in msgs]
    # Re-encoding what rosbags decoded must give back the original message.
    for (topic, msgtype, _, rb_msg), (_, _, msg) in zip(decoded, msgs):
        again = deserialize_message(bytes(store.serialize_cdr(rb_msg, msgtype)),
                                    message_class(msgtype))
        assert again == msg, topic
    image = decoded[0][3]
    assert (image.width, image.height, image.encoding) == (5, 4, 'rgb8')
    assert bytes(image.data) == bytes(msgs[0][2].data)
    diag = next(m for t, _, _, m in decoded if t == '/diagnostics')
    assert diag.status[0].values[0].value == '4.5'


def test_mcap_library_reads_the_same_messages(sample_bag):
    """The mcap library (no rosbags) sees ros2msg schemas, CDR channels and the messages."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message

    from watercraft_msgs_py.bag import message_class

    path, msgs = sample_bag
    mcap_files = list(Path(path).glob('*.mcap'))
    assert len(mcap_files) == 1
    with open(mcap_files[0], 'rb') as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        got = [(ch.topic, sc.name, m.log_time, bytes(m.data))
               for sc, ch, m in reader.iter_messages(log_time_order=True)]
    assert header.profile == 'ros2'
    assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
    assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
    expected_topics = {t for t, _, _ in msgs}
    assert {c.topic for c in summary.channels.values()} == expected_topics
    counts = {summary.channels[cid].topic: n
              for cid, n in summary.statistics.channel_message_counts.items()}
    for topic in expected_topics:
        assert counts[topic] == sum(1 for t, _, _ in msgs if t == topic)
    assert summary.statistics.message_count == len(msgs)
    assert len(got) == len(msgs)
    for i, ((topic, msgtype, data_t, data), (etopic, etype, emsg)) in enumerate(
            zip([(t, s, lt, d) for t, s, lt, d in got], msgs)):
        assert (topic, msgtype, data_t) == (etopic, etype, T0 + i * 10_000_000)
        assert deserialize_message(data, message_class(msgtype)) == emsg


def test_mcap_ros2_decoder_if_installed(sample_bag):
    try:
        from mcap_ros2.decoder import DecoderFactory
    except ImportError:
        pytest.skip('mcap-ros2-support is not installed (the raw mcap reader test covers it)')
    from mcap.reader import make_reader

    path, msgs = sample_bag
    mcap_file = next(Path(path).glob('*.mcap'))
    with open(mcap_file, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = [(ch.topic, m) for _, ch, _, m in reader.iter_decoded_messages()]
    assert [t for t, _ in decoded] == [t for t, _, _ in msgs]
    assert decoded[0][1].encoding == 'rgb8'


def test_metadata_is_version_9_with_qos_and_jazzy_hashes(tmp_path):
    from watercraft_msgs_py.qos import IMAGE_QOS
    from watercraft_msgs_py.qos import LATCHED_QOS

    msgs = sample_messages()
    path = write_sample(tmp_path / 'meta', msgs, {
        '/watercraft/camera/image_raw': IMAGE_QOS,
        '/watercraft/safety/kill': [LATCHED_QOS, LATCHED_QOS]})
    meta = read_metadata(path)
    assert meta['version'] == 9
    assert meta['storage_identifier'] == 'mcap'
    assert meta['message_count'] == len(msgs)
    assert meta['relative_file_paths'] == ['meta.mcap']
    topics = {t['topic_metadata']['name']: t for t in meta['topics_with_message_count']}
    image = topics['/watercraft/camera/image_raw']
    assert image['message_count'] == 3
    assert image['topic_metadata']['serialization_format'] == 'cdr'
    (qos,) = image['topic_metadata']['offered_qos_profiles']
    assert (qos['reliability'], qos['durability'], qos['history'], qos['depth']) == \
        ('best_effort', 'volatile', 'keep_last', 1)
    kill_qos = topics['/watercraft/safety/kill']['topic_metadata']['offered_qos_profiles']
    assert [q['durability'] for q in kill_qos] == ['transient_local'] * 2
    assert [q['reliability'] for q in kill_qos] == ['reliable'] * 2
    # The hash in the metadata is the one the installed Jazzy interfaces carry.
    for name, entry in topics.items():
        msgtype = entry['topic_metadata']['type']
        pkg, _, short = msgtype.split('/')
        description = Path(sys.prefix) / 'share' / pkg / 'msg' / f'{short}.json'
        if not description.is_file():
            continue
        hashes = {h['type_name']: h['hash_string']
                  for h in json.loads(description.read_text())['type_hashes']}
        assert entry['topic_metadata']['type_description_hash'] == hashes[msgtype], name


def test_writer_accepts_rosbags_messages_and_raw_cdr(tmp_path):
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    store = jazzy_typestore()
    rb_string = store.types['std_msgs/msg/String'](data='from rosbags')
    with BagWriter(tmp_path / 'mixed') as bag:
        bag.add_topic('/s', String)  # a class works as well as the type name
        bag.write('/s', T0, String(data='from rclpy'))
        bag.write('/s', T0 + 1, rb_string)
        bag.write('/s', T0 + 2, serialize_message(String(data='raw')))
        assert bag.message_count == 3
    got = [m.data for _, _, _, m in read_messages(tmp_path / 'mixed')]
    assert got == ['from rclpy', 'from rosbags', 'raw']
    pure = [m.data for _, _, _, m in read_messages(tmp_path / 'mixed', deserialize='rosbags')]
    assert pure == got


def test_single_mcap_file_is_a_bag(sample_bag):
    path, msgs = sample_bag
    mcap_file = next(Path(path).glob('*.mcap'))
    got = list(read_messages(mcap_file, deserialize=False))
    assert len(got) == len(msgs)
    assert bag_info(mcap_file).message_count == len(msgs)


def test_topic_filter(sample_bag):
    path, _ = sample_bag
    got = list(read_messages(path, topics=['/diagnostics', '/clock']))
    assert [t for t, _, _, _ in got] == ['/diagnostics', '/clock']
    with pytest.raises(BagError, match='no topic /nope'):
        list(read_messages(path, topics=['/nope']))


def test_bag_info(tmp_path):
    from sensor_msgs.msg import Image
    from std_msgs.msg import Bool

    path = tmp_path / 'info'
    with BagWriter(path) as bag:
        bag.add_topic('/img', 'sensor_msgs/msg/Image')
        bag.add_topic('/kill', 'std_msgs/msg/Bool')
        for i in range(11):  # 10 Hz over 1 s
            bag.write('/img', T0 + i * 100_000_000, Image(width=1, height=1, step=1,
                                                           encoding='mono8', data=b'x'))
        for i in range(3):  # 2 Hz from 0.25 s
            bag.write('/kill', T0 + 250_000_000 + i * 500_000_000, Bool(data=False))
    info = bag_info(path)
    assert info.version == 9 and info.storage == 'mcap'
    assert info.message_count == 14
    assert info.types == {'/img': 'sensor_msgs/msg/Image', '/kill': 'std_msgs/msg/Bool'}
    assert info.counts == {'/img': 11, '/kill': 3}
    assert info.start_ns == T0 and info.end_ns == T0 + 1_250_000_000
    assert info.duration_s == pytest.approx(1.25)
    rates = {t.name: t.rate_hz for t in info.topics}
    assert rates['/img'] == pytest.approx(10.0)
    assert rates['/kill'] == pytest.approx(2.0)
    text = info.format()
    assert '/img' in text and 'sensor_msgs/msg/Image' in text and '10.00 Hz' in text
    quick = bag_info(path, scan=False)
    assert quick.counts == info.counts and quick.duration_s == pytest.approx(1.25)


def test_custom_type_from_installed_msg_file(tmp_path, monkeypatch):
    """A type outside the Jazzy store is taken from share/<pkg>/msg/<Name>.msg."""
    from rosbags.typesys import get_typestore
    from rosbags.typesys import Stores

    share = tmp_path / 'prefix' / 'share' / 'boat_msgs' / 'msg'
    share.mkdir(parents=True)
    (share / 'Detent.msg').write_text('std_msgs/Header header\nint8 port\nint8 starboard\n'
                                      'boat_msgs/Note note\n')
    (share / 'Note.msg').write_text('string text\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path / 'prefix'))
    store = get_typestore(Stores.ROS2_JAZZY)
    ensure_type('boat_msgs/msg/Detent', store)
    assert 'boat_msgs/msg/Note' in store.fielddefs
    detent = store.types['boat_msgs/msg/Detent']
    note = store.types['boat_msgs/msg/Note']
    header = store.types['std_msgs/msg/Header'](
        stamp=store.types['builtin_interfaces/msg/Time'](sec=1, nanosec=2), frame_id='x')
    msg = detent(header=header, port=-2, starboard=5, note=note(text='full ahead'))
    with BagWriter(tmp_path / 'custom', typestore=store) as bag:
        bag.add_topic('/detents', 'boat_msgs/msg/Detent')
        bag.write('/detents', T0, msg)
    meta = read_metadata(tmp_path / 'custom')
    assert meta['topics_with_message_count'][0]['topic_metadata']['type_description_hash'] \
        .startswith('RIHS01_')
    (_, msgtype, _, raw), = read_messages(tmp_path / 'custom', deserialize=False)
    back = store.deserialize_cdr(raw, msgtype)
    assert (back.port, back.starboard, back.note.text) == (-2, 5, 'full ahead')
    with pytest.raises(BagError, match='not installed'):
        list(read_messages(tmp_path / 'custom'))  # no rclpy class for boat_msgs


# -- bad bags: a clear BagError, never a traceback ------------------------------------------


def test_missing_bag(tmp_path):
    with pytest.raises(BagError, match='no such file'):
        bag_info(tmp_path / 'nothing_here')


def test_empty_directory_and_file(tmp_path):
    (tmp_path / 'empty_dir').mkdir()
    with pytest.raises(BagError, match='empty directory'):
        bag_info(tmp_path / 'empty_dir')
    (tmp_path / 'empty.mcap').write_bytes(b'')
    with pytest.raises(BagError, match='empty'):
        list(read_messages(tmp_path / 'empty.mcap'))


def test_bag_without_messages(tmp_path):
    with BagWriter(tmp_path / 'nomsgs') as bag:
        bag.add_topic('/a', 'std_msgs/msg/Bool')
    info = bag_info(tmp_path / 'nomsgs')
    assert info.message_count == 0 and info.duration_s == 0.0
    assert list(read_messages(tmp_path / 'nomsgs')) == []
    with BagWriter(tmp_path / 'notopics'):
        pass
    with pytest.raises(BagError, match='no topics'):
        bag_info(tmp_path / 'notopics')


def test_foreign_files(tmp_path):
    (tmp_path / 'notes.txt').write_text('not a bag at all\n')
    with pytest.raises(BagError, match='not a bag'):
        bag_info(tmp_path / 'notes.txt')
    (tmp_path / 'fake.mcap').write_bytes(b'\x00' * 100)
    with pytest.raises(BagError, match='not a bag'):
        bag_info(tmp_path / 'fake.mcap')
    (tmp_path / 'old.bag').write_bytes(b'#ROSBAG V2.0\n' + b'\x00' * 50)
    with pytest.raises(BagError, match='ROS 1 bag'):
        bag_info(tmp_path / 'old.bag')
    folder = tmp_path / 'photos'
    folder.mkdir()
    (folder / 'a.png').write_bytes(b'\x89PNG')
    with pytest.raises(BagError, match='no metadata.yaml'):
        bag_info(folder)


def test_mcap_that_is_not_ros2(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / 'json.mcap'
    with open(path, 'wb') as f:
        writer = Writer(f)
        writer.start(profile='', library='test')
        sid = writer.register_schema('s', 'jsonschema', b'{}')
        cid = writer.register_channel('/a', 'json', sid)
        writer.add_message(cid, 1, b'{}', 1)
        writer.finish()
    with pytest.raises(BagError, match='not a ROS 2 bag'):
        bag_info(path)


def test_truncated_bag(sample_bag, tmp_path):
    path, _ = sample_bag
    mcap_file = next(Path(path).glob('*.mcap'))
    data = mcap_file.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(BagError, match='truncated'):
        list(read_messages(cut))
    mcap_file.write_bytes(data[:200])  # the directory form: metadata.yaml still says 'fine'
    with pytest.raises(BagError, match='truncated'):
        bag_info(path)


def test_damaged_metadata(sample_bag):
    path, _ = sample_bag
    (Path(path) / 'metadata.yaml').write_text('rosbag2_bagfile_information: [\n')
    with pytest.raises(BagError, match='cannot read bag'):
        bag_info(path)


def test_writer_errors(tmp_path):
    from std_msgs.msg import Bool

    (tmp_path / 'exists').mkdir()
    with pytest.raises(BagError, match='exists already'):
        BagWriter(tmp_path / 'exists').open()
    with BagWriter(tmp_path / 'w') as bag:
        with pytest.raises(BagError, match='was not added'):
            bag.write('/x', T0, Bool())
        with pytest.raises(BagError, match='unknown'):
            bag.add_topic('/y', 'no_such_pkg/msg/Thing')
        bag.add_topic('/z', 'std_msgs/msg/Bool')
        with pytest.raises(BagError, match='was added with type'):
            bag.add_topic('/z', 'std_msgs/msg/String')
    with pytest.raises(BagError, match='not open'):
        bag.write('/z', T0, Bool())


def test_closed_on_exception(tmp_path):
    """An exception (Ctrl-C) inside the block still leaves a complete, readable bag."""
    from std_msgs.msg import Bool

    with pytest.raises(KeyboardInterrupt):
        with BagWriter(tmp_path / 'interrupted') as bag:
            bag.add_topic('/k', 'std_msgs/msg/Bool')
            for i in range(5):
                bag.write('/k', T0 + i, Bool(data=bool(i % 2)))
            raise KeyboardInterrupt
    assert [m.data for _, _, _, m in read_messages(tmp_path / 'interrupted')] == \
        [False, True, False, True, False]


def test_image_stream_round_trip(tmp_path):
    """640x480 rgb8 images written at camera rate come back whole and in order (the write
    and read rates are figures of ``watercraft bag bench``, not asserted here)."""
    from sensor_msgs.msg import Image

    frames = [bytes([i]) * (640 * 480 * 3) for i in range(12)]
    with BagWriter(tmp_path / 'images') as bag:
        bag.add_topic('/img', 'sensor_msgs/msg/Image')
        for i, data in enumerate(frames):
            bag.write('/img', T0 + i * 33_000_000, Image(width=640, height=480, step=1920,
                                                         encoding='rgb8', data=data))
    back = list(read_messages(tmp_path / 'images'))
    assert [t for _, _, t, _ in back] == [T0 + i * 33_000_000 for i in range(12)]
    assert [bytes(m.data) for _, _, _, m in back] == frames


# -- recovery of a bag whose recorder never closed it -------------------------------------


def test_recover_truncated_bag_keeps_complete_prefix(tmp_path):
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from watercraft_msgs_py.bag import recover_bag
    from watercraft_msgs_py.qos import IMAGE_QOS

    src = tmp_path / 'src'
    frames = [Image(width=640, height=480, step=1920, encoding='rgb8',
                    data=bytes([i]) * (640 * 480 * 3)) for i in range(8)]
    with BagWriter(src) as bag:
        bag.add_topic('/img', 'sensor_msgs/msg/Image', qos=IMAGE_QOS)
        bag.add_topic('/note', 'std_msgs/msg/String')
        for i, frame in enumerate(frames):
            bag.write('/img', T0 + i * 100_000_000, frame)
            bag.write('/note', T0 + i * 100_000_000 + 1, String(data=f'frame {i}'))
    mcap_file = next(src.glob('*.mcap'))
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[: len(data) // 2])  # as a power cut mid-recording leaves it
    with pytest.raises(BagError, match='truncated'):
        bag_info(src)
    result = recover_bag(src, tmp_path / 'fixed')
    assert result.lost_anything and result.damage
    got = list(read_messages(tmp_path / 'fixed'))
    assert 0 < len(got) < 16 and len(got) == result.message_count
    expected = []
    for i, frame in enumerate(frames):
        expected += [('/img', T0 + i * 100_000_000, frame),
                     ('/note', T0 + i * 100_000_000 + 1, String(data=f'frame {i}'))]
    assert [(t, s, m) for t, _, s, m in got] == expected[:len(got)]
    meta = read_metadata(tmp_path / 'fixed')
    assert meta['version'] == 9
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
           for t in meta['topics_with_message_count']}
    assert qos['/img'][0]['reliability'] == 'best_effort'
    assert set(qos) == {'/img', '/note'}


def test_recover_complete_bag_copies_everything(sample_bag, tmp_path):
    from watercraft_msgs_py.bag import recover_bag

    path, msgs = sample_bag
    result = recover_bag(path, tmp_path / 'copy')
    assert not result.lost_anything and result.message_count == len(msgs)
    assert [m for _, _, _, m in read_messages(tmp_path / 'copy')] == [m for _, _, m in msgs]


def test_recover_refuses_non_mcap(tmp_path):
    from watercraft_msgs_py.bag import recover_bag

    (tmp_path / 'x.mcap').write_bytes(b'nope' * 10)
    with pytest.raises(BagError, match='not a bag'):
        recover_bag(tmp_path / 'x.mcap', tmp_path / 'out')
    assert not (tmp_path / 'out').exists()
