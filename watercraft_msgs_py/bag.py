"""Reading and writing rosbag2 bags (MCAP storage, metadata version 9, CDR) through rosbags.

The bags written here are what Jazzy's own recorder writes (platform.md): a directory with
``metadata.yaml`` (version 9, offered QoS profiles, type description hashes) and one
``.mcap`` file with ``ros2msg`` schemas, so ``ros2 bag play`` and ``ros2 bag info`` on a
ROS install accept them. Reading accepts such a directory or a single ``.mcap`` file, as
``ros2 bag play`` does.

The module imports no rclpy at import time. rclpy is imported only when an rclpy message
is written or when messages are deserialised to rclpy objects (``deserialize=True``);
``deserialize='rosbags'`` and raw bytes need nothing but rosbags.

Every failure a user can meet (missing path, empty or truncated file, foreign format, an
unknown message type) raises ``BagError`` with a message that says what is wrong.
"""

from dataclasses import dataclass
from dataclasses import field
import functools
import importlib
import os
from pathlib import Path
import sys

MCAP_MAGIC = b'\x89MCAP0\r\n'
SQLITE_MAGIC = b'SQLite format 3\x00'
ROS1_MAGIC = b'#ROSBAG V2.0'
ZSTD_MAGIC = b'\x28\xb5\x2f\xfd'

BAG_VERSION = 9  # metadata.yaml version written by Jazzy's rosbag2

# rosbag2 writes infinite QoS durations as this many nanoseconds (RMW_DURATION_INFINITE).
INFINITE_NS = 2**63 - 1


class BagError(Exception):
    """A bag that cannot be read or written, with a message fit for the user."""


# --------------------------------------------------------------------------------------
# Type store and message types


@functools.lru_cache(maxsize=1)
def jazzy_typestore():
    """Return the rosbags type store for ROS 2 Jazzy (common_interfaces and more).

    Types it lacks (a package's own messages) are added from the ``.msg`` files installed
    under ``share/<package>/msg`` of the ament prefixes when first needed, see
    ``ensure_type``.
    """
    from rosbags.typesys import get_typestore
    from rosbags.typesys import Stores

    return get_typestore(Stores.ROS2_JAZZY)


def _share_dirs():
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.append(sys.prefix)
    return [Path(p) / 'share' for p in prefixes]


def ensure_type(msgtype, typestore=None):
    """Make sure ``msgtype`` (e.g. ``'sensor_msgs/msg/Image'``) is in the type store.

    Parameters
    ----------
    msgtype : str
        Full ROS 2 type name ``package/msg/Name``.
    typestore : rosbags Typestore, optional
        Default: ``jazzy_typestore()``.

    Returns
    -------
    Typestore
        The type store, now knowing ``msgtype`` and its dependencies.

    Raises
    ------
    BagError
        The type is neither in the store nor installed as a ``.msg`` file.
    """
    store = jazzy_typestore() if typestore is None else typestore
    if msgtype in store.fielddefs:
        return store
    from rosbags.typesys import get_types_from_msg

    # Parse the missing type and every missing type it refers to, then register them at once.
    found = {}
    pending = [msgtype]
    while pending:
        name = pending.pop()
        if name in store.fielddefs or name in found:
            continue
        parts = name.split('/')
        if len(parts) != 3:
            raise BagError(f'bad message type name {name!r} (expected package/msg/Name)')
        pkg, kind, short = parts
        for share in _share_dirs():
            path = share / pkg / kind / f'{short}.msg'
            if path.is_file():
                break
        else:
            raise BagError(f'message type {name} is unknown: it is not in the Jazzy type '
                           f'store and no {pkg}/{kind}/{short}.msg is installed')
        found.update(get_types_from_msg(path.read_text(), name))
        pending.extend(sorted(_referenced_types(found) - set(found) - set(store.fielddefs)))
    store.register(found)
    return store


def _referenced_types(types):
    names = set()
    for _, fields in types.values():
        for _, desc in fields:
            names.update(_names_in_desc(desc))
    return names


def _names_in_desc(desc):
    # A rosbags field description is a nested tuple; message references are 'pkg/msg/X'.
    if isinstance(desc, str):
        return {desc} if desc.count('/') == 2 else set()
    if isinstance(desc, (tuple, list)):
        out = set()
        for item in desc:
            out |= _names_in_desc(item)
        return out
    return set()


def message_class(msgtype):
    """Return the rclpy (rosidl) Python class of ``msgtype`` (``'pkg/msg/Name'``).

    Raises
    ------
    BagError
        The package or type is not installed in this Python environment.
    """
    parts = msgtype.split('/')
    if len(parts) != 3:
        raise BagError(f'bad message type name {msgtype!r} (expected package/msg/Name)')
    pkg, kind, name = parts
    try:
        module = importlib.import_module(f'{pkg}.{kind}')
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise BagError(f'message type {msgtype} is not installed in this Python '
                       f'environment (no {pkg}.{kind}.{name})') from None


def msgtype_of(msg):
    """Return the ``pkg/msg/Name`` type of an rclpy or rosbags message object."""
    rosbags_type = getattr(msg, '__msgtype__', None)
    if rosbags_type:
        return rosbags_type
    cls = type(msg)
    module = cls.__module__.split('.')
    if len(module) >= 2 and module[1] in ('msg', 'srv', 'action'):
        return f'{module[0]}/{module[1]}/{cls.__name__}'
    raise BagError(f'cannot tell the ROS type of a {cls.__module__}.{cls.__name__}')


def serialize(msg, msgtype=None, typestore=None):
    """Return the CDR bytes of an rclpy message, a rosbags message, or bytes unchanged."""
    if isinstance(msg, (bytes, bytearray, memoryview)):
        return bytes(msg)
    if getattr(msg, '__msgtype__', None):
        store = ensure_type(msg.__msgtype__, typestore)
        return bytes(store.serialize_cdr(msg, msg.__msgtype__))
    from rclpy.serialization import serialize_message

    return serialize_message(msg)


# --------------------------------------------------------------------------------------
# QoS profiles in metadata


def to_bag_qos(profile):
    """Convert an rclpy ``QoSProfile`` (or a rosbags ``Qos``) to a rosbags ``Qos``.

    Duck-typed on the rclpy attributes so that this module needs no rclpy import.
    """
    from rosbags.interfaces import Qos
    from rosbags.interfaces import QosDurability
    from rosbags.interfaces import QosHistory
    from rosbags.interfaces import QosLiveliness
    from rosbags.interfaces import QosReliability
    from rosbags.interfaces import QosTime

    if isinstance(profile, Qos):
        return profile

    def policy(enum, value):
        name = getattr(value, 'name', None)
        if name is not None and name in enum.__members__:
            return enum[name]
        return enum(int(value))

    def duration(value):
        if value is None:
            return QosTime(0, 0)
        ns = getattr(value, 'nanoseconds', value)
        ns = min(int(ns), INFINITE_NS)
        return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

    return Qos(
        history=policy(QosHistory, profile.history),
        depth=int(profile.depth),
        reliability=policy(QosReliability, profile.reliability),
        durability=policy(QosDurability, profile.durability),
        deadline=duration(getattr(profile, 'deadline', None)),
        lifespan=duration(getattr(profile, 'lifespan', None)),
        liveliness=policy(QosLiveliness, getattr(profile, 'liveliness', 0)),
        liveliness_lease_duration=duration(getattr(profile, 'liveliness_lease_duration', None)),
        avoid_ros_namespace_conventions=bool(
            getattr(profile, 'avoid_ros_namespace_conventions', False)),
    )


# --------------------------------------------------------------------------------------
# Writing


class BagWriter:
    """Write a rosbag2 bag with MCAP storage and version 9 metadata, as Jazzy records.

    Parameters
    ----------
    path : str or Path
        Bag directory to create; it must not exist yet. ``<path>/<name>.mcap`` and
        ``<path>/metadata.yaml`` are written (the metadata on close).
    typestore : rosbags Typestore, optional
        Default: the Jazzy store (``jazzy_typestore()``).

    Notes
    -----
    Use as a context manager. The bag is closed properly (index, summary and
    ``metadata.yaml`` written) even when the block ends with an exception, so nothing
    written before a Ctrl-C is lost. Timestamps are receive times in nanoseconds since the
    epoch, as rosbag2 stores them.

    Examples
    --------
    >>> with BagWriter('out_bag') as bag:                           # doctest: +SKIP
    ...     bag.add_topic('/watercraft/camera/image_raw', 'sensor_msgs/msg/Image', IMAGE_QOS)
    ...     bag.write('/watercraft/camera/image_raw', stamp_ns, image_msg)
    """

    def __init__(self, path, typestore=None):
        self.path = Path(path)
        self._store = jazzy_typestore() if typestore is None else typestore
        self._writer = None
        self._connections = {}
        self.counts = {}

    # context manager -------------------------------------------------------------
    def open(self):
        """Create the bag directory and the MCAP file."""
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer
        from rosbags.rosbag2 import WriterError

        if self.path.exists():
            raise BagError(f'{self.path} exists already; a bag is never overwritten')
        try:
            self._writer = Writer(self.path, version=BAG_VERSION,
                                  storage_plugin=StoragePlugin.MCAP)
            self._writer.open()
        except (WriterError, OSError) as exc:
            self._writer = None
            raise BagError(f'cannot create bag {self.path}: {exc}') from None
        return self

    def __enter__(self):
        return self.open()

    def __exit__(self, exc_type, exc, tb):
        self.close()
        return False

    @property
    def is_open(self):
        return self._writer is not None

    def close(self):
        """Write the MCAP summary and ``metadata.yaml``; safe to call twice."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.close()

    # topics and messages --------------------------------------------------------------
    def add_topic(self, name, msgtype, qos=None, serialization_format='cdr'):
        """Declare a topic before writing to it.

        Parameters
        ----------
        name : str
            Absolute topic name (``/watercraft/camera/image_raw``).
        msgtype : str or type
            ``'pkg/msg/Name'``, or an rclpy message class.
        qos : QoSProfile or list of QoSProfile, optional
            Offered QoS profile(s) of the publishers (rclpy or rosbags objects), stored in
            the metadata as Jazzy's recorder does; ``ros2 bag play`` offers them again.

        Raises
        ------
        BagError
            The bag is not open, the topic was added already, or the type is unknown.
        """
        if self._writer is None:
            raise BagError(f'bag {self.path} is not open')
        if not isinstance(msgtype, str):
            msgtype = msgtype_of(msgtype())
        if name in self._connections:
            if self._connections[name].msgtype == msgtype:
                return self._connections[name]
            raise BagError(f'topic {name} was added with type '
                           f'{self._connections[name].msgtype}, not {msgtype}')
        ensure_type(msgtype, self._store)
        if qos is None:
            profiles = []
        elif isinstance(qos, (list, tuple)) and not hasattr(qos, 'history'):
            profiles = [to_bag_qos(q) for q in qos]
        else:
            profiles = [to_bag_qos(qos)]
        conn = self._writer.add_connection(
            name, msgtype, typestore=self._store,
            serialization_format=serialization_format, offered_qos_profiles=profiles)
        self._connections[name] = conn
        self.counts[name] = 0
        return conn

    def write(self, topic, timestamp_ns, msg):
        """Write one message.

        Parameters
        ----------
        topic : str
            A topic declared with ``add_topic``.
        timestamp_ns : int
            Receive time, nanoseconds since the epoch.
        msg : rclpy message, rosbags message, or bytes
            Serialised with ``rclpy.serialization`` / the rosbags store; bytes are taken as
            CDR already.
        """
        if self._writer is None:
            raise BagError(f'bag {self.path} is not open')
        try:
            conn = self._connections[topic]
        except KeyError:
            raise BagError(f'topic {topic} was not added to bag {self.path}') from None
        data = serialize(msg, conn.msgtype, self._store)
        self._writer.write(conn, int(timestamp_ns), data)
        self.counts[topic] += 1

    @property
    def message_count(self):
        return sum(self.counts.values())


# --------------------------------------------------------------------------------------
# Reading


def _sniff(path):
    with open(path, 'rb') as f:
        return f.read(16)


def resolve_bag(path):
    """Check ``path`` and return what rosbags should open (directory or .mcap file).

    Raises
    ------
    BagError
        Missing, empty or foreign path, with a message saying which.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'no bag at {path}: no such file or directory')
    if path.is_dir():
        if (path / 'metadata.yaml').is_file():
            return path
        mcaps = sorted(path.glob('*.mcap'))
        if len(mcaps) == 1:
            # A recorder killed before writing metadata.yaml leaves just the .mcap file.
            return resolve_bag(mcaps[0])
        if mcaps:
            raise BagError(f'{path} has no metadata.yaml and several .mcap files; '
                           'open one of them')
        if not any(path.iterdir()):
            raise BagError(f'{path} is an empty directory, not a bag')
        raise BagError(f'{path} is not a rosbag2 bag: no metadata.yaml and no .mcap file')
    head = _sniff(path)
    if not head:
        raise BagError(f'{path} is empty (0 bytes), not a bag')
    if head.startswith(MCAP_MAGIC):
        if path.suffix != '.mcap':
            raise BagError(f'{path} is an MCAP file; name it *.mcap to read it')
        return path
    if head.startswith(ROS1_MAGIC):
        raise BagError(f'{path} is a ROS 1 bag; convert it first (rosbags-convert)')
    if head.startswith(SQLITE_MAGIC):
        if path.suffix == '.db3':
            return path
        raise BagError(f'{path} is an SQLite file, not a rosbag2 bag')
    if head.startswith(ZSTD_MAGIC):
        raise BagError(f'{path} is zstd-compressed; open its bag directory instead')
    if path.name == 'metadata.yaml':
        return resolve_bag(path.parent)
    raise BagError(f'{path} is not a bag (neither a rosbag2 directory nor an MCAP file)')


def _explain(path, exc):
    text = str(exc)
    lowered = text.lower()
    if 'end magic' in lowered or 'footer' in lowered or 'unexpected end' in lowered \
            or 'could not read' in lowered and 'bytes' in lowered \
            or 'summary offset' in lowered or 'invalid message record' in lowered:
        return BagError(f'{path} is truncated or damaged ({text}); the recorder was probably '
                        'stopped before it could close the file (`watercraft bag recover` '
                        'copies its complete messages into a new bag)')
    if 'profile is not ros2' in lowered:
        return BagError(f'{path} is an MCAP file but not a ROS 2 bag (its profile is not '
                        '"ros2")')
    if 'seems to be empty' in lowered:
        return BagError(f'{path} is empty, not a bag')
    if 'serialization format' in lowered:
        return BagError(f'{path}: {text} (only CDR bags are read)')
    return BagError(f'cannot read bag {path}: {text}')


class BagReader:
    """An open bag: topics, counts and a message iterator. Use as a context manager."""

    def __init__(self, path):
        self.path = Path(path)
        self._reader = None

    def open(self):
        from rosbags.rosbag2 import Reader
        from rosbags.rosbag2 import ReaderError

        target = resolve_bag(self.path)
        try:
            reader = Reader(target)
            reader.open()
        except (ReaderError, OSError, ValueError, KeyError, AssertionError,
                TypeError, IndexError) as exc:
            raise _explain(self.path, exc) from None
        self._reader = reader
        if not reader.connections:
            self.close()
            raise BagError(f'{self.path} holds no topics (an MCAP file without ROS 2 '
                           'channels, or an empty recording)')
        return self

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()
        return False

    def close(self):
        reader, self._reader = self._reader, None
        if reader is not None:
            reader.close()

    @property
    def connections(self):
        return self._reader.connections

    @property
    def rosbags_reader(self):
        """The underlying ``rosbags.rosbag2.Reader``."""
        return self._reader

    def topics(self):
        """Return ``{topic: msgtype}`` in bag order."""
        return {c.topic: c.msgtype for c in self._reader.connections}

    def messages(self, topics=None):
        """Yield ``(topic, msgtype, timestamp_ns, cdr_bytes)`` in time order."""
        from rosbags.rosbag2 import ReaderError

        conns = self._reader.connections
        if topics is not None:
            wanted = set(topics)
            unknown = wanted - {c.topic for c in conns}
            if unknown:
                raise BagError(f'{self.path} has no topic {", ".join(sorted(unknown))}; it has '
                               f'{", ".join(sorted({c.topic for c in conns}))}')
            conns = [c for c in conns if c.topic in wanted]
        try:
            for conn, timestamp, data in self._reader.messages(conns):
                yield conn.topic, conn.msgtype, timestamp, data
        except (ReaderError, OSError, ValueError, KeyError, AssertionError, IndexError,
                TypeError) as exc:
            raise _explain(self.path, exc) from None


def read_messages(path, topics=None, deserialize=True):
    """Yield the messages of a bag in time order.

    Parameters
    ----------
    path : str or Path
        Bag directory, or a single ``.mcap`` file.
    topics : iterable of str, optional
        Only these topics (all by default). An unknown topic raises ``BagError``.
    deserialize : bool or 'rosbags'
        True: rclpy message objects (``rclpy.serialization`` and the rosidl class);
        False: the raw CDR ``bytes``; ``'rosbags'``: rosbags message objects (no rclpy).

    Yields
    ------
    (topic, msgtype, timestamp_ns, msg)
        ``timestamp_ns`` is the recorded receive time in nanoseconds since the epoch.

    Raises
    ------
    BagError
        Missing, empty, truncated or foreign bag; a type that cannot be deserialised.
    """
    classes = {}
    with BagReader(path) as bag:
        for topic, msgtype, timestamp, data in bag.messages(topics):
            if not deserialize:
                yield topic, msgtype, timestamp, bytes(data)
                continue
            if deserialize == 'rosbags':
                store = ensure_type(msgtype)
                try:
                    msg = store.deserialize_cdr(data, msgtype)
                except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds
                    raise BagError(f'{path}: cannot deserialise a {msgtype} message on '
                                   f'{topic}: {exc}') from None
                yield topic, msgtype, timestamp, msg
                continue
            cls = classes.get(msgtype)
            if cls is None:
                cls = classes[msgtype] = message_class(msgtype)
            from rclpy.serialization import deserialize_message

            try:
                msg = deserialize_message(bytes(data), cls)
            except Exception as exc:  # noqa: BLE001 - rclpy raises RuntimeError and more
                raise BagError(f'{path}: cannot deserialise a {msgtype} message on '
                               f'{topic}: {exc}') from None
            yield topic, msgtype, timestamp, msg


# --------------------------------------------------------------------------------------
# Summary


@dataclass
class TopicSummary:
    """One topic of a bag: type, message count, time span and mean rate."""

    name: str
    msgtype: str
    count: int
    first_ns: int | None = None
    last_ns: int | None = None
    serialization_format: str = 'cdr'
    qos: list = field(default_factory=list)
    type_hash: str = ''

    @property
    def rate_hz(self):
        """Mean rate (count - 1) / span, or None for fewer than two messages."""
        if self.count < 2 or self.first_ns is None or self.last_ns <= self.first_ns:
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) * 1e-9)


@dataclass
class BagInfo:
    """Summary of a bag (``bag_info``)."""

    path: Path
    storage: str
    version: int | None
    message_count: int
    start_ns: int | None
    end_ns: int | None
    topics: list

    @property
    def duration_s(self):
        if self.start_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9

    @property
    def rate_hz(self):
        """Mean rate over all topics (messages per second), None if undefined."""
        if self.message_count < 2 or self.duration_s <= 0:
            return None
        return (self.message_count - 1) / self.duration_s

    @property
    def types(self):
        return {t.name: t.msgtype for t in self.topics}

    @property
    def counts(self):
        return {t.name: t.count for t in self.topics}

    def format(self):
        """Human-readable text, like ``ros2 bag info`` plus rates."""
        import datetime

        lines = [f'Bag:          {self.path}',
                 f'Storage:      {self.storage} (rosbag2 metadata version '
                 f'{self.version if self.version is not None else "none"})',
                 f'Duration:     {self.duration_s:.3f} s']
        if self.start_ns is not None:
            for label, ns in (('Start:', self.start_ns), ('End:', self.end_ns)):
                stamp = datetime.datetime.fromtimestamp(ns * 1e-9, datetime.timezone.utc)
                lines.append(f'{label:<14}{stamp.isoformat(timespec="milliseconds")} '
                             f'({ns * 1e-9:.9f})')
        rate = self.rate_hz
        lines.append(f'Messages:     {self.message_count}'
                     + (f' ({rate:.2f} msg/s)' if rate is not None else ''))
        lines.append(f'Topics:       {len(self.topics)}')
        width = max([len(t.name) for t in self.topics] + [5])
        twidth = max([len(t.msgtype) for t in self.topics] + [4])
        for t in self.topics:
            trate = t.rate_hz
            rate_text = f'{trate:9.2f} Hz' if trate is not None else '        - Hz'
            lines.append(f'  {t.name:<{width}}  {t.msgtype:<{twidth}}  {t.count:8d} msgs '
                         f'{rate_text}')
        return '\n'.join(lines)


def bag_info(path, scan=True):
    """Summarise a bag: topics, types, counts, duration and rates.

    Parameters
    ----------
    path : str or Path
        Bag directory or single ``.mcap`` file.
    scan : bool
        Read every message's timestamp to give each topic's own time span and rate (reads
        the whole file). False uses the bag's span for every topic.

    Returns
    -------
    BagInfo

    Raises
    ------
    BagError
        Missing, empty, truncated or foreign bag.
    """
    with BagReader(path) as bag:
        reader = bag.rosbags_reader
        summaries = {}
        for conn in reader.connections:
            s = summaries.get(conn.topic)
            if s is None:
                s = summaries[conn.topic] = TopicSummary(
                    conn.topic, conn.msgtype, 0,
                    serialization_format=conn.ext.serialization_format,
                    qos=list(conn.ext.offered_qos_profiles), type_hash=conn.digest)
            if not scan:
                s.count += conn.msgcount
        count = reader.message_count
        start = reader.start_time if count else None
        # rosbags reports end as last + 1 ns; the bag's span is last - first.
        end = reader.end_time - 1 if count else None
        if scan:
            count = 0
            for topic, _, timestamp, _ in bag.messages():
                s = summaries[topic]
                s.count += 1
                count += 1
                if s.first_ns is None or timestamp < s.first_ns:
                    s.first_ns = timestamp
                if s.last_ns is None or timestamp > s.last_ns:
                    s.last_ns = timestamp
        else:
            for s in summaries.values():
                if s.count:
                    s.first_ns, s.last_ns = start, end
        storage = 'mcap'
        version = None
        target = resolve_bag(path)
        if target.is_dir():
            version = _metadata_version(target / 'metadata.yaml')
            storage = _metadata_storage(target / 'metadata.yaml') or storage
        elif target.suffix == '.db3':
            storage = 'sqlite3'
    return BagInfo(Path(path), storage, version, count, start, end, list(summaries.values()))


def read_metadata(path):
    """Return the parsed ``metadata.yaml`` of a bag directory (``rosbag2_bagfile_information``)."""
    import yaml

    try:
        with open(Path(path) / 'metadata.yaml') as f:
            return yaml.safe_load(f)['rosbag2_bagfile_information']
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(f'cannot read the metadata of {path}: {exc}') from None


def _metadata_version(path):
    try:
        return int(read_metadata(path.parent)['version'])
    except (BagError, KeyError, TypeError, ValueError):
        return None


def _metadata_storage(path):
    try:
        return read_metadata(path.parent).get('storage_identifier')
    except BagError:
        return None


# --------------------------------------------------------------------------------------
# Recovery


@dataclass
class RecoveryResult:
    """What ``recover_bag`` copied: message count per topic, and why reading stopped."""

    path: Path
    message_count: int
    counts: dict
    stopped_by: str | None
    skipped_topics: dict


def _mcap_file_of(path):
    path = Path(path)
    if not path.exists():
        raise BagError(f'no bag at {path}: no such file or directory')
    if path.is_dir():
        mcaps = sorted(path.glob('*.mcap'))
        if len(mcaps) != 1:
            raise BagError(f'{path} must hold exactly one .mcap file to recover, '
                           f'it holds {len(mcaps)}')
        return mcaps[0]
    with open(path, 'rb') as f:
        if f.read(8) != MCAP_MAGIC:
            raise BagError(f'{path} is not an MCAP file: only MCAP bags can be recovered')
    return path


def recover_bag(src, out, typestore=None):
    """Copy every complete message of a damaged or truncated MCAP bag into a new bag.

    A recorder killed without closing (power loss, SIGKILL) leaves an MCAP file without its
    summary and footer, which readers refuse. This reads the file front to back and keeps
    what is complete: schemas, channels with their offered QoS, and messages, up to the
    first damaged record.

    Parameters
    ----------
    src : str or Path
        The damaged bag directory (one .mcap inside) or .mcap file.
    out : str or Path
        New bag directory to write (must not exist).

    Returns
    -------
    RecoveryResult

    Raises
    ------
    BagError
        ``src`` is missing or not MCAP, or nothing could be recovered.
    """
    import yaml
    from mcap.exceptions import McapError
    from mcap.records import Channel
    from mcap.records import Message
    from mcap.records import Schema
    from mcap.stream_reader import StreamReader
    from rosbags.rosbag2.metadata import parse_qos

    mcap_file = _mcap_file_of(src)
    schemas = {}
    channels = {}
    topics = {}  # channel id -> topic added to the writer, or None when skipped
    skipped = {}
    stopped_by = None
    with open(mcap_file, 'rb') as f, BagWriter(out, typestore=typestore) as writer:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    if record.id not in topics:  # keep topics that have no messages left
                        topics[record.id] = _recover_topic(
                            writer, channels, schemas, record.id, skipped, parse_qos, yaml)
                elif isinstance(record, Message):
                    if record.channel_id not in topics:
                        topics[record.channel_id] = _recover_topic(
                            writer, channels, schemas, record.channel_id, skipped,
                            parse_qos, yaml)
                    topic = topics[record.channel_id]
                    if topic is not None:
                        writer.write(topic, record.log_time, record.data)
        except BagError:
            raise
        except (McapError, Exception) as exc:  # noqa: BLE001 - any damage ends the good part
            stopped_by = f'{type(exc).__name__}: {exc}' if str(exc) else type(exc).__name__
        counts = dict(writer.counts)
    total = sum(counts.values())
    return RecoveryResult(Path(out), total, counts, stopped_by, skipped)


def _recover_topic(writer, channels, schemas, channel_id, skipped, parse_qos, yaml):
    channel = channels.get(channel_id)
    if channel is None:
        skipped[f'channel {channel_id}'] = 'no channel record before its messages'
        return None
    schema = schemas.get(channel.schema_id)
    if schema is None or channel.message_encoding != 'cdr':
        skipped[channel.topic] = f'not a CDR ROS 2 channel ({channel.message_encoding})'
        return None
    try:
        offered = yaml.safe_load(channel.metadata.get('offered_qos_profiles', '') or '[]')
        qos = parse_qos(offered or [])
    except Exception:  # noqa: BLE001 - damaged QoS text: keep the messages anyway
        qos = None
    try:
        writer.add_topic(channel.topic, schema.name, qos=qos)
    except BagError as exc:
        skipped[channel.topic] = str(exc)
        return None
    return channel.topic
