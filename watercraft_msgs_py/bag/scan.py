"""Record-by-record scan of an MCAP file that verifies every CRC and resynchronises on damage.

MCAP (https://mcap.dev/spec) is a sequence of records ``opcode:u8, length:u64, body``. Its
chunks carry the CRC-32 of their uncompressed records, the Data End record the CRC-32 of
everything before it, and the footer the CRC-32 of the summary section. This scan reads the
data section front to back, like rosbag2's ``ros2 bag reindex`` and the mcap CLI's
``recover``, and:

- returns the messages of chunks whose CRC (or, for a chunk written without one, whose
  structure) is good, never those of a damaged chunk;
- after a damaged record goes on with the next valid one: the record length skips a chunk
  whose contents are damaged; when a length or an opcode is damaged, the chunk record is
  found again from its other fields (its compressed size, its CRC), else the next byte
  offset where a valid chunk record starts;
- reports each damaged region with its byte offsets, the time range and per-channel counts
  of the messages lost (from the chunk index in the summary, else the message index
  records after the chunk, else the neighbouring chunks), and a file that ends before its
  summary (a recorder killed or a power cut).

Schemas and channels are taken from the summary when its CRC is good, and from the copies
``BagWriter`` writes outside the chunks (``CHANNEL_METADATA``), so a damaged chunk that
introduced a channel does not cost the later chunks their channel, closed file or not.
"""

import bisect
from dataclasses import dataclass
from dataclasses import field
import mmap
import struct
import zlib

from watercraft_msgs_py.bag.mcap_records import Body
from watercraft_msgs_py.bag.mcap_records import Channel
from watercraft_msgs_py.bag.mcap_records import channel_from_metadata
from watercraft_msgs_py.bag.mcap_records import CHANNEL_METADATA
from watercraft_msgs_py.bag.mcap_records import FOOTER_SIZE
from watercraft_msgs_py.bag.mcap_records import KNOWN_OPS
from watercraft_msgs_py.bag.mcap_records import MAGIC
from watercraft_msgs_py.bag.mcap_records import Malformed
from watercraft_msgs_py.bag.mcap_records import OP_ATTACHMENT
from watercraft_msgs_py.bag.mcap_records import OP_CHANNEL
from watercraft_msgs_py.bag.mcap_records import OP_CHUNK
from watercraft_msgs_py.bag.mcap_records import OP_CHUNK_INDEX
from watercraft_msgs_py.bag.mcap_records import OP_DATA_END
from watercraft_msgs_py.bag.mcap_records import OP_FOOTER
from watercraft_msgs_py.bag.mcap_records import OP_HEADER
from watercraft_msgs_py.bag.mcap_records import OP_MESSAGE
from watercraft_msgs_py.bag.mcap_records import OP_MESSAGE_INDEX
from watercraft_msgs_py.bag.mcap_records import OP_METADATA
from watercraft_msgs_py.bag.mcap_records import OP_SCHEMA
from watercraft_msgs_py.bag.mcap_records import parse_chunk
from watercraft_msgs_py.bag.mcap_records import Schema

MAX_RESYNC_BYTES = 1 << 28  # give up searching for a valid chunk after this many bytes


@dataclass
class Damage:
    """A damaged or missing part of the file and what it cost."""

    offset: int
    end: int
    what: str
    start_ns: int | None = None
    end_ns: int | None = None
    lost: dict | None = None  # channel id -> messages lost; None when unknown
    lost_messages: bool = True  # False: damage outside the messages (an index, a header)

    def lost_count(self):
        return None if self.lost is None else sum(self.lost.values())


@dataclass
class ChunkIndexEntry:
    start_ns: int
    end_ns: int
    offset: int
    length: int
    counts: dict


@dataclass
class ScanResult:
    """What ``scan_mcap`` found: channels, good chunks, damage, and how the file ends."""

    path: str
    size: int
    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    damage: list = field(default_factory=list)
    chunks_ok: int = 0
    chunks_unverified: int = 0  # chunks written without a CRC (structure checked only)
    messages: int = 0
    counts: dict = field(default_factory=dict)  # channel id -> messages returned
    start_ns: int | None = None
    end_ns: int | None = None
    complete: bool = False  # summary and footer present and their CRC good
    data_crc: str = 'absent'  # 'good', 'bad', 'absent' (no Data End record or a zero CRC)
    summary_crc: str = 'absent'

    @property
    def ok(self):
        return not self.damage and self.complete


def _read_summary(mm, size, result):
    """Schemas, channels and chunk index of a summary whose CRC is good; footer state."""
    if size < 8 + FOOTER_SIZE or bytes(mm[size - 8:]) != MAGIC:
        return None, []
    footer = size - FOOTER_SIZE
    if mm[footer] != OP_FOOTER or struct.unpack_from('<Q', mm, footer + 1)[0] != 20:
        return None, []
    summary_start, _, summary_crc = struct.unpack_from('<QQI', mm, footer + 9)
    if summary_start and not 8 <= summary_start <= footer:
        result.summary_crc = 'bad'
        return footer, []
    region = mm[summary_start or footer:footer + 9 + 16]
    if summary_crc:
        result.summary_crc = 'good' if zlib.crc32(region) == summary_crc else 'bad'
    if result.summary_crc == 'bad' or not summary_start:
        return footer, []
    index = []
    pos = summary_start
    try:
        while pos < footer:
            op = mm[pos]
            length = struct.unpack_from('<Q', mm, pos + 1)[0]
            rec = Body(mm, pos + 9, pos + 9 + length)
            if rec.end > footer:
                raise Malformed('summary record runs into the footer')
            if op == OP_SCHEMA:
                s = Schema(rec.u16(), rec.string(), rec.string(), rec.blob())
                result.schemas.setdefault(s.id, s)
            elif op == OP_CHANNEL:
                c = Channel(rec.u16(), rec.u16(), rec.string(), rec.string(), rec.string_map())
                result.channels.setdefault(c.id, c)
            elif op == OP_CHUNK_INDEX:
                start_ns, end_ns, offset, length_ = struct.unpack('<QQQQ', rec.take(32))
                offsets = rec.take(rec.u32())
                counts = {}
                index.append(ChunkIndexEntry(start_ns, end_ns, offset, length_, counts))
                for cid, moff in struct.iter_unpack('<HQ', offsets):
                    counts[cid] = moff  # resolved to counts below
            pos = rec.end
    except (Malformed, struct.error):
        # CRC good but unparsable: written by a writer we do not understand; scan only.
        return footer, []
    for entry in index:
        for cid, moff in list(entry.counts.items()):
            entry.counts[cid] = _message_index_count(mm, moff, size)
    return footer, index


def _message_index_count(mm, pos, size):
    if pos + 9 + 6 > size or mm[pos] != OP_MESSAGE_INDEX:
        return None
    return struct.unpack_from('<I', mm, pos + 9 + 2)[0] // 16


def _message_indexes_after(mm, pos, limit):
    """Per-channel (count, first, last) of the message index records at ``pos``."""
    out = {}
    while pos + 9 + 6 <= limit and mm[pos] == OP_MESSAGE_INDEX:
        length = struct.unpack_from('<Q', mm, pos + 1)[0]
        if pos + 9 + length > limit:
            break
        channel_id, nbytes = struct.unpack_from('<HI', mm, pos + 9)
        if nbytes != length - 6 or nbytes % 16:
            break
        stamps = [t for t, _ in struct.iter_unpack('<QQ', mm[pos + 15:pos + 15 + nbytes])]
        out[channel_id] = (len(stamps), min(stamps, default=None), max(stamps, default=None))
        pos += 9 + length
    return out, pos


def scan_mcap(path, on_message=None, stop_at_first_damage=False):
    """Scan an MCAP file, calling ``on_message`` for every message that can be trusted.

    Parameters
    ----------
    path : str or Path
        A regular file (the caller checks that it is one).
    on_message : callable, optional
        ``on_message(channel_id, channel, schema, log_time_ns, data)`` in file order for
        every message of a verified chunk (or outside chunks); ``channel`` and ``schema``
        are None when no record of them survived.
    stop_at_first_damage : bool
        Return at the first damaged region that costs messages (to name it in an error).

    Returns
    -------
    ScanResult
    """
    with open(path, 'rb') as f:
        size = f.seek(0, 2)
        result = ScanResult(str(path), size)
        if size == 0:
            result.damage.append(Damage(0, 0, 'the file is empty', lost=None))
            return result
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            _scan(mm, size, result, on_message, stop_at_first_damage)
        finally:
            mm.close()
    return result


def _scan(mm, size, result, on_message, stop_early):
    footer, index = _read_summary(mm, size, result)
    by_offset = {e.offset: e for e in index}
    chunk_starts = sorted(by_offset)
    data_limit = size if footer is None else footer
    # A file with chunks has every message in one (rosbag2's and the mcap library's
    # writers): a message record outside them, covered by no CRC of its own, is damage.
    chunked = bool(index) or _resync(mm, 8, data_limit) < data_limit
    if bytes(mm[:8]) != MAGIC:
        result.damage.append(Damage(0, 8, 'the file does not start with the MCAP magic',
                                    lost_messages=False))
    pos = 8
    last_end_ns = None
    seen_data_end = False
    pending = None  # Damage awaiting the start of the next good chunk (its time range end)
    while pos < data_limit:
        if stop_early and any(d.lost_messages for d in result.damage):
            return
        if pos + 9 > data_limit:
            result.damage.append(_truncated(pos, size, last_end_ns))
            return
        op = mm[pos]
        length = struct.unpack_from('<Q', mm, pos + 1)[0]
        end = pos + 9 + length
        if op == OP_CHUNK or op not in KNOWN_OPS or end > data_limit:
            chunk = parse_chunk(mm, pos, data_limit)
            if op != OP_CHUNK and (chunk is None or chunk.raw is None or not chunk.crc):
                chunk = None  # only a chunk its CRC confirms stands in for another record
            if chunk is None:
                nxt = _resync(mm, pos + 1, data_limit)
                if nxt >= data_limit and footer is None and op in KNOWN_OPS and end > size:
                    result.damage.append(_truncated(pos, size, last_end_ns))
                    return
                dmg = _skipped(pos, nxt, f'unreadable record (type 0x{op:02x})', index,
                               last_end_ns)
                result.damage.append(dmg)
                pending = dmg if dmg.lost_messages and dmg.end_ns is None else None
                if nxt >= data_limit and footer is None:
                    dmg.what = 'the file ends inside a damaged or unfinished record'
                    return
                pos = nxt
                continue
            info, after = _message_indexes_after(mm, chunk.end, data_limit)
            entry = by_offset.get(pos)
            if chunk.raw is None:
                dmg = _lost_chunk(pos, after, chunk, info, entry, last_end_ns)
                result.damage.append(dmg)
                pending = dmg if dmg.end_ns is None else None
                pos = after
                continue
            if chunk.header_note or op != OP_CHUNK:
                what = (f'chunk header damaged ({chunk.header_note})' if op == OP_CHUNK
                        else f'chunk opcode damaged (0x{op:02x})')
                result.damage.append(Damage(pos, chunk.end, what + '; its messages are '
                                            'verified by the CRC and kept',
                                            lost_messages=False))
            schemas, channels, messages = chunk.records
            for s in schemas:
                result.schemas.setdefault(s.id, s)
            for c in channels:
                result.channels.setdefault(c.id, c)
            if chunk.crc:
                result.chunks_ok += 1
            else:
                result.chunks_unverified += 1
            if messages and pending is not None:
                pending.end_ns = min(t for _, t, _ in messages)
                pending = None
            raw = chunk.raw
            for channel_id, log_time, (a, b) in messages:
                _take(result, on_message, channel_id, log_time, raw, a, b)
            if messages:
                last_end_ns = max(t for _, t, _ in messages)
            _check_index(result, pos, chunk, messages, info, entry)
            pos = after
            continue
        # a record other than a chunk, within the data section: its length is trusted only
        # once its body parses to exactly that length
        try:
            if _crosses_chunk(chunk_starts, pos, end):
                raise Malformed('it runs over a chunk the index lists')
            message = _data_record(mm, pos, op, end, result, chunked)
        except (Malformed, struct.error) as exc:
            nxt = _resync(mm, pos + 1, data_limit)
            dmg = _skipped(pos, nxt, f'damaged record (type 0x{op:02x}: {exc})', index,
                           last_end_ns)
            result.damage.append(dmg)
            pending = dmg if dmg.lost_messages and dmg.end_ns is None else None
            pos = nxt
            continue
        if message is not None:
            channel_id, log_time, start = message
            _take(result, on_message, channel_id, log_time, mm, start, end)
            last_end_ns = log_time
        if op == OP_DATA_END:
            seen_data_end = True
            crc = struct.unpack_from('<I', mm, pos + 9)[0]
            if crc:
                result.data_crc = 'good' if _crc32(mm, pos) == crc else 'bad'
            if result.data_crc == 'bad':
                located = any(d.offset < pos for d in result.damage)
                result.damage.append(Damage(
                    0, pos, 'data section CRC mismatch' + (
                        '' if located else ': damage outside the messages (an index or '
                        'header record)'), lost_messages=False))
            pos = end
            break
        pos = end
    if footer is None:
        if seen_data_end:
            result.damage.append(Damage(pos, size, 'the file ends inside its summary (the '
                                        'writer did not finish closing it); every message '
                                        'was written', lost={}, lost_messages=False))
        elif not any(d.what.startswith('the file ends') for d in result.damage):
            result.damage.append(_truncated(data_limit, size, last_end_ns))
        return
    if result.summary_crc == 'bad':
        result.damage.append(Damage(footer, size, 'summary (index) CRC mismatch: the index '
                                    'is damaged', lost_messages=False))
    result.complete = result.summary_crc != 'bad'


def _skipped(pos, nxt, what, index, last_end_ns):
    """Damage of a region skipped by a resync; what it cost, if a verified index says."""
    if not index:
        return Damage(pos, nxt, what, start_ns=last_end_ns, lost=None)
    skipped = [e for e in index if pos <= e.offset < nxt]
    if not skipped:
        return Damage(pos, nxt, what + '; no chunk in it', lost={}, lost_messages=False)
    lost = {}
    for e in skipped:
        for cid, n in e.counts.items():
            lost[cid] = lost.get(cid, 0) + (n or 0)
    return Damage(pos, nxt, what, start_ns=min(e.start_ns for e in skipped),
                  end_ns=max(e.end_ns for e in skipped), lost=lost)


def _crosses_chunk(chunk_starts, pos, end):
    """True when (pos, end) covers the start of a chunk listed by a verified index."""
    i = bisect.bisect_right(chunk_starts, pos)
    return i < len(chunk_starts) and chunk_starts[i] < end


def _data_record(mm, pos, op, end, result, chunked):
    """Check a data-section record other than a chunk; a message's (channel, time, start)."""
    rec = Body(mm, pos + 9, end)
    message = None
    if op == OP_HEADER:
        if pos != len(MAGIC):
            raise Malformed('a header record after the start')
        rec.string()
        rec.string()
    elif op == OP_SCHEMA:
        s = Schema(rec.u16(), rec.string(), rec.string(), rec.blob())
        result.schemas.setdefault(s.id, s)
    elif op == OP_CHANNEL:
        c = Channel(rec.u16(), rec.u16(), rec.string(), rec.string(), rec.string_map())
        result.channels.setdefault(c.id, c)
    elif op == OP_MESSAGE:
        if chunked:
            raise Malformed('a message outside the chunks of a chunked file')
        channel_id, _, log_time, _ = struct.unpack('<HIQQ', rec.take(22))
        message = (channel_id, log_time, rec.pos)
        rec.pos = end
    elif op == OP_MESSAGE_INDEX:
        rec.u16()
        nbytes = rec.u32()
        if nbytes % 16:
            raise Malformed('a message index whose size is not whole entries')
        rec.take(nbytes)
    elif op == OP_METADATA:
        name = rec.string()
        values = rec.string_map()
        if name == CHANNEL_METADATA:
            schema, channel = channel_from_metadata(values)
            result.schemas.setdefault(schema.id, schema)
            result.channels.setdefault(channel.id, channel)
    elif op == OP_ATTACHMENT:
        rec.pos = end
    elif op == OP_DATA_END:
        rec.u32()
    else:
        raise Malformed('a summary record in the data section')
    if rec.pos != end:
        raise Malformed(f'its body is {rec.pos - pos - 9} bytes, its length says '
                        f'{end - pos - 9}')
    return message


def _crc32(mm, end, step=1 << 24):
    crc = 0
    for start in range(0, end, step):
        crc = zlib.crc32(mm[start:min(end, start + step)], crc)
    return crc


def _take(result, on_message, channel_id, log_time, buf, start, end):
    result.messages += 1
    result.counts[channel_id] = result.counts.get(channel_id, 0) + 1
    result.start_ns = log_time if result.start_ns is None else min(result.start_ns, log_time)
    result.end_ns = log_time if result.end_ns is None else max(result.end_ns, log_time)
    if on_message is not None:
        channel = result.channels.get(channel_id)
        schema = None if channel is None else result.schemas.get(channel.schema_id)
        on_message(channel_id, channel, schema, log_time, bytes(buf[start:end]))


def _truncated(pos, size, last_end_ns):
    return Damage(pos, size, 'the file ends without its summary (the writer did not close '
                  'it: killed or a power cut); messages not yet written are lost',
                  start_ns=last_end_ns, lost=None)


def _lost_chunk(pos, after, chunk, info, entry, last_end_ns):
    """Damage of a chunk whose contents are not trusted: when and what was lost."""
    dmg = Damage(pos, after, f'damaged chunk ({chunk.problem})', lost=None)
    if entry is not None:  # chunk index of a summary with a good CRC
        dmg.start_ns, dmg.end_ns = entry.start_ns, entry.end_ns
        if all(v is not None for v in entry.counts.values()):
            dmg.lost = dict(entry.counts)
    elif info:
        dmg.lost = {cid: n for cid, (n, _, _) in info.items()}
        firsts = [a for _, a, _ in info.values() if a is not None]
        lasts = [b for _, _, b in info.values() if b is not None]
        if firsts:
            dmg.start_ns, dmg.end_ns = min(firsts), max(lasts)
    if dmg.start_ns is None and chunk.start_ns <= chunk.end_ns and (
            last_end_ns is None or chunk.start_ns >= last_end_ns):
        dmg.start_ns, dmg.end_ns = chunk.start_ns, chunk.end_ns
    if dmg.start_ns is None:
        dmg.start_ns = last_end_ns
    return dmg


def _check_index(result, pos, chunk, messages, info, entry):
    """A good chunk's message index and chunk index must describe its messages."""
    counts = {}
    for channel_id, _, _ in messages:
        counts[channel_id] = counts.get(channel_id, 0) + 1
    problems = []
    if info and {c: n for c, (n, _, _) in info.items()} != counts:
        problems.append('message index')
    if messages:
        first = min(t for _, t, _ in messages)
        last = max(t for _, t, _ in messages)
        if (chunk.start_ns, chunk.end_ns) != (first, last):
            problems.append('chunk time range')
        if entry is not None and (entry.start_ns, entry.end_ns) != (first, last):
            problems.append('chunk index')
    if problems:
        result.damage.append(Damage(pos, chunk.end, f'{" and ".join(problems)} of the chunk '
                                    'disagree with its verified messages (kept)',
                                    lost_messages=False))


def _resync(mm, pos, limit):
    """The next offset at or after ``pos`` where a valid chunk record starts, else ``limit``."""
    stop = min(limit, pos + MAX_RESYNC_BYTES)
    while pos < stop:
        pos = mm.find(bytes([OP_CHUNK]), pos, stop)
        if pos < 0:
            break
        chunk = parse_chunk(mm, pos, limit)
        if chunk is not None and chunk.raw is not None and chunk.crc:
            return pos
        pos += 1
    return limit
