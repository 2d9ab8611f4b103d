"""Reading rosbag2 bags (MCAP or SQLite storage, CDR) through rosbags, with integrity checks.

Reading accepts a bag directory (``metadata.yaml`` and its files) or a single ``.mcap``
file, as ``ros2 bag play`` does. Only regular files are opened: a FIFO, device or socket
named like a bag is refused before anything reads from it (an ``open`` on a FIFO blocks).

Integrity: before rosbags reads an MCAP file, its footer and the CRC of its summary
(the index every later read relies on) are checked; rosbags checks each chunk's CRC as it
decompresses it. A damaged or truncated file, or a chunk that fails, raises ``BagError``
with one line naming the file, the chunk (byte offset, time range) and what to do; no
damaged chunk is ever returned as data.

The module imports no rclpy at import time. rclpy is imported only when messages are
deserialised to rclpy objects (``deserialize=True``); ``deserialize='rosbags'`` and raw bytes
need nothing but rosbags.
"""

from pathlib import Path
import stat
import struct
import sys
import zlib

from watercraft_msgs_py.bag.errors import BagError
from watercraft_msgs_py.bag.mcap_records import FOOTER_SIZE
from watercraft_msgs_py.bag.mcap_records import MAGIC as MCAP_MAGIC
from watercraft_msgs_py.bag.mcap_records import OP_FOOTER
from watercraft_msgs_py.bag.msgtypes import ensure_type
from watercraft_msgs_py.bag.msgtypes import message_class
from watercraft_msgs_py.bag.scan import scan_mcap

if sys.version_info >= (3, 14):
    from compression.zstd import ZstdError
else:
    from backports.zstd import ZstdError

SQLITE_MAGIC = b'SQLite format 3\x00'
ROS1_MAGIC = b'#ROSBAG V2.0'
ZSTD_MAGIC = b'\x28\xb5\x2f\xfd'
RECOVER_HINT = '`watercraft bag recover BAG OUT` copies every good message into a new bag'


def _not_regular(path, mode):
    kind = ('a FIFO' if stat.S_ISFIFO(mode) else 'a socket' if stat.S_ISSOCK(mode)
            else 'a device' if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else 'not a file')
    return BagError(f'{path} is {kind}, not a regular file or a bag folder')


def _check_regular(path):
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        raise BagError(f'cannot read {path}: {exc.strerror}') from None
    if not stat.S_ISREG(mode):
        raise _not_regular(path, mode)


def _sniff(path):
    _check_regular(path)
    try:
        with open(path, 'rb') as f:
            return f.read(16)
    except OSError as exc:
        raise BagError(f'cannot read {path}: {exc.strerror}') from None


def resolve_bag(path):
    """Check ``path`` and return what rosbags should open (directory or bag file).

    Raises
    ------
    BagError
        Missing, empty, foreign or not a regular file / directory, saying which.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'no bag at {path}: no such file or directory')
    if path.is_dir():
        for member in path.iterdir():
            if member.suffix in ('.mcap', '.db3', '.yaml'):
                _check_regular(member)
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


def mcap_file_of(path):
    """The one ``.mcap`` file of a bag directory or the file itself; BagError otherwise.

    A ``.mcap`` file whose magic differs from MCAP's in a bit or two is taken (a damaged
    magic is for the scan to report), anything further from it is refused.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f'no bag at {path}: no such file or directory')
    target = path
    if path.is_dir():
        for member in path.iterdir():
            if member.suffix == '.mcap':
                _check_regular(member)
        mcaps = sorted(path.glob('*.mcap'))
        if len(mcaps) != 1:
            raise BagError(f'{path} must hold exactly one .mcap file, it holds {len(mcaps)}')
        target = mcaps[0]
    head = _sniff(target)
    if not head:
        raise BagError(f'{target} is empty (0 bytes): no message to check or recover')
    near_magic = sum(bin(a ^ b).count('1') for a, b in zip(head[:8], MCAP_MAGIC)) <= 2
    if target.suffix != '.mcap' or len(head) < 8 or not near_magic:
        resolve_bag(target)  # says what the file is instead
        raise BagError(f'{target} is not an MCAP file: only MCAP bags can be checked or '
                       'recovered')
    return target


def check_mcap_structure(mcap_path):
    """Footer present and summary CRC good, before rosbags trusts the summary.

    Raises
    ------
    BagError
        Truncated (no footer: the writer never closed the file) or a damaged summary.
    """
    with open(mcap_path, 'rb') as f:
        size = f.seek(0, 2)
        if size < 8 + FOOTER_SIZE:
            raise BagError(f'{mcap_path} is truncated ({size} bytes); {RECOVER_HINT}')
        f.seek(size - FOOTER_SIZE)
        tail = f.read(FOOTER_SIZE)
        if tail[-8:] != MCAP_MAGIC or tail[0] != OP_FOOTER \
                or struct.unpack_from('<Q', tail, 1)[0] != 20:
            raise BagError(f'{mcap_path} is truncated: it ends without its summary (the '
                           'recorder was stopped before it could close the file); '
                           f'{RECOVER_HINT}')
        summary_start, _, summary_crc = struct.unpack_from('<QQI', tail, 9)
        if summary_start and not 8 <= summary_start <= size - FOOTER_SIZE:
            raise BagError(f'{mcap_path}: the footer is damaged (summary offset '
                           f'{summary_start} outside the file); {RECOVER_HINT}')
        if not summary_crc:
            return
        start = summary_start or size - FOOTER_SIZE
        f.seek(start)
        crc = 0
        remaining = size - FOOTER_SIZE + 25 - start
        while remaining > 0:
            block = f.read(min(remaining, 1 << 24))
            crc = zlib.crc32(block, crc)
            remaining -= len(block)
    if crc != summary_crc:
        raise BagError(f'{mcap_path}: the index (summary section at byte {summary_start}) is '
                       f'damaged (CRC mismatch); {RECOVER_HINT}')


def damage_text(damage):
    """What is damaged, at which byte, and the time range of the messages it held."""
    when = ''
    if damage.start_ns is not None or damage.end_ns is not None:
        a = '?' if damage.start_ns is None else f'{damage.start_ns * 1e-9:.3f}'
        b = '?' if damage.end_ns is None else f'{damage.end_ns * 1e-9:.3f}'
        when = f', messages {a} .. {b} s'
    return f'{damage.what} at byte {damage.offset}{when}'


def describe_damage(path, damage):
    """One line: the damaged region of ``path``, its time range and what to do."""
    return f'{path}: {damage_text(damage)}; {RECOVER_HINT}'


def _explain(path, exc):
    text = str(exc)
    lowered = text.lower()
    if 'profile is not ros2' in lowered:
        return BagError(f'{path} is an MCAP file but not a ROS 2 bag (its profile is not '
                        '"ros2")')
    if 'seems to be empty' in lowered:
        return BagError(f'{path} is empty, not a bag')
    if 'serialization format' in lowered:
        return BagError(f'{path}: {text} (only CDR bags are read)')
    if 'magic' in lowered or 'footer' in lowered or 'summary offset' in lowered:
        return BagError(f'{path} is truncated or damaged ({text}); {RECOVER_HINT}')
    return BagError(f'cannot read bag {path}: {text}')


class BagReader:
    """An open bag: topics, counts and a message iterator. Use as a context manager.

    Parameters
    ----------
    path : str or Path
        Bag directory or single ``.mcap`` file.
    verify : bool
        Check an MCAP file's footer and summary CRC before reading (default). Chunk CRCs
        are always checked as chunks are read.
    """

    def __init__(self, path, verify=True):
        self.path = Path(path)
        self.verify = verify
        self._reader = None
        self._mcap = None

    def open(self):
        from rosbags.rosbag2 import Reader
        from rosbags.rosbag2 import ReaderError

        target = resolve_bag(self.path)
        if target.suffix == '.mcap':
            self._mcap = target
        elif target.is_dir():
            mcaps = sorted(target.glob('*.mcap'))
            self._mcap = mcaps[0] if len(mcaps) == 1 else None
        if self.verify and self._mcap is not None:
            check_mcap_structure(self._mcap)
        try:
            reader = Reader(target)
            reader.open()
        except (ReaderError, OSError) as exc:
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
        """Yield ``(topic, msgtype, timestamp_ns, cdr_bytes)`` in time order.

        Raises
        ------
        BagError
            A chunk fails its CRC or cannot be decompressed (named by offset and time).
        """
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
        except ReaderError as exc:
            raise self._locate(exc) or _explain(self.path, exc) from None
        except (ZstdError, struct.error, RuntimeError) as exc:
            # What zstd, a chunk cut short, and lz4 (RuntimeError) raise on damaged data;
            # anything the scan does not find damaged is not a bad file, so it propagates.
            error = self._locate(exc)
            if error is None:
                raise
            raise error from None

    def _locate(self, exc):
        """The one-line error naming the damaged chunk (offset, time), None if none is."""
        if self._mcap is None:
            return None
        found = scan_mcap(self._mcap, stop_at_first_damage=True)
        lost = [d for d in found.damage if d.lost_messages]
        return BagError(describe_damage(self._mcap, lost[0])) if lost else None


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
        Missing, empty, truncated, damaged or foreign bag; a type that cannot be
        deserialised.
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
