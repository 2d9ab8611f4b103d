"""NMEA 0183 heading sentences: framing, checksum and table-driven parsing (pure, no ROS).

The compass protocol (the Honeywell HMR3000 manual's sentences):

- ``$--HDG,heading,deviation,E/W,variation,E/W*hh`` magnetic sensor heading, with the
  deviation and variation the device has been programmed with (empty = not programmed);
  KVH compasses may send the short form ``$HCHDG,x.x,*hh``.
- ``$--HDM,heading,M*hh`` magnetic heading; ``$--HDT,heading,T*hh`` true heading.
- Any talker id (HC, HE, II, ...).  ``*hh`` is the XOR of every character between ``$`` and
  ``*`` as two hex digits; a wrong or missing checksum drops the sentence.
- A sentence is at most 82 characters including ``$`` and CR LF.

Three layers, each usable alone: ``NmeaFramer`` cuts a byte stream into candidate sentences
(and discards overlong lines, binary runs and bytes outside sentences without losing the
next good sentence); ``parse_sentence`` checks one sentence and converts its fields through
``SENTENCE_FIELDS``; ``HeadingDecoder`` chains both and counts every kind of rejected input.
"""

from dataclasses import dataclass
import re

MAX_SENTENCE_CHARS = 82          # NMEA 0183: '$' to LF inclusive
MAX_BODY_CHARS = MAX_SENTENCE_CHARS - 2   # without CR LF: '$' .. '*hh'

# Kinds of rejected input, as counted by the framer and the parser (diagnostic keys).
TOO_LONG = 'too_long'                # more than 82 characters before the line end
BINARY = 'binary'                    # a byte outside printable ASCII inside a sentence
GARBAGE = 'garbage'                  # a run of bytes outside any sentence (no '$')
TRUNCATED = 'truncated'              # a sentence cut off by the next '$' (no line end)
MISSING_CHECKSUM = 'missing_checksum'
BAD_CHECKSUM = 'bad_checksum'        # wrong value, or not exactly two hex digits
BAD_ADDRESS = 'bad_address'          # not '$' + talker (2) + sentence id (3 letters)
UNSUPPORTED = 'unsupported'          # a well-formed sentence that is not HDG/HDM/HDT
BAD_FIELD = 'bad_field'              # a field that does not convert (or is out of range)
NULL_HEADING = 'null_heading'        # a valid sentence whose heading field is empty

REJECT_KINDS = (TOO_LONG, BINARY, GARBAGE, TRUNCATED, MISSING_CHECKSUM, BAD_CHECKSUM,
                BAD_ADDRESS, UNSUPPORTED, BAD_FIELD, NULL_HEADING)

_ADDRESS = re.compile(r'[A-Z]{2}[A-Z]{3}\Z')
_HEX2 = re.compile(r'[0-9A-Fa-f]{2}\Z')
_NUMBER = re.compile(r'[+-]?(\d+(\.\d*)?|\.\d+)\Z')


class NmeaError(ValueError):
    """A sentence was rejected; ``kind`` is one of ``REJECT_KINDS``."""

    def __init__(self, kind, message):
        super().__init__(message)
        self.kind = kind


def checksum(body):
    """XOR of every character of ``body`` (the text between ``$`` and ``*``).

    Parameters
    ----------
    body : str or bytes
        The sentence without ``$``, ``*hh`` and the line end.

    Returns
    -------
    int
        The checksum, 0 to 255.
    """
    data = body.encode('ascii') if isinstance(body, str) else bytes(body)
    value = 0
    for byte in data:
        value ^= byte
    return value


def format_sentence(body):
    """Return the complete sentence ``$body*HH\\r\\n`` as ASCII bytes.

    Parameters
    ----------
    body : str
        Address and fields, e.g. ``'HCHDT,86.2,T'``.

    Returns
    -------
    bytes
    """
    return f'${body}*{checksum(body):02X}\r\n'.encode('ascii')


# ----------------------------------------------------------------------------- framing

class NmeaFramer:
    """Cuts a byte stream into candidate sentences (``'$...'`` text without the line end).

    A ``$`` always starts a new sentence (a sentence still open is then counted as
    truncated), CR or LF ends one, and at most ``max_chars`` characters (including ``$``
    and CR LF) are kept: an overlong line or a line with a byte outside printable ASCII is
    discarded up to the next ``$``, so the next good sentence is never lost.  Bytes outside
    a sentence are counted once per run as garbage.

    ``rejects`` maps each kind (``TOO_LONG``, ``BINARY``, ``GARBAGE``, ``TRUNCATED``) to its
    count; ``on_reject(kind)`` is called as well when given.
    """

    def __init__(self, max_chars=MAX_SENTENCE_CHARS, on_reject=None):
        self.max_body = max_chars - 2
        self.on_reject = on_reject
        self.rejects = {}
        self._buf = bytearray()
        self._state = 'idle'            # idle | garbage | sentence | discard

    def _reject(self, kind):
        self.rejects[kind] = self.rejects.get(kind, 0) + 1
        if self.on_reject is not None:
            self.on_reject(kind)

    def reset(self):
        """Forget a partial sentence (after a reconnect: its end will never come)."""
        if self._state == 'sentence' and self._buf:
            self._reject(TRUNCATED)
        self._buf.clear()
        self._state = 'idle'

    def feed(self, data):
        """Add received bytes; return the complete candidate sentences they finish.

        Parameters
        ----------
        data : bytes
            Any bytes, in chunks of any size.

        Returns
        -------
        list of str
            Sentences from ``$`` to before the line end, in order of arrival.
        """
        out = []
        for byte in bytes(data):
            if byte == 0x24:                                  # '$'
                if self._state == 'sentence':
                    self._reject(TRUNCATED)
                self._buf = bytearray(b'$')
                self._state = 'sentence'
            elif byte in (0x0D, 0x0A):                        # CR or LF
                if self._state == 'sentence':
                    out.append(self._buf.decode('ascii'))
                self._buf = bytearray()
                self._state = 'idle'
            elif self._state == 'sentence':
                if byte < 0x20 or byte > 0x7E:
                    self._reject(BINARY)
                    self._state = 'discard'
                elif len(self._buf) >= self.max_body:
                    self._reject(TOO_LONG)
                    self._state = 'discard'
                else:
                    self._buf.append(byte)
            elif self._state == 'idle':
                self._reject(GARBAGE)
                self._state = 'garbage'
            # 'garbage' and 'discard' swallow bytes until '$' or a line end.
        return out


# ----------------------------------------------------------------------------- parsing

@dataclass(frozen=True)
class HeadingSentence:
    """One accepted heading sentence.

    ``heading_deg`` is what the sentence's heading field says, in degrees clockwise from
    north: the magnetic sensor heading for HDG, the magnetic heading for HDM, the true
    heading for HDT.  ``deviation_deg`` and ``variation_deg`` (HDG only) are signed, east
    positive, and None when the device has not been programmed with them.
    """

    talker: str
    sentence_id: str
    heading_deg: float
    deviation_deg: float | None = None
    variation_deg: float | None = None


def degrees(text):
    """Convert a heading field (decimal degrees) to float; None when the field is empty.

    Parameters
    ----------
    text : str
        The field, e.g. ``'271.1'``.

    Returns
    -------
    float or None
        Degrees; a heading must lie in [0, 360] (360 is sent by some devices for north).

    Raises
    ------
    ValueError
        Not a decimal number, or outside [0, 360].
    """
    if text == '':
        return None
    if not _NUMBER.match(text):
        raise ValueError(f'not a number: {text!r}')
    value = float(text)
    if not 0.0 <= value <= 360.0:
        raise ValueError(f'heading {value} outside [0, 360]')
    return value


def degrees_east_west(text, hemisphere):
    """Convert an angle field and its E/W field to signed degrees, east positive.

    Parameters
    ----------
    text : str
        Unsigned decimal degrees (deviation or variation), empty when not programmed.
    hemisphere : str
        ``'E'``, ``'W'``, or empty together with an empty ``text``.

    Returns
    -------
    float or None
        Degrees east positive (in [-180, 180]); None when both fields are empty.

    Raises
    ------
    ValueError
        Not a number, out of range, or a direction other than E/W with a value.
    """
    if text == '' and hemisphere == '':
        return None
    if text == '' or not _NUMBER.match(text):
        raise ValueError(f'not an angle: {text!r}')
    value = float(text)
    if not 0.0 <= value <= 180.0:
        raise ValueError(f'angle {value} outside [0, 180]')
    if hemisphere == 'E':
        return value
    if hemisphere == 'W':
        return -value
    raise ValueError(f'direction {hemisphere!r} is not E or W')


def _constant(expected):
    def check(text):
        if text not in ('', expected):
            raise ValueError(f'expected {expected!r}, got {text!r}')
        return None
    return check


# Sentence id -> list of (attribute, converter, field indices).  Missing trailing fields
# count as empty (KVH's short HDG form), so a short sentence means "not programmed".
SENTENCE_FIELDS = {
    'HDG': [
        ('heading_deg', degrees, (0,)),
        ('deviation_deg', degrees_east_west, (1, 2)),
        ('variation_deg', degrees_east_west, (3, 4)),
    ],
    'HDM': [
        ('heading_deg', degrees, (0,)),
        (None, _constant('M'), (1,)),
    ],
    'HDT': [
        ('heading_deg', degrees, (0,)),
        (None, _constant('T'), (1,)),
    ],
}


def split_checked(sentence):
    """Check the checksum and address of a sentence; return (talker, id, fields).

    Parameters
    ----------
    sentence : str
        ``'$' + body + '*hh'``, without the line end.

    Returns
    -------
    tuple of (str, str, list of str)

    Raises
    ------
    NmeaError
        With kind MISSING_CHECKSUM, BAD_CHECKSUM or BAD_ADDRESS.
    """
    if not sentence.startswith('$'):
        raise NmeaError(BAD_ADDRESS, 'sentence does not start with $')
    star = sentence.rfind('*')
    if star < 0:
        raise NmeaError(MISSING_CHECKSUM, 'no *hh checksum')
    body, given = sentence[1:star], sentence[star + 1:]
    if not _HEX2.match(given):
        raise NmeaError(BAD_CHECKSUM, f'checksum {given!r} is not two hex digits')
    if '*' in body:
        raise NmeaError(BAD_CHECKSUM, 'more than one *')
    expected = checksum(body)
    if int(given, 16) != expected:
        raise NmeaError(BAD_CHECKSUM, f'checksum {given} != computed {expected:02X}')
    fields = body.split(',')
    address = fields[0]
    if not _ADDRESS.match(address):
        raise NmeaError(BAD_ADDRESS, f'address {address!r} is not talker + sentence id')
    return address[:2], address[2:], fields[1:]


def parse_sentence(sentence):
    """Parse one HDG, HDM or HDT sentence from any talker.

    Parameters
    ----------
    sentence : str
        ``'$HCHDG,271.1,10.7,E,12.2,W*52'`` (a trailing CR LF is tolerated).

    Returns
    -------
    HeadingSentence

    Raises
    ------
    NmeaError
        ``kind`` says why: MISSING_CHECKSUM, BAD_CHECKSUM, BAD_ADDRESS, UNSUPPORTED (a good
        sentence of another type), BAD_FIELD, NULL_HEADING (heading field empty).
    """
    talker, sentence_id, fields = split_checked(sentence.rstrip('\r\n'))
    table = SENTENCE_FIELDS.get(sentence_id)
    if table is None:
        raise NmeaError(UNSUPPORTED, f'sentence {talker}{sentence_id} not handled')
    width = 1 + max(i for _, _, indices in table for i in indices)
    if len(fields) > width:
        raise NmeaError(BAD_FIELD, f'{sentence_id} has {len(fields)} fields, at most {width}')
    fields = fields + [''] * (width - len(fields))
    values = {}
    for name, convert, indices in table:
        try:
            value = convert(*(fields[i] for i in indices))
        except ValueError as exc:
            raise NmeaError(BAD_FIELD, f'{sentence_id} {name or "field"}: {exc}') from None
        if name is not None:
            values[name] = value
    if values['heading_deg'] is None:
        raise NmeaError(NULL_HEADING, f'{sentence_id} with an empty heading field')
    return HeadingSentence(talker=talker, sentence_id=sentence_id, **values)


# ----------------------------------------------------------------------------- stream

class HeadingDecoder:
    """Framer and parser together: bytes in, accepted heading sentences out, rejects counted.

    ``counts`` maps every reject kind seen (framer and parser) to its count;
    ``accepted`` counts the sentences returned; ``on_reject(kind, message)`` is called for
    each rejected input when given (a node logs the first of each kind).
    """

    def __init__(self, max_chars=MAX_SENTENCE_CHARS, on_reject=None):
        self.counts = {}
        self.accepted = 0
        self.on_reject = on_reject
        self.framer = NmeaFramer(max_chars=max_chars, on_reject=self._framer_reject)

    def _count(self, kind, message):
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if self.on_reject is not None:
            self.on_reject(kind, message)

    def _framer_reject(self, kind):
        self._count(kind, f'framing: {kind.replace("_", " ")}')

    def feed(self, data):
        """Return the HeadingSentences completed by ``data`` (bytes)."""
        return [s for s in (self.decode_line(line) for line in self.framer.feed(data))
                if s is not None]

    def decode_line(self, line):
        """Parse one framed line; return a HeadingSentence or None (counted) when rejected."""
        try:
            sentence = parse_sentence(line)
        except NmeaError as exc:
            self._count(exc.kind, str(exc))
            return None
        self.accepted += 1
        return sentence

    def reset(self):
        """Forget a partial sentence (the device was lost)."""
        self.framer.reset()
