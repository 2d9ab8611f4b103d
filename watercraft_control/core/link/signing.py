"""MAVLink 2 framing with message signing, on pymavlink's own parser and signature check.

Every frame on the shore link is signed (MAVLink 2 message signing: link id, 48-bit
timestamp in 10 us units since 2015-01-01, the first 6 bytes of SHA-256(key, frame)).
``SignedLink`` feeds datagrams through pymavlink's ``MAVLink.parse_buffer`` with a signing
key and an ``allow_unsigned_callback`` that refuses everything, and adds what pymavlink
leaves out:

- each dropped frame is counted by why: ``unsigned`` (MAVLink 1, or MAVLink 2 without a
  signature), ``bad_signature`` (wrong key or altered), ``replayed`` (timestamp not newer
  than the stream's last one), ``stale`` (a new stream more than a minute behind, or a frame
  held back: see below), ``malformed`` (CRC, length) and ``unknown_message``;
- a frame with a bad signature does not move its stream's timestamp (pymavlink records the
  timestamp before it checks the signature, so a forged frame with a far-future timestamp
  would otherwise lock the real sender out);
- a signed frame of a message id pymavlink does not know is dropped (pymavlink returns such
  frames before any signature check);
- held-back frames are stale: a frame whose transit time (local clock minus its timestamp)
  exceeds the smallest seen on its stream by more than ``max_delay_s`` is refused, so frames
  captured and released later are refused without the two hosts' clocks being synchronised;
- the stream timestamps and our own are saved (``TimestampStore``), so that frames captured
  before a restart cannot be replayed after it.  A command (COMMAND_LONG) is saved before it
  is returned; other frames every ``save_period_s``.
"""

from dataclasses import dataclass
import json
import os
from pathlib import Path
import time

from pymavlink.dialects.v20 import common as mavlink

MAVLINK_EPOCH_S = 1420070400          # 2015-01-01T00:00:00Z, the signing timestamp's origin
UNITS_PER_S = 100000                  # the signing timestamp counts 10 us
NEW_STREAM_WINDOW = 6000 * 1000       # pymavlink's rule: a new stream may be 1 min behind

UNSIGNED = 'unsigned'
BAD_SIGNATURE = 'bad_signature'
REPLAYED = 'replayed'
STALE = 'stale'
MALFORMED = 'malformed'
UNKNOWN_MESSAGE = 'unknown_message'
DROP_REASONS = (UNSIGNED, BAD_SIGNATURE, REPLAYED, STALE, MALFORMED, UNKNOWN_MESSAGE)

SAVED_MESSAGES = ('COMMAND_LONG', 'COMMAND_INT')


def mavlink_timestamp(wall_s):
    """A wall-clock time (s since 1970) as a signing timestamp (10 us since 2015)."""
    return max(0, int((float(wall_s) - MAVLINK_EPOCH_S) * UNITS_PER_S))


def _refuse_unsigned(mav, msg_id):
    # Nothing unsigned is accepted, not even a RADIO_STATUS (pymavlink's callback contract).
    return False


@dataclass(frozen=True)
class FrameSignature:
    """The signature block's fields of a signed MAVLink 2 frame, read before any check."""

    link_id: int
    system_id: int
    component_id: int
    timestamp: int

    @property
    def stream(self):
        return (self.link_id, self.system_id, self.component_id)


def split_frames(data):
    """Split a datagram into whole MAVLink frames; returns ``(frames, junk_bytes)``."""
    frames, junk, i, n = [], 0, 0, len(data)
    while i < n:
        magic = data[i]
        if magic == mavlink.PROTOCOL_MARKER_V2 and i + 3 <= n:
            size = 12 + data[i + 1]
            if data[i + 2] & mavlink.MAVLINK_IFLAG_SIGNED:
                size += mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
        elif magic == mavlink.PROTOCOL_MARKER_V1 and i + 2 <= n:
            size = 8 + data[i + 1]
        else:
            junk += 1
            i += 1
            continue
        if i + size > n:
            junk += n - i
            break
        frames.append(bytes(data[i:i + size]))
        i += size
    return frames, junk


def frame_signature(frame):
    """The FrameSignature of a signed MAVLink 2 frame, or None for an unsigned one."""
    if (len(frame) < 10 + 2 + mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
            or frame[0] != mavlink.PROTOCOL_MARKER_V2
            or not frame[2] & mavlink.MAVLINK_IFLAG_SIGNED):
        return None
    block = frame[-mavlink.MAVLINK_SIGNATURE_BLOCK_LEN:]
    return FrameSignature(link_id=block[0], system_id=frame[5], component_id=frame[6],
                          timestamp=int.from_bytes(block[1:7], 'little'))


class TimestampStore:
    """Our signing timestamp and every stream's last one, in a JSON file kept 0600.

    Parameters
    ----------
    path : str or Path
        The file (written by replacing a temporary file beside it).
    """

    def __init__(self, path):
        self.path = Path(os.path.expanduser(str(path)))

    def load(self):
        """``(own_timestamp, {stream: timestamp})``; ``(0, {})`` when there is no file yet.

        Raises
        ------
        ValueError
            The file exists but cannot be read as a timestamp file (a corrupt file must not
            silently reset the replay protection).
        """
        try:
            text = self.path.read_text(encoding='utf-8')
        except FileNotFoundError:
            return 0, {}
        try:
            data = json.loads(text)
            own = int(data['own'])
            streams = {(int(s[0]), int(s[1]), int(s[2])): int(s[3]) for s in data['streams']}
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            raise ValueError(f'{self.path}: not a signing timestamp file ({exc}); remove it '
                             'only if no one can replay old frames to this host') from None
        return own, streams

    def save(self, own, streams):
        data = {'own': int(own),
                'streams': [[*key, int(ts)] for key, ts in sorted(streams.items())]}
        self.path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + '.tmp')
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, 'w', encoding='utf-8') as stream:
            json.dump(data, stream)
        os.replace(tmp, self.path)


class SignedLink:
    """One end of a signed MAVLink 2 link: packs outgoing and verifies incoming frames.

    Parameters
    ----------
    key : LinkKey
        The shared secret.
    system_id, component_id : int
        This end's MAVLink ids.
    link_id : int
        This end's signing link id (0..255).
    store : TimestampStore, optional
        Where the timestamps persist; None keeps them in memory only (tests).
    max_delay_s : float
        A frame whose transit time exceeds the stream's smallest by more than this is stale.
    save_period_s : float
        At most this long between saves of the timestamps (commands are saved at once).
    wall_clock : callable
        ``() -> seconds since 1970``; injected for tests.

    Attributes
    ----------
    dropped : dict of str to int
        Frames dropped, by reason (``DROP_REASONS``).
    accepted : int
        Frames accepted.
    """

    def __init__(self, key, system_id, component_id, link_id=0, store=None, max_delay_s=1.0,
                 save_period_s=0.5, wall_clock=time.time):
        self.mav = mavlink.MAVLink(None, srcSystem=int(system_id),
                                   srcComponent=int(component_id))
        self.mav.robust_parsing = True
        self.store = store
        self.max_delay = int(float(max_delay_s) * UNITS_PER_S)
        self.save_period_s = float(save_period_s)
        self.wall_clock = wall_clock
        own, streams = store.load() if store is not None else (0, {})
        signing = self.mav.signing
        signing.secret_key = key.secret
        signing.link_id = int(link_id)
        signing.sign_outgoing = True
        signing.allow_unsigned_callback = _refuse_unsigned
        signing.timestamp = max(own + 1, mavlink_timestamp(wall_clock()))
        signing.stream_timestamps = dict(streams)
        self._min_transit = {}
        self._last_save_s = None
        self._dirty = False
        self.dropped = {reason: 0 for reason in DROP_REASONS}
        self.accepted = 0
        self.junk_bytes = 0

    # -- out -----------------------------------------------------------------------------
    def pack(self, msg):
        """The signed frame of a pymavlink message (e.g. ``link.mav.heartbeat_encode(...)``)."""
        signing = self.mav.signing
        # Tie our timestamp to the wall clock (pymavlink only adds 1 per frame), so the
        # other end's staleness check sees real transit times.
        signing.timestamp = max(signing.timestamp, mavlink_timestamp(self.wall_clock()))
        frame = bytes(msg.pack(self.mav))
        # as pymavlink's own send() does: the next frame gets the next sequence number (the
        # receiver counts losses by its gaps)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.mav.total_packets_sent += 1
        self.mav.total_bytes_sent += len(frame)
        return frame

    # -- in ------------------------------------------------------------------------------
    def receive(self, datagram):
        """Verify the frames of one datagram; returns the accepted pymavlink messages."""
        frames, junk = split_frames(datagram)
        if junk:
            self.junk_bytes += junk
            self.dropped[MALFORMED] += 1
        accepted = []
        for frame in frames:
            msg = self._receive_frame(frame)
            if msg is not None:
                accepted.append(msg)
        self._maybe_save(force=any(m.get_type() in SAVED_MESSAGES for m in accepted))
        return accepted

    def _drop(self, reason):
        self.dropped[reason] += 1
        return None

    def _receive_frame(self, frame):
        signature = frame_signature(frame)
        signing = self.mav.signing
        before = None if signature is None else signing.stream_timestamps.get(signature.stream)
        own_before = signing.timestamp
        try:
            msgs = self.mav.parse_buffer(frame) or []
        except mavlink.MAVError:
            msgs = []
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        if len(msgs) != 1:
            return self._drop(MALFORMED)
        msg = msgs[0]
        if isinstance(msg, mavlink.MAVLink_unknown):
            # returned before any signature check: never trusted
            return self._drop(UNSIGNED if signature is None else UNKNOWN_MESSAGE)
        if isinstance(msg, mavlink.MAVLink_bad_data):
            if 'signature' not in str(msg.reason).lower():
                return self._drop(MALFORMED)
            if signature is None:
                return self._drop(UNSIGNED)
            # undo pymavlink's record of a timestamp it had not verified yet
            if before is None:
                signing.stream_timestamps.pop(signature.stream, None)
            else:
                signing.stream_timestamps[signature.stream] = before
            if before is not None and signature.timestamp <= before:
                return self._drop(REPLAYED)
            if before is None and signature.timestamp + NEW_STREAM_WINDOW < own_before:
                return self._drop(STALE)
            return self._drop(BAD_SIGNATURE)
        if signature is None:
            # pymavlink accepted an unsigned frame: only if signing were off; refuse anyway
            return self._drop(UNSIGNED)
        transit = mavlink_timestamp(self.wall_clock()) - signature.timestamp
        best = self._min_transit.get(signature.stream)
        if best is None or transit < best:
            self._min_transit[signature.stream] = best = transit
        if transit - best > self.max_delay:
            return self._drop(STALE)
        self.accepted += 1
        self._dirty = True
        return msg

    # -- persistence ---------------------------------------------------------------------
    def _maybe_save(self, force=False):
        if self.store is None or not self._dirty:
            return
        now = time.monotonic()
        if force or self._last_save_s is None or now - self._last_save_s >= self.save_period_s:
            self.flush()

    def flush(self):
        """Save the timestamps now (call at shutdown)."""
        if self.store is None:
            return
        self._last_save_s = time.monotonic()
        self._dirty = False
        self.store.save(self.mav.signing.timestamp, self.mav.signing.stream_timestamps)

    @property
    def timestamp(self):
        """Our current signing timestamp (10 us units since 2015)."""
        return self.mav.signing.timestamp

    def counts(self):
        """Accepted and dropped frames, for diagnostics."""
        values = {'accepted': self.accepted}
        values.update({f'dropped_{reason}': n for reason, n in self.dropped.items()})
        return values
