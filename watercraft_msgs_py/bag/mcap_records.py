"""MCAP records (https://mcap.dev/spec) parsed from raw bytes, without trusting any length.

The mcap library's readers assume a well-formed file; a scan of a damaged one needs every
field read against the record that holds it (``Malformed`` when it runs past), and a
chunk delimited by whichever of its two sizes its CRC confirms.
"""

from dataclasses import dataclass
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
OP_ATTACHMENT = 0x09
OP_METADATA = 0x0C
OP_DATA_END = 0x0F
KNOWN_OPS = frozenset(range(0x01, 0x10))
FOOTER_SIZE = 1 + 8 + 20 + len(MAGIC)
CHUNK_FIXED = 8 + 8 + 8 + 4  # start, end, uncompressed size, CRC


class Malformed(Exception):
    """A record body that does not parse (a damaged length, string or count)."""


class Body:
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
        inner = Body(self.data, self.pos, self.pos + nbytes)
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


def decompress(compression, data):
    """A chunk's records; Malformed unless ``data`` is exactly one whole compressed frame.

    Bytes left after the frame mean the chunk was delimited wrongly (a damaged size).
    """
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard

        stream = zstandard.ZstdDecompressor().decompressobj()
        try:
            raw = stream.decompress(bytes(data))
        except zstandard.ZstdError as exc:
            raise Malformed(f'zstd cannot decompress it ({exc})') from None
        if stream.unused_data or not stream.eof:
            raise Malformed('zstd data does not end with the chunk')
        return raw
    if compression == 'lz4':
        import lz4.frame

        stream = lz4.frame.LZ4FrameDecompressor()
        try:
            raw = stream.decompress(bytes(data))
        except RuntimeError as exc:
            raise Malformed(f'lz4 cannot decompress it ({exc})') from None
        if stream.unused_data or not stream.eof:
            raise Malformed('lz4 data does not end with the chunk')
        return raw
    raise Malformed(f'unknown compression {compression!r}')


def inner_records(raw):
    """Parse a chunk's uncompressed records into (schemas, channels, messages)."""
    body = Body(raw)
    schemas, channels, messages = [], [], []
    while body.pos < body.end:
        op = body.take(1)[0]
        length = body.u64()
        rec = Body(raw, body.pos, body.pos + length)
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


# A Metadata record holding one channel and its schema: written outside the chunks, a
# second copy of what the chunk that introduces the channel holds.
CHANNEL_METADATA = 'watercraft_channel'


def channel_metadata(channel_id, topic, message_encoding, schema_id, schema_name,
                     schema_encoding, schema_data, metadata):
    """The string map of a ``CHANNEL_METADATA`` record."""
    out = {'channel_id': str(channel_id), 'topic': topic,
           'message_encoding': message_encoding, 'schema_id': str(schema_id),
           'schema_name': schema_name, 'schema_encoding': schema_encoding,
           'schema_data': schema_data}
    out.update({f'channel.{k}': v for k, v in metadata.items()})
    out['crc'] = str(_map_crc(out))  # outside a chunk, nothing else would vouch for it
    return out


def _map_crc(values):
    text = '\0'.join(f'{k}\0{v}' for k, v in sorted(values.items()) if k != 'crc')
    return zlib.crc32(text.encode())


def channel_from_metadata(values):
    """(Schema, Channel) from a ``CHANNEL_METADATA`` string map; Malformed if incomplete."""
    if values.get('crc') != str(_map_crc(values)):
        raise Malformed('a channel metadata record that fails its CRC')
    try:
        schema = Schema(int(values['schema_id']), values['schema_name'],
                        values['schema_encoding'], values['schema_data'].encode())
        channel = Channel(int(values['channel_id']), schema.id, values['topic'],
                          values['message_encoding'],
                          {k[len('channel.'):]: v for k, v in values.items()
                           if k.startswith('channel.')})
    except (KeyError, ValueError):
        raise Malformed('an incomplete channel metadata record') from None
    return schema, channel


@dataclass
class ChunkRecord:
    end: int  # file offset after the record
    start_ns: int
    end_ns: int
    crc: int
    compression: str
    raw: bytes | None = None  # verified uncompressed records
    records: tuple = ()  # their (schemas, channels, messages)
    problem: str | None = None  # why the contents are not trusted
    header_note: str | None = None  # a damaged header field that did not cost data


def parse_chunk(mm, pos, size):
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
    agree = csize == length - fixed
    candidates = [n for n in dict.fromkeys((csize, length - fixed))
                  if 0 <= n and data_start + n <= size]
    chunk = None
    for used in candidates:
        chunk = ChunkRecord(data_start + used, start_ns, end_ns, crc, compression)
        if not agree:
            chunk.header_note = 'record length' if used == csize else 'compressed size'
        try:
            raw = decompress(compression, mm[data_start:data_start + used])
            if crc and zlib.crc32(raw) != crc:
                raise Malformed('CRC mismatch')
            if len(raw) != usize:
                if not crc:
                    raise Malformed('uncompressed size differs from its header')
                chunk.header_note = 'uncompressed size'
            chunk.records = inner_records(raw)
            chunk.raw = raw
            return chunk
        except Malformed as exc:
            chunk.problem = str(exc)
    # Sizes that disagree and neither confirmed: the record cannot be delimited.
    return chunk if agree else None
