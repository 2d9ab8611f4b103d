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

The scan uses the schemas and channels of the summary when its CRC is good, so a damaged
first chunk (where the writer put them) does not cost the later chunks.
"""

from dataclasses import dataclass
from dataclasses import field
import mmap
import struct
import zlib

MAGIC = b'\x89MCAP0\r\n'

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_DATA_END = 0x0F
KNOWN_OPS = frozenset(range(0x01, 0x10))
FOOTER_SIZE = 1 + 8 + 20 + len(MAGIC)
CHUNK_FIXED = 8 + 8 + 8 + 4  # start, end, uncompressed size, CRC
MAX_RESYNC_BYTES = 1 << 28  # give up searching for a valid chunk after this many bytes


class Malformed(Exception):
    """A record body that does not parse (a damaged length, string or count)."""


class _Body:
    """Little-endian reader over one record body; Malformed past its end."""

    def __init__(self, data, pos=0, end=None):
        self.data = data
        self.pos = pos
        self.end = len(data) if end is None else end

    def take(self, n):
        if n < 0 or self.pos + n > self.end:
            raise Malformed(f'field of {n} bytes runs past the record')
        start, self.pos = self.pos, self.pos + n
        return self.data[start:self.pos]

    def u16(self):
        return struct.unpack('<H', self.take(2))[0]

    def u32(self):
        return struct.unpack('<I', self.take(4))[0]

    def u64(self):
        return struct.unpack('<Q', self.take(8))[0]

    def string(self):
        try:
            return bytes(self.take(self.u32())).decode()
        except UnicodeDecodeError:
            raise Malformed('string is not UTF-8') from None

    def blob(self):
        return bytes(self.take(self.u32()))

    def string_map(self):
        nbytes = self.u32()
        inner = _Body(self.data, self.pos, self.pos + nbytes)
        if inner.end > self.end:
            raise Malformed('map runs past the record')
        out = {}
        while inner.pos < inner.end:
            key = inner.string()
            out[key] = inner.string()
        self.pos = inner.end
        return out


@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict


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


def _decompress(compression, data, size):
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard

        try:
            return zstandard.ZstdDecompressor().decompressobj().decompress(bytes(data))
        except zstandard.ZstdError as exc:
            raise Malformed(f'zstd cannot decompress it ({exc})') from None
    if compression == 'lz4':
        import lz4.frame

        try:
            return lz4.frame.decompress(bytes(data))
        except RuntimeError as exc:
            raise Malformed(f'lz4 cannot decompress it ({exc})') from None
    raise Malformed(f'unknown compression {compression!r}')


def _inner_records(raw):
    """Parse a chunk's uncompressed records into (schemas, channels, messages)."""
    body = _Body(raw)
    schemas, channels, messages = [], [], []
    while body.pos < body.end:
        op = body.take(1)[0]
        length = body.u64()
        rec = _Body(raw, body.pos, body.pos + length)
        if rec.end > body.end:
            raise Malformed('a record runs past the end of its chunk')
        if op == OP_SCHEMA:
            schemas.append(Schema(rec.u16(), rec.string(), rec.string(), rec.blob()))
        elif op == OP_CHANNEL:
            channels.append(Channel(rec.u16(), rec.u16(), rec.string(), rec.string(),
                                    rec.string_map()))
        elif op == OP_MESSAGE:
            channel_id, _, log_time, _ = struct.unpack('<HIQQ', rec.take(22))
            messages.append((channel_id, log_time, (rec.pos, rec.end)))
        elif op not in KNOWN_OPS:
            raise Malformed(f'unknown record type 0x{op:02x} inside a chunk')
        body.pos = rec.end
    return schemas, channels, messages


@dataclass
class _Chunk:
    end: int  # file offset after the record
    start_ns: int
    end_ns: int
    crc: int
    compression: str
    raw: bytes | None = None  # verified uncompressed records
    records: tuple = ()  # their (schemas, channels, messages)
    problem: str | None = None  # why the contents are not trusted
    header_note: str | None = None  # a damaged header field that did not cost data


def _parse_chunk(mm, pos, size):
    """Parse the chunk record at ``pos``; None if it is not structurally a chunk record.

    The compressed size and the record length say the same thing twice: when one of them
    is damaged, the other (confirmed by the CRC) still delimits the chunk.
    """
    if pos + 9 + CHUNK_FIXED + 4 > size:
        return None
    length = struct.unpack_from('<Q', mm, pos + 1)[0]
    start_ns, end_ns, usize, crc = struct.unpack_from('<QQQI', mm, pos + 9)
    p = pos + 9 + CHUNK_FIXED
    clen = struct.unpack_from('<I', mm, p)[0]
    if clen > 8 or p + 4 + clen + 8 > size:
        return None
    try:
        compression = bytes(mm[p + 4:p + 4 + clen]).decode()
    except UnicodeDecodeError:
        return None
    p += 4 + clen
    csize = struct.unpack_from('<Q', mm, p)[0]
    data_start = p + 8
    fixed = CHUNK_FIXED + 4 + clen + 8
    candidates = []
    for size_from, note in ((csize, None), (length - fixed, 'record length')):
        if 0 <= size_from and data_start + size_from <= size and size_from not in candidates:
            candidates.append(size_from)
    if not candidates:
        return None
    first = None
    for n, used in enumerate(candidates):
        chunk = _Chunk(data_start + used, start_ns, end_ns, crc, compression)
        if len(candidates) > 1 or csize != length - fixed:
            chunk.header_note = ('record length' if used == csize else 'compressed size')
        try:
            raw = _decompress(compression, mm[data_start:data_start + used], usize)
            if crc and zlib.crc32(raw) != crc:
                raise Malformed('CRC mismatch')
            if len(raw) != usize:
                chunk.header_note = 'uncompressed size'
                if not crc:
                    raise Malformed('uncompressed size differs from its header')
            chunk.records = _inner_records(raw)
            chunk.raw = raw
            return chunk
        except Malformed as exc:
            chunk.problem = str(exc)
            if first is None:
                first = chunk
    if csize != length - fixed and len(candidates) > 1:
        return None  # neither reading of the sizes gives a valid chunk: not trustworthy
    return first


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
            rec = _Body(mm, pos + 9, pos + 9 + length)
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
        Return at the first damaged region (to name it in an error).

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
    data_limit = size if footer is None else footer
    if bytes(mm[:8]) != MAGIC:
        result.damage.append(Damage(0, 8, 'the file does not start with the MCAP magic',
                                    lost_messages=False))
    pos = 8
    last_end_ns = None
    seen_data_end = False
    pending = None  # Damage awaiting the start of the next good chunk (its time range end)
    while pos < data_limit:
        if stop_early and result.damage:
            return
        if pos + 9 > data_limit:
            result.damage.append(_truncated(pos, size, last_end_ns))
            return
        op = mm[pos]
        length = struct.unpack_from('<Q', mm, pos + 1)[0]
        end = pos + 9 + length
        if op == OP_CHUNK or op not in KNOWN_OPS or end > data_limit:
            chunk = _parse_chunk(mm, pos, data_limit)
            if op != OP_CHUNK and (chunk is None or chunk.raw is None or not chunk.crc):
                chunk = None  # only a chunk its CRC confirms stands in for another record
            if chunk is None:
                if footer is None and op in KNOWN_OPS and op != OP_CHUNK and end > data_limit:
                    result.damage.append(_truncated(pos, size, last_end_ns))
                    return
                nxt = _resync(mm, pos + 1, data_limit)
                dmg = Damage(pos, nxt, f'unreadable record (type 0x{op:02x})',
                             start_ns=last_end_ns, lost=None)
                result.damage.append(dmg)
                pending = dmg
                if nxt >= data_limit:
                    if footer is None:
                        dmg.what = 'the file ends inside a damaged or unfinished record'
                    return
                pos = nxt
                continue
            if chunk.end > data_limit:
                result.damage.append(_truncated(pos, size, last_end_ns))
                return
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
        # a record other than a chunk, complete within the data section
        if op == OP_SCHEMA or op == OP_CHANNEL or op == OP_MESSAGE:
            try:
                rec = _Body(mm, pos + 9, end)
                if op == OP_SCHEMA:
                    s = Schema(rec.u16(), rec.string(), rec.string(), rec.blob())
                    result.schemas.setdefault(s.id, s)
                elif op == OP_CHANNEL:
                    c = Channel(rec.u16(), rec.u16(), rec.string(), rec.string(),
                                rec.string_map())
                    result.channels.setdefault(c.id, c)
                else:
                    channel_id, _, log_time, _ = struct.unpack('<HIQQ', rec.take(22))
                    _take(result, on_message, channel_id, log_time, mm, rec.pos, end)
                    last_end_ns = log_time
            except (Malformed, struct.error) as exc:
                nxt = _resync(mm, pos + 1, data_limit)
                result.damage.append(Damage(pos, nxt, f'damaged record: {exc}',
                                            start_ns=last_end_ns, lost=None))
                pos = nxt
                continue
        elif op == OP_MESSAGE_INDEX:
            pass  # checked against its chunk right after the chunk
        elif op == OP_DATA_END:
            seen_data_end = True
            crc = struct.unpack_from('<I', mm, pos + 9)[0] if length >= 4 else 0
            if crc:
                result.data_crc = 'good' if _crc32(mm, pos) == crc else 'bad'
            if result.data_crc == 'bad':
                located = any(d.offset < pos for d in result.damage)
                result.damage.append(Damage(
                    0, pos, 'data section CRC mismatch' + (
                        '' if located else ': damage outside the chunks\' messages (an '
                        'index or header record)'), lost_messages=False))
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
        chunk = _parse_chunk(mm, pos, limit)
        if chunk is not None and chunk.raw is not None and chunk.crc:
            return pos
        pos += 1
    return limit
