"""Writing rosbag2 bags: MCAP storage with CRCs and a bounded loss on a crash.

The bag is what Jazzy's recorder writes (platform.md): a directory with ``metadata.yaml``
(version 9, offered QoS profiles, type description hashes; written by rosbags' rosbag2
``Writer``) and one ``.mcap`` file with ``ros2msg`` schemas. The MCAP file itself is written
by the mcap library's ``Writer`` (rosbags' own MCAP writer leaves every CRC at zero and
keeps a chunk in memory until it passes 1 MiB), so that:

- every chunk carries the CRC of its uncompressed records, the data section ends with the
  CRC of everything before it, and the summary is covered by the footer's CRC (MCAP's
  chunked, CRC'd layout: a reader can tell a damaged chunk from a good one);
- a chunk is completed and written when it holds ``max_chunk_bytes`` or when its oldest
  message is ``max_chunk_interval_s`` old (as rosbag2's ``max_cache_size`` and its
  snapshot timing bound what is held in memory), and then ``fsync``-ed by default: a
  SIGKILL or a power cut loses at most the messages of the last interval.
"""

from dataclasses import dataclass
import functools
import os
from pathlib import Path
import time

from watercraft_msgs_py.bag.errors import BagError
from watercraft_msgs_py.bag.mcap_records import CHANNEL_METADATA
from watercraft_msgs_py.bag.mcap_records import channel_metadata
from watercraft_msgs_py.bag.metadata import BAG_VERSION
from watercraft_msgs_py.bag.metadata import to_bag_qos_list
from watercraft_msgs_py.bag.msgtypes import ensure_type
from watercraft_msgs_py.bag.msgtypes import jazzy_typestore
from watercraft_msgs_py.bag.msgtypes import msgtype_of
from watercraft_msgs_py.bag.msgtypes import serialize

MESSAGE_RECORD_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel, seq, 2 times
COMPRESSIONS = ('none', 'zstd', 'lz4')


@dataclass(frozen=True)
class FlushPolicy:
    """When a chunk is completed and written, and whether it is forced to the disk.

    Attributes
    ----------
    max_chunk_bytes : int
        Size cap of a chunk's uncompressed records (rosbags and mcap default: 1 MiB).
    max_chunk_interval_s : float or None
        A chunk is written once its oldest message is this old (wall clock), whatever its
        size: the most a SIGKILL or power cut loses. None: by size only.
    fsync : bool
        ``fsync`` the file after every chunk (and the metadata on close), so that a power
        cut loses no chunk already written. Its cost is one disk flush per chunk.
    compression : str
        Chunk compression: ``'none'`` (what Jazzy's recorder writes by default), ``'zstd'``
        or ``'lz4'``.
    """

    max_chunk_bytes: int = 1 << 20
    max_chunk_interval_s: float | None = 1.0
    fsync: bool = True
    compression: str = 'none'

    def __post_init__(self):
        if self.max_chunk_bytes <= 0:
            raise BagError(f'the chunk size cap must be > 0, got {self.max_chunk_bytes}')
        if self.max_chunk_interval_s is not None and not self.max_chunk_interval_s > 0:
            raise BagError('the chunk interval must be > 0 s, got '
                           f'{self.max_chunk_interval_s}')
        if self.compression not in COMPRESSIONS:
            raise BagError(f'unknown chunk compression {self.compression!r} '
                           f'(one of {", ".join(COMPRESSIONS)})')

    @classmethod
    def boat(cls):
        """The recorder's default: 1 s chunks at most, fsync after each."""
        return cls()

    @classmethod
    def size_only(cls):
        """rosbags' and rosbag2's default behaviour: 1 MiB chunks, no time bound, no fsync."""
        return cls(max_chunk_interval_s=None, fsync=False)


class McapStorage:
    """rosbags' rosbag2 ``StorageWriter`` protocol on the mcap library's ``Writer``.

    rosbags' ``Writer`` keeps the topics, the counts and ``metadata.yaml``; this object
    writes the ``.mcap`` file: schemas, channels (with the offered QoS as rosbag2 stores
    them), messages in chunks cut by ``policy``, and the ``rosbag2`` metadata record.
    """

    def __init__(self, path, compression_mode, policy=FlushPolicy()):
        from mcap.writer import CompressionType
        from mcap.writer import Writer

        _ = compression_mode  # chunk compression comes from the policy
        self.policy = policy
        self.path = Path(path) / f'{Path(path).name}.mcap'
        self._file = self.path.open('xb')
        compression = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD,
                       'lz4': CompressionType.LZ4}[policy.compression]
        # The chunk size given to mcap is never reached: chunks are cut here (by size and
        # by age), so that each cut can be followed by an fsync.
        self._mcap = Writer(self._file, chunk_size=1 << 62, compression=compression,
                            enable_crcs=True, enable_data_crcs=True)
        self._mcap.start(profile='ros2', library='watercraft (mcap-python)')
        self._schemas = {}
        self._schema_encoding = {}
        self._channels = {}
        self._pending_bytes = 0
        self._pending_since = None
        self.chunk_write_s = []  # how long each chunk took to write (and fsync)
        if policy.fsync:
            self._sync_file()
            _fsync_dir(self.path.parent)  # the new file's directory entry survives a power cut

    # rosbags StorageWriter protocol ---------------------------------------------------
    def add_msgtype(self, connection):
        from rosbags.interfaces import MessageDefinitionFormat

        encoding = ('ros2msg' if connection.msgdef.format == MessageDefinitionFormat.MSG
                    else 'ros2idl')
        self._schemas[connection.msgtype] = self._mcap.register_schema(
            connection.msgtype, encoding, connection.msgdef.data.encode())
        self._schema_encoding[connection.msgtype] = encoding

    def add_connection(self, connection, offered_qos_profiles):
        metadata = {'offered_qos_profiles': offered_qos_profiles,
                    'topic_type_hash': connection.digest}
        schema_id = self._schemas[connection.msgtype]
        channel_id = self._mcap.register_channel(
            connection.topic, connection.ext.serialization_format, schema_id, metadata)
        self._channels[connection.id] = channel_id
        # The writer puts schema and channel records inside the chunk being built; this
        # copy outside any chunk keeps later chunks readable when that chunk is damaged.
        self._mcap.add_metadata(CHANNEL_METADATA, channel_metadata(
            channel_id, connection.topic, connection.ext.serialization_format, schema_id,
            connection.msgtype, self._schema_encoding[connection.msgtype],
            connection.msgdef.data, metadata))

    def write(self, connection, timestamp, data):
        self._mcap.add_message(self._channels[connection.id], timestamp, bytes(data),
                               timestamp)
        if self._pending_since is None:
            self._pending_since = time.monotonic()
        self._pending_bytes += len(data) + MESSAGE_RECORD_OVERHEAD
        if self._pending_bytes >= self.policy.max_chunk_bytes:
            self.flush()
        else:
            self.flush_if_due()

    def close(self, version, metadata):
        _ = version
        self.flush()
        self._mcap.add_metadata('rosbag2', {'serialized_metadata': metadata})
        self._mcap.finish()
        if self.policy.fsync:
            self._sync_file()
        self._file.close()

    def abort(self):
        self._file.close()

    # chunks ---------------------------------------------------------------------------
    def flush_if_due(self, now=None):
        """Write the pending chunk if its oldest message is ``max_chunk_interval_s`` old."""
        interval = self.policy.max_chunk_interval_s
        if self._pending_since is None or interval is None:
            return False
        if (time.monotonic() if now is None else now) - self._pending_since < interval:
            return False
        self.flush()
        return True

    def flush(self):
        """Complete the pending chunk (if any), write it, and fsync per the policy."""
        if self._pending_since is None:
            return
        start = time.perf_counter()
        self._mcap.flush()
        if self.policy.fsync:
            self._sync_file()
        self._pending_bytes = 0
        self._pending_since = None
        self.chunk_write_s.append(time.perf_counter() - start)

    def _sync_file(self):
        self._file.flush()
        os.fsync(self._file.fileno())


def _fsync_dir(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class BagWriter:
    """Write a rosbag2 bag with MCAP storage and version 9 metadata, as Jazzy records.

    Parameters
    ----------
    path : str or Path
        Bag directory to create; it must not exist yet. ``<path>/<name>.mcap`` and
        ``<path>/metadata.yaml`` are written (the metadata on close).
    typestore : rosbags Typestore, optional
        Default: the Jazzy store (``jazzy_typestore()``).
    policy : FlushPolicy, optional
        Chunk size cap, chunk interval, fsync and compression (default ``FlushPolicy()``:
        1 MiB or 1 s, fsync after each chunk, no compression).

    Notes
    -----
    Use as a context manager. The bag is closed properly (index, summary and
    ``metadata.yaml`` written) even when the block ends with an exception, so nothing
    written before a Ctrl-C is lost. Without a close (SIGKILL, power cut) the file holds
    every chunk written so far; ``recover_bag`` copies them into a new bag. A writer that
    gets no message for a while should call ``flush_if_due()`` periodically (the recorder
    does, from a timer), since the interval is otherwise only checked on ``write``.
    Timestamps are receive times in nanoseconds since the epoch, as rosbag2 stores them.

    Examples
    --------
    >>> with BagWriter('out_bag') as bag:                           # doctest: +SKIP
    ...     bag.add_topic('/watercraft/camera/image_raw', 'sensor_msgs/msg/Image', IMAGE_QOS)
    ...     bag.write('/watercraft/camera/image_raw', stamp_ns, image_msg)
    """

    def __init__(self, path, typestore=None, policy=None):
        self.path = Path(path)
        self.policy = FlushPolicy() if policy is None else policy
        self._store = jazzy_typestore() if typestore is None else typestore
        self._writer = None
        self._connections = {}
        self.counts = {}

    def open(self):
        """Create the bag directory and the MCAP file."""
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.rosbag2 import Writer
        from rosbags.rosbag2 import WriterError

        if self.path.exists():
            raise BagError(f'{self.path} exists already; a bag is never overwritten')
        try:
            writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
            # rosbags' Writer takes its storage class from this table: ours writes CRCs and
            # cuts chunks by time as well as by size.
            writer.STORAGE_PLUGINS = {
                StoragePlugin.MCAP: functools.partial(McapStorage, policy=self.policy)}
            writer.open()
        except (WriterError, OSError) as exc:
            raise BagError(f'cannot create bag {self.path}: {exc}') from None
        self._writer = writer
        return self

    def __enter__(self):
        return self.open()

    def __exit__(self, exc_type, exc, tb):
        self.close()
        return False

    def close(self):
        """Write the MCAP summary and ``metadata.yaml``; safe to call twice."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        writer.close()
        if self.policy.fsync:
            with open(self.path / 'metadata.yaml', 'rb') as f:
                os.fsync(f.fileno())
            _fsync_dir(self.path)

    def flush_if_due(self):
        """Write the pending chunk if it has reached the policy's interval; True if written."""
        if self._writer is None:
            return False
        return self._writer.storage.flush_if_due()

    def flush(self):
        """Write the pending chunk now (and fsync it per the policy)."""
        if self._writer is not None:
            self._writer.storage.flush()

    @property
    def chunk_write_s(self):
        """Seconds each chunk written so far took to write and fsync (while open)."""
        return [] if self._writer is None else list(self._writer.storage.chunk_write_s)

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
        conn = self._writer.add_connection(
            name, msgtype, typestore=self._store,
            serialization_format=serialization_format,
            offered_qos_profiles=to_bag_qos_list(qos))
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
        self._writer.write(conn, int(timestamp_ns), serialize(msg, self._store))
        self.counts[topic] += 1

    @property
    def message_count(self):
        return sum(self.counts.values())
