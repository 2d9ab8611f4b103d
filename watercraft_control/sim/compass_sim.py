"""A simulated fluxgate compass on a pseudo-terminal: ``watercraft sim compass``.

It emits HDG, HDT and/or HDM sentences (``core.nmea``) at a chosen
rate, paced as the chosen baud rate would pace them (10 bits per byte, 8N1), from a heading
profile (constant, steady turn, or a recorded file), with faults injected on demand: bad
checksums, truncated lines, garbage bytes, binary bytes inside a sentence, overlong lines,
dropouts, and the device disappearing and returning.

The stream itself is made by ``CompassStream``, a pure generator (no clock, no pty): each
tick returns the bytes to send and, beside them, what a correct receiver must make of them
(the valid sentences and the reject kind each fault must produce).  ``CompassSimulator``
plays such a stream on a ``PtyDevice`` in a thread; ``record_stream`` writes one to a file,
which is how test/data/compass/ was made.

The profile gives the boat's true heading; the sentences say what a compass would:
HDT = true, HDM = true - variation, HDG sensor = true - variation - deviation, with the
HDG deviation and variation fields filled only when the device is "programmed"
(``deviation_deg`` / ``variation_deg`` not None), else left empty.
"""

from dataclasses import dataclass
from dataclasses import field
import json
import math
import os
import random
import sys
import threading
import time

from watercraft_control.core import nmea
from watercraft_control.sim.pty_device import PtyDevice

DEFAULT_LINK = '/tmp/watercraft/compass'
SENTENCE_IDS = ('HDG', 'HDM', 'HDT')
FAULT_KINDS = ('bad_checksum', 'truncated', 'garbage', 'binary', 'overlong', 'dropout')


# ----------------------------------------------------------------------------- profiles

class ConstantHeading:
    """The same true heading (degrees) at every time."""

    def __init__(self, heading_deg):
        self.heading_deg = float(heading_deg)

    def __call__(self, t_s):
        return self.heading_deg % 360.0


class SteadyTurn:
    """A turn at a constant rate: heading = start + rate * t (degrees, deg/s, clockwise +)."""

    def __init__(self, start_deg, rate_deg_s):
        self.start_deg = float(start_deg)
        self.rate_deg_s = float(rate_deg_s)

    def __call__(self, t_s):
        return (self.start_deg + self.rate_deg_s * t_s) % 360.0


class RecordedProfile:
    """Headings from a file of ``time_s heading_deg`` rows (spaces or a comma; ``#`` comments).

    Between rows the heading is interpolated along the shorter way round; after the last
    row the profile starts again from the first (``loop=True``) or holds the last value.
    """

    def __init__(self, path, loop=True):
        rows = []
        with open(path, encoding='utf-8') as handle:
            for number, raw in enumerate(handle, 1):
                text = raw.split('#', 1)[0].replace(',', ' ').split()
                if not text:
                    continue
                if len(text) != 2:
                    raise ValueError(f'{path}:{number}: expected "time_s heading_deg"')
                rows.append((float(text[0]), float(text[1])))
        if not rows:
            raise ValueError(f'{path}: no heading rows')
        if any(b[0] <= a[0] for a, b in zip(rows, rows[1:])):
            raise ValueError(f'{path}: times must increase')
        self.rows = rows
        self.loop = loop

    def __call__(self, t_s):
        t0, t_end = self.rows[0][0], self.rows[-1][0]
        t = t0 + t_s
        if self.loop and t_end > t0:
            t = t0 + math.fmod(t_s, t_end - t0)
        if t <= t0:
            return self.rows[0][1] % 360.0
        for (ta, ha), (tb, hb) in zip(self.rows, self.rows[1:]):
            if t <= tb:
                delta = (hb - ha + 180.0) % 360.0 - 180.0
                return (ha + delta * (t - ta) / (tb - ta)) % 360.0
        return self.rows[-1][1] % 360.0


# ----------------------------------------------------------------------------- faults

@dataclass
class Faults:
    """Fault probabilities per emitted sentence (at most one fault per sentence).

    ``disconnect_every_s`` > 0 makes the device disappear that often (mid-sentence) for
    ``disconnect_for_s`` seconds.
    """

    bad_checksum: float = 0.0
    truncated: float = 0.0
    garbage: float = 0.0
    binary: float = 0.0
    overlong: float = 0.0
    dropout: float = 0.0
    disconnect_every_s: float = 0.0
    disconnect_for_s: float = 1.0

    def total(self):
        return sum(getattr(self, kind) for kind in FAULT_KINDS)


@dataclass
class Tick:
    """What one tick of the stream sends and what a correct receiver makes of it.

    ``chunks``: bytes in order.  ``valid``: (sentence_id, heading field value, true heading
    of the profile) of each sentence that must be accepted.  ``rejects``: the reject kind
    (``nmea.REJECT_KINDS``) each fault must produce.  ``faults``: the fault kinds
    injected.  ``disconnect``: True when the device disappears after the chunks (a partial
    sentence is among them).  ``away``: the device is still gone (nothing is sent).
    ``valid_chunks``: index in ``chunks`` of each entry of ``valid``.
    """

    t_s: float
    chunks: list = field(default_factory=list)
    valid: list = field(default_factory=list)
    rejects: list = field(default_factory=list)
    faults: list = field(default_factory=list)
    disconnect: bool = False
    away: bool = False
    valid_chunks: list = field(default_factory=list)


def _field(value):
    text = f'{value % 360.0:.1f}'
    return '0.0' if text == '360.0' else text


def _east_west(value):
    return f'{abs(value):.1f},{"E" if value >= 0 else "W"}'


class CompassStream:
    """Pure generator of a compass byte stream with faults and the expected outcome.

    Parameters
    ----------
    profile : callable
        ``profile(t_s) -> true heading in degrees``.
    rate_hz : float
        Ticks per second; each tick sends one of each of ``sentences``.
    sentences : sequence of str
        Any of ``'HDG'``, ``'HDM'``, ``'HDT'``.
    talker : str
        Two-letter talker id (``'HC'`` for a compass).
    deviation_deg, variation_deg : float or None
        What the HDG fields say (east positive); None leaves them empty ("not programmed").
    short_hdg : bool
        Send KVH's short ``$HCHDG,x.x,*hh`` form.
    faults : Faults, optional
    seed : int, optional
        Seed of the fault choices (the same seed gives the same stream).
    """

    def __init__(self, profile, rate_hz=10.0, sentences=('HDG',), talker='HC',
                 deviation_deg=None, variation_deg=None, short_hdg=False, faults=None,
                 seed=None):
        for sid in sentences:
            if sid not in SENTENCE_IDS:
                raise ValueError(f'unknown sentence {sid!r}; choose from {SENTENCE_IDS}')
        if not sentences:
            raise ValueError('at least one sentence type is needed')
        if len(talker) != 2 or not talker.isalpha() or not talker.isupper():
            raise ValueError(f'talker must be two upper-case letters, not {talker!r}')
        if not rate_hz > 0:
            raise ValueError(f'rate_hz must be positive, not {rate_hz}')
        self.profile = profile
        self.rate_hz = float(rate_hz)
        self.sentences = tuple(sentences)
        self.talker = talker
        self.deviation_deg = deviation_deg
        self.variation_deg = variation_deg
        self.short_hdg = short_hdg
        self.faults = faults or Faults()
        self.rng = random.Random(seed)
        self._partial_open = False     # last bytes sent end inside a sentence
        self._next_disconnect = self.faults.disconnect_every_s or None
        self._away_until = None

    # -- sentence text
    def bodies(self, t_s):
        """[(sentence_id, body, heading field value, true heading)] at ``t_s``."""
        true = self.profile(t_s)
        variation = self.variation_deg or 0.0
        deviation = self.deviation_deg or 0.0
        out = []
        for sid in self.sentences:
            if sid == 'HDT':
                text = _field(true)
                body = f'{self.talker}HDT,{text},T'
            elif sid == 'HDM':
                text = _field(true - variation)
                body = f'{self.talker}HDM,{text},M'
            else:
                text = _field(true - variation - deviation)
                if self.short_hdg:
                    body = f'{self.talker}HDG,{text},'
                else:
                    dev = '' if self.deviation_deg is None else _east_west(self.deviation_deg)
                    var = '' if self.variation_deg is None else _east_west(self.variation_deg)
                    body = f'{self.talker}HDG,{text},{dev or ","},{var or ","}'
            out.append((sid, body, float(text), true))
        return out

    # -- the stream
    def bytes_per_tick(self):
        """Bytes of one fault-free tick (to check that the baud rate can carry the rate)."""
        return sum(len(nmea.format_sentence(entry[1])) for entry in self.bodies(0.0))

    def tick(self, index):
        """The ``index``-th tick (they must be asked for in order, from 0)."""
        t_s = index / self.rate_hz
        tick = Tick(t_s=t_s)
        if self._away_until is not None:
            if t_s < self._away_until:
                tick.away = True
                return tick
            self._away_until = None
        disconnect_now = (self._next_disconnect is not None and t_s >= self._next_disconnect)
        for number, (sid, body, value, true) in enumerate(self.bodies(t_s)):
            sentence = nmea.format_sentence(body)
            if disconnect_now and number == 0:
                # Gone in the middle of a sentence: the receiver sees a cut line, then nothing.
                cut = self.rng.randint(2, len(sentence) - 3)
                self._send(tick, sentence[:cut], partial=True)
                tick.faults.append('disconnect')
                tick.rejects.append(nmea.TRUNCATED)
                tick.disconnect = True
                self._away_until = t_s + self.faults.disconnect_for_s
                self._next_disconnect = self._away_until + self.faults.disconnect_every_s
                return tick
            kind = self._choose_fault()
            if kind == 'dropout':
                tick.faults.append(kind)
                continue
            if kind == 'garbage':
                self._garbage(tick)
                kind = None            # the sentence after the garbage is good
            if kind is None:
                self._send(tick, sentence)
                tick.valid.append((sid, value, round(true, 6)))
                tick.valid_chunks.append(len(tick.chunks) - 1)
            else:
                getattr(self, '_' + kind)(tick, body, sentence)
        return tick

    def _choose_fault(self):
        roll = self.rng.random()
        for kind in FAULT_KINDS:
            probability = getattr(self.faults, kind)
            if roll < probability:
                return kind
            roll -= probability
        return None

    def _send(self, tick, data, partial=False):
        tick.chunks.append(bytes(data))
        self._partial_open = partial

    def _bad_checksum(self, tick, body, sentence):
        wrong = nmea.checksum(body) ^ self.rng.randint(1, 255)
        self._send(tick, f'${body}*{wrong:02X}\r\n'.encode('ascii'))
        tick.faults.append('bad_checksum')
        tick.rejects.append(nmea.BAD_CHECKSUM)

    def _truncated(self, tick, body, sentence):
        line = sentence[:-2]
        cut = self.rng.randint(1, len(line) - 1)
        kept = line[:cut]
        tick.faults.append('truncated')
        if self.rng.random() < 0.5:
            # Cut, then the line end: the checksum is missing or incomplete.
            self._send(tick, kept + b'\r\n')
            tick.rejects.append(nmea.BAD_CHECKSUM if b'*' in kept else nmea.MISSING_CHECKSUM)
        else:
            # Cut, and the next sentence starts at once: the receiver sees a '$' too soon.
            self._send(tick, kept, partial=True)
            tick.rejects.append(nmea.TRUNCATED)

    def _garbage(self, tick):
        if self._partial_open:
            return  # garbage after a cut line would merge into it: keep the outcome exact
        count = self.rng.randint(1, 24)
        # Line noise: any byte but '$' and the line ends, starting with a non-printable one.
        pool = [b for b in range(256) if b not in (0x24, 0x0D, 0x0A)]
        data = bytes([self.rng.choice([b for b in pool if b < 0x20 or b > 0x7E])]
                     + [self.rng.choice(pool) for _ in range(count - 1)])
        self._send(tick, data)
        tick.faults.append('garbage')
        tick.rejects.append(nmea.GARBAGE)

    def _binary(self, tick, body, sentence):
        position = self.rng.randint(1, len(sentence) - 3)
        byte = self.rng.choice([b for b in range(256)
                                if (b < 0x20 or b > 0x7E) and b not in (0x0D, 0x0A)])
        self._send(tick, sentence[:position] + bytes([byte]) + sentence[position + 1:])
        tick.faults.append('binary')
        tick.rejects.append(nmea.BINARY)

    def _overlong(self, tick, body, sentence):
        # Well formed with a right checksum, only too long: the length alone must reject it.
        padding = ',' * (nmea.MAX_SENTENCE_CHARS - len(sentence) + self.rng.randint(1, 40))
        self._send(tick, nmea.format_sentence(body + padding))
        tick.faults.append('overlong')
        tick.rejects.append(nmea.TOO_LONG)


def record_stream(stream, ticks, bytes_path, expected_path=None):
    """Write ``ticks`` ticks of ``stream`` to ``bytes_path`` and the expected outcome as JSON.

    A disconnect is recorded as what the receiver sees: a cut sentence, then no bytes for
    ``disconnect_for_s``.

    Returns
    -------
    dict
        The expected outcome: ``valid`` [[sentence_id, heading field, true heading]],
        ``rejects`` {kind: count}, ``faults`` {kind: count}.
    """
    valid, rejects, faults = [], {}, {}
    data = bytearray()
    for index in range(int(ticks)):
        tick = stream.tick(index)
        data += b''.join(tick.chunks)
        valid.extend(list(entry) for entry in tick.valid)
        for kind in tick.rejects:
            rejects[kind] = rejects.get(kind, 0) + 1
        for kind in tick.faults:
            faults[kind] = faults.get(kind, 0) + 1
    # A cut line at the very end is closed by no '$': it counts as truncated only when the
    # receiver is told the stream ended (HeadingDecoder.reset(), as after a lost device).
    expected = {'valid': valid, 'rejects': rejects, 'faults': faults,
                'trailing_partial': stream._partial_open,
                'sentences': list(stream.sentences), 'talker': stream.talker,
                'deviation_deg': stream.deviation_deg, 'variation_deg': stream.variation_deg,
                'short_hdg': stream.short_hdg, 'rate_hz': stream.rate_hz}
    with open(bytes_path, 'wb') as handle:
        handle.write(bytes(data))
    if expected_path is not None:
        with open(expected_path, 'w', encoding='utf-8') as handle:
            json.dump(expected, handle, indent=1)
            handle.write('\n')
    return expected


# ----------------------------------------------------------------------------- the device

@dataclass
class SentRecord:
    """A valid sentence written to the pty: when (monotonic s), which, what heading."""

    time_s: float
    sentence_id: str
    heading_deg: float


class CompassSimulator:
    """A compass on a pty, playing a ``CompassStream`` in real time in its own thread.

    Parameters
    ----------
    link : str, optional
        Stable path of the port (a symlink to the pty); None = only the pty's own name.
    baud : int
        Pacing of the output: 10 bits per byte.  A rate the baud cannot carry is refused.
    rate_hz : float
        Ticks per second.
    profile : callable, optional
        ``profile(t_s) -> true heading``; default ``ConstantHeading(0.0)``.
    stream_kwargs
        Passed to ``CompassStream`` (sentences, talker, deviation_deg, variation_deg,
        short_hdg, faults, seed).

    Attributes
    ----------
    port : str
        What the program under test opens.
    sent : list of SentRecord
        Valid sentences written to the pty (faulty ones are not listed).
    ticks : int
        Ticks played so far.
    """

    def __init__(self, link=None, baud=4800, rate_hz=10.0, profile=None, **stream_kwargs):
        self.stream = CompassStream(profile or ConstantHeading(0.0), rate_hz=rate_hz,
                                    **stream_kwargs)
        needed = self.stream.bytes_per_tick() * 10.0 * self.stream.rate_hz
        if needed > baud:
            raise ValueError(f'{self.stream.bytes_per_tick()} bytes x {rate_hz} Hz needs '
                             f'{needed:.0f} baud, more than {baud}')
        if link:
            os.makedirs(os.path.dirname(os.path.abspath(link)), exist_ok=True)
        self.baud = int(baud)
        self.device = PtyDevice(link=link, baud=baud)
        self.sent = []
        self.faults_sent = {}
        self.ticks = 0
        self.disconnects = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._paused = False
        self._thread = None
        self._t0 = None

    @property
    def port(self):
        return self.device.port

    @property
    def plugged(self):
        return self.device.plugged and not self._paused

    def start(self):
        """Start emitting (returns at once)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name='compass-sim', daemon=True)
            self._thread.start()
        return self

    def stop(self):
        """Stop emitting and remove the pty (and its link)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        with self._lock:
            self.device.unplug()

    def unplug(self):
        """The device disappears (the link goes, reads on the open port fail)."""
        with self._lock:
            self._paused = True
            self.device.unplug()
            self.disconnects += 1

    def plug(self):
        """The device returns behind the same link name and emits again."""
        with self._lock:
            self.device.plug()
            self._paused = False

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _flush_unread(self):
        # A real line does not store what nobody reads; a pty would, and a late reader
        # would then get seconds-old headings as if new.  Drop a backlog over one second.
        import fcntl
        import struct
        import termios

        fd = getattr(self.device, '_slave_fd', None)
        if fd is None:
            return
        try:
            raw = fcntl.ioctl(fd, termios.FIONREAD, struct.pack('i', 0))
            if struct.unpack('i', raw)[0] > self.baud / 10:
                termios.tcflush(fd, termios.TCIFLUSH)
        except OSError:
            pass

    def _write(self, data):
        """Write under the lock, then wait as the line would take to carry the bytes.

        Returns the monotonic time the bytes were handed to the pty, or None if they were not.
        """
        start = time.monotonic()
        with self._lock:
            if self._paused or not self.device.plugged:
                return None
            self._flush_unread()
            ok = self.device.write(data)
            written = time.monotonic()
        remaining = len(data) * 10.0 / self.baud - (time.monotonic() - start)
        if remaining > 0:
            self._stop.wait(remaining)
        return written if ok else None

    def _run(self):
        self._t0 = time.monotonic()
        period = 1.0 / self.stream.rate_hz
        index = 0
        scheduled_away = False
        while not self._stop.is_set():
            due = self._t0 + index * period
            delay = due - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                break
            tick = self.stream.tick(index)
            index += 1
            self.ticks = index
            valid = dict(zip(tick.valid_chunks, tick.valid))
            for number, chunk in enumerate(tick.chunks):
                written = self._write(chunk)
                if written is not None and number in valid:
                    sid, value, _ = valid[number]
                    self.sent.append(SentRecord(written, sid, value))
            for kind in tick.faults:
                self.faults_sent[kind] = self.faults_sent.get(kind, 0) + 1
            if tick.disconnect:
                self.unplug()
                scheduled_away = True
            elif scheduled_away and not tick.away:
                self.plug()
                scheduled_away = False


# ----------------------------------------------------------------------------- command line

def _profile_from_args(args):
    if args.profile:
        return RecordedProfile(args.profile)
    if args.turn_rate:
        return SteadyTurn(args.heading, args.turn_rate)
    return ConstantHeading(args.heading)


def _faults_from_args(args):
    return Faults(bad_checksum=args.bad_checksum, truncated=args.truncated,
                  garbage=args.garbage, binary=args.binary, overlong=args.overlong,
                  dropout=args.dropout, disconnect_every_s=args.disconnect_every,
                  disconnect_for_s=args.disconnect_for)


def _handle(args):
    from watercraft_msgs_py.cli import CommandError

    sentences = tuple(s.strip().upper() for s in args.sentences.split(',') if s.strip())
    try:
        profile = _profile_from_args(args)
        faults = _faults_from_args(args)
        if faults.total() > 1.0:
            raise ValueError('fault probabilities add up to more than 1')
        kwargs = dict(sentences=sentences, talker=args.talker, deviation_deg=args.deviation,
                      variation_deg=args.variation, short_hdg=args.short_hdg, faults=faults,
                      seed=args.seed)
        if args.record:
            stream = CompassStream(profile, rate_hz=args.rate, **kwargs)
            ticks = int(round((args.duration or 10.0) * args.rate))
            expected = record_stream(stream, ticks, args.record, args.expected)
            print(f'wrote {args.record}: {len(expected["valid"])} valid sentences, '
                  f'faults {expected["faults"]}')
            return 0
        sim = CompassSimulator(link=args.link, baud=args.baud, rate_hz=args.rate,
                               profile=profile, **kwargs)
    except (OSError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    sim.start()
    print(f'compass on {sim.port} ({sim.device.slave_name}), {args.baud} baud, '
          f'{args.rate:g} Hz {",".join(sentences)}; Ctrl-C to stop', file=sys.stderr)
    try:
        deadline = time.monotonic() + args.duration if args.duration else None
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        sim.stop()
    print(f'sent {len(sim.sent)} valid sentences in {sim.ticks} ticks, faults '
          f'{sim.faults_sent}, {sim.disconnects} disconnects', file=sys.stderr)
    return 0


def register(subparsers):
    """Add ``compass`` to the ``watercraft sim`` subcommands."""
    parser = subparsers.add_parser(
        'compass', help='a simulated NMEA 0183 fluxgate compass on a pty',
        description='Emit HDG/HDT/HDM sentences on a pseudo-terminal (or record them to a '
                    'file), paced at the baud rate, with injectable faults.')
    parser.add_argument('--link', default=DEFAULT_LINK,
                        help=f'stable port name, a symlink to the pty (default {DEFAULT_LINK})')
    parser.add_argument('--baud', type=int, default=4800, help='pacing baud rate (4800)')
    parser.add_argument('--rate', type=float, default=10.0,
                        help='ticks per second, each sends one of each type (10)')
    parser.add_argument('--sentences', default='HDG',
                        help='comma-separated types to send each tick: HDG,HDT,HDM (HDG)')
    parser.add_argument('--talker', default='HC', help='talker id (HC)')
    parser.add_argument('--heading', type=float, default=0.0,
                        help='true heading in degrees (or the start of a turn)')
    parser.add_argument('--turn-rate', type=float, default=0.0,
                        help='steady turn in deg/s, clockwise positive')
    parser.add_argument('--profile', help='file of "time_s heading_deg" rows to play (loops)')
    parser.add_argument('--deviation', type=float, default=None,
                        help='deviation in degrees, east positive: shapes HDG and fills its '
                             'deviation field (default 0, field empty)')
    parser.add_argument('--variation', type=float, default=None,
                        help='variation in degrees, east positive: shapes HDG and HDM and '
                             'fills the HDG variation field (default 0, field empty)')
    parser.add_argument('--short-hdg', action='store_true',
                        help="KVH's short form $HCHDG,x.x,*hh")
    for kind in FAULT_KINDS:
        parser.add_argument(f'--{kind.replace("_", "-")}', type=float, default=0.0,
                            metavar='P', help=f'probability per sentence of the {kind} fault')
    parser.add_argument('--disconnect-every', type=float, default=0.0, metavar='S',
                        help='the device disappears every S seconds (0 = never)')
    parser.add_argument('--disconnect-for', type=float, default=2.0, metavar='S',
                        help='and stays away S seconds (2)')
    parser.add_argument('--seed', type=int, default=None, help='seed of the fault choices')
    parser.add_argument('--duration', type=float, default=None,
                        help='stop after this many seconds (with --record: length, 10)')
    parser.add_argument('--record', metavar='FILE',
                        help='write the stream to FILE instead of a pty (no pacing)')
    parser.add_argument('--expected', metavar='JSON',
                        help='with --record: write the expected outcome beside it')
    parser.set_defaults(handler=_handle)
