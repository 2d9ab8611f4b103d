"""The boat's view for the shore: a read-only stream of JPEG frames and diagnostics, latest only.

MAVLink's own image transport (DATA_TRANSMISSION_HANDSHAKE + ENCAPSULATED_DATA) cuts a
frame into 253-byte datagrams with no retransmission: at 5 % loss a 20 KB JPEG (about 80
datagrams) arrives whole in under 2 % of tries.  So the picture travels on a TCP
connection of its own, beside the MAVLink link, and carries nothing that could command the
boat (the boat never reads anything from it but the key's proof).

Protocol (all integers big-endian):

1. boat -> shore: ``MAGIC`` (4 bytes) and a 16-byte random nonce;
2. shore -> boat: ``HMAC-SHA256(secret, CONTEXT + nonce)`` (32 bytes), the same 32-byte
   secret that signs the MAVLink link; a wrong or late proof closes the connection;
3. boat -> shore, for ever: records, each a ``FRAME_HEADER`` (kind, payload length uint32,
   stamp float64 seconds on the boat's clock, sequence uint32) and the payload: kind
   ``'WCVF'`` a JPEG picture (the overlay), kind ``'WCVD'`` the boat's diagnostics as UTF-8
   JSON (``{"statuses": [{"name", "level", "message", "age_s"}]}``).

The sender keeps one slot per client and kind: a record that arrives while the previous
one is still being written replaces the waiting one, so a slow link drops frames instead of
queueing them (the picture is never older than one frame plus the link's delay).

Pure framing here (``proof``, ``FrameParser``); sockets and threads in ``VideoServer`` and
``VideoClient`` (injected sockets are fine: they take connected or listening ones).
"""

from dataclasses import dataclass
import hashlib
import hmac
import os
import select
import socket
import struct
import threading
import time

MAGIC = b'WCV1'
CONTEXT = b'watercraft video v1'
NONCE_BYTES = 16
PROOF_BYTES = 32
KIND_JPEG = b'WCVF'
KIND_DIAGNOSTICS = b'WCVD'
KINDS = (KIND_JPEG, KIND_DIAGNOSTICS)
FRAME_HEADER = struct.Struct('>4sIdI')
MAX_FRAME_BYTES = 8 * 1024 * 1024
HANDSHAKE_TIMEOUT_S = 2.0
DEFAULT_VIDEO_PORT = 14560


class VideoProtocolError(ValueError):
    """Bytes that are not this protocol (wrong magic, oversize frame, bad proof)."""


def proof(secret, nonce):
    """The shore's answer to ``nonce``: HMAC-SHA256 of ``CONTEXT + nonce`` under ``secret``."""
    if len(secret) != 32:
        raise ValueError('the link secret has 32 bytes')
    return hmac.new(bytes(secret), CONTEXT + bytes(nonce), hashlib.sha256).digest()


def encode_frame(payload, stamp_s, seq, kind=KIND_JPEG):
    """One record on the wire: header and payload."""
    payload = bytes(payload)
    if kind not in KINDS:
        raise ValueError(f'unknown record kind {kind!r}')
    if len(payload) > MAX_FRAME_BYTES:
        raise ValueError(f'record of {len(payload)} bytes exceeds {MAX_FRAME_BYTES}')
    return FRAME_HEADER.pack(kind, len(payload), float(stamp_s), int(seq) & 0xFFFFFFFF) \
        + payload


@dataclass(frozen=True)
class VideoFrame:
    """A received record: ``kind``, ``data``, the boat's ``stamp_s`` and ``seq``, arrival."""

    data: bytes
    stamp_s: float
    seq: int
    received_s: float
    kind: bytes = KIND_JPEG


class FrameParser:
    """Incremental parser of the frame stream: ``feed(bytes)`` returns complete frames.

    Raises VideoProtocolError on a wrong magic or an oversize length (the stream cannot be
    resynchronised then: the caller closes the connection).
    """

    def __init__(self):
        self._buffer = bytearray()

    def feed(self, data, now_s=0.0):
        self._buffer += data
        frames = []
        while len(self._buffer) >= FRAME_HEADER.size:
            magic, length, stamp, seq = FRAME_HEADER.unpack_from(self._buffer)
            if magic not in KINDS:
                raise VideoProtocolError(f'bad record kind {bytes(magic)!r}')
            if length > MAX_FRAME_BYTES:
                raise VideoProtocolError(f'frame length {length} exceeds {MAX_FRAME_BYTES}')
            end = FRAME_HEADER.size + length
            if len(self._buffer) < end:
                break
            frames.append(VideoFrame(bytes(self._buffer[FRAME_HEADER.size:end]), stamp, seq,
                                     now_s, bytes(magic)))
            del self._buffer[:end]
        return frames


def _recv_exactly(sock, count, deadline):
    data = bytearray()
    while len(data) < count:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise TimeoutError('handshake timed out')
        sock.settimeout(remaining)
        chunk = sock.recv(count - len(data))
        if not chunk:
            raise ConnectionError('connection closed during the handshake')
        data += chunk
    return bytes(data)


class _Client:
    """One authenticated shore connection with a one-frame slot."""

    def __init__(self, sock, address):
        self.sock = sock
        self.address = address
        self.slots = {}
        self.cond = threading.Condition()
        self.closed = False
        self.sent = 0
        self.replaced = 0


class VideoServer:
    """The boat's end: accepts shore connections that prove the key, sends them frames.

    Parameters
    ----------
    secret : bytes
        The link's 32-byte signing secret.
    bind : (str, int)
        Listening address (port 0: any; see ``address``).
    max_clients : int
        Connections beyond this are closed at once.
    """

    def __init__(self, secret, bind=('0.0.0.0', DEFAULT_VIDEO_PORT), max_clients=4):
        if len(secret) != 32:
            raise ValueError('the link secret has 32 bytes')
        self._secret = bytes(secret)
        self._bind = bind
        self.max_clients = int(max_clients)
        self._lock = threading.Lock()
        self._clients = []
        self._sock = None
        self._thread = None
        self._running = threading.Event()
        self._seq = 0
        self.refused = 0
        self.accepted = 0
        self.frames_offered = 0

    @property
    def address(self):
        return self._sock.getsockname() if self._sock is not None else None

    def start(self):
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(self._bind)
        sock.listen(4)
        sock.settimeout(0.2)
        self._sock = sock
        self._running.set()
        self._thread = threading.Thread(target=self._accept_loop, name='video-accept',
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self):
        self._running.clear()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        with self._lock:
            clients, self._clients = self._clients, []
        for client in clients:
            self._close(client)

    def clients(self):
        with self._lock:
            return len(self._clients)

    def offer(self, payload, stamp_s, kind=KIND_JPEG):
        """Put a record in every client's slot of its kind (replacing a waiting one)."""
        self._seq += 1
        self.frames_offered += 1
        record = encode_frame(payload, stamp_s, self._seq, kind)
        with self._lock:
            clients = list(self._clients)
        for client in clients:
            with client.cond:
                if kind in client.slots:
                    client.replaced += 1
                client.slots[kind] = record
                client.cond.notify()

    # -- threads -------------------------------------------------------------------------
    def _accept_loop(self):
        while self._running.is_set():
            try:
                sock, address = self._sock.accept()
            except (TimeoutError, socket.timeout):
                continue
            except OSError:
                return
            threading.Thread(target=self._handshake, args=(sock, address),
                             name='video-handshake', daemon=True).start()

    def _handshake(self, sock, address):
        try:
            nonce = os.urandom(NONCE_BYTES)
            sock.sendall(MAGIC + nonce)
            answer = _recv_exactly(sock, PROOF_BYTES, time.monotonic() + HANDSHAKE_TIMEOUT_S)
            if not hmac.compare_digest(answer, proof(self._secret, nonce)):
                raise VideoProtocolError('wrong key proof')
        except (OSError, TimeoutError, VideoProtocolError, ConnectionError):
            self.refused += 1
            sock.close()
            return
        with self._lock:
            if len(self._clients) >= self.max_clients:
                self.refused += 1
                sock.close()
                return
            client = _Client(sock, address)
            self._clients.append(client)
            self.accepted += 1
        sock.settimeout(5.0)
        self._send_loop(client)

    def _send_loop(self, client):
        while self._running.is_set() and not client.closed:
            with client.cond:
                if not client.slots:
                    client.cond.wait(0.2)
                payload = b''.join(client.slots.values())
                client.slots.clear()
            if not payload:
                continue
            try:
                client.sock.sendall(payload)
                client.sent += 1
            except OSError:
                break
        with self._lock:
            if client in self._clients:
                self._clients.remove(client)
        self._close(client)

    @staticmethod
    def _close(client):
        client.closed = True
        with client.cond:
            client.cond.notify_all()
        try:
            client.sock.close()
        except OSError:
            pass


class VideoClient:
    """The shore's end: connects, proves the key, keeps the latest record; reconnects.

    ``latest(kind)`` returns the newest VideoFrame of that kind or None; ``on_frame(frame)``
    (optional) is called from the client's thread for every record.
    """

    def __init__(self, boat, secret, on_frame=None, retry_s=1.0):
        self.boat = (str(boat[0]), int(boat[1]))
        self._secret = bytes(secret)
        self.on_frame = on_frame
        self.retry_s = float(retry_s)
        self._latest = {}
        self._lock = threading.Lock()
        self._running = threading.Event()
        self._thread = None
        self._sock = None
        self.frames = 0
        self.connected = False
        self.last_error = ''

    def start(self):
        self._running.set()
        self._thread = threading.Thread(target=self._run, name='video-client', daemon=True)
        self._thread.start()
        return self

    def stop(self):
        self._running.clear()
        sock = self._sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    def latest(self, kind=KIND_JPEG):
        with self._lock:
            return self._latest.get(kind)

    def _run(self):
        while self._running.is_set():
            try:
                self._session()
            except (OSError, TimeoutError, ConnectionError, VideoProtocolError) as exc:
                self.last_error = str(exc) or type(exc).__name__
            self.connected = False
            end = time.monotonic() + self.retry_s
            while self._running.is_set() and time.monotonic() < end:
                time.sleep(0.05)

    def _session(self):
        sock = socket.create_connection(self.boat, timeout=HANDSHAKE_TIMEOUT_S)
        self._sock = sock
        try:
            hello = _recv_exactly(sock, len(MAGIC) + NONCE_BYTES,
                                  time.monotonic() + HANDSHAKE_TIMEOUT_S)
            if hello[:len(MAGIC)] != MAGIC:
                raise VideoProtocolError('not a watercraft video stream')
            sock.sendall(proof(self._secret, hello[len(MAGIC):]))
            parser = FrameParser()
            self.connected = True
            self.last_error = ''
            while self._running.is_set():
                ready, _, _ = select.select([sock], [], [], 0.2)
                if not ready:
                    continue
                data = sock.recv(65536)
                if not data:
                    raise ConnectionError('the boat closed the video stream')
                for frame in parser.feed(data, time.monotonic()):
                    self.frames += 1
                    with self._lock:
                        self._latest[frame.kind] = frame
                    if self.on_frame is not None:
                        self.on_frame(frame)
        finally:
            self._sock = None
            sock.close()
