"""A reconnecting serial line reader: one thread that opens, reads, frames and hands over.

Opening, losing and reopening the device are normal events: the reader starts
whether or not the device is there, retries with a backoff, and reports every change of
state through ``on_state(state, detail)``; it never raises into its owner.  The port is
opened through an injected callable, so tests pass a pty, ``loop://`` or a fake.

States: ``ABSENT`` (could not open; detail says why), ``OPEN`` (reading), ``LOST`` (was
open, then a read failed: unplugged, EIO, port gone; detail names the error), ``CLOSED``
(stopped by ``stop()``).  After ``LOST`` the reader goes back to opening with backoff.
"""

import threading
import time

ABSENT = 'absent'
OPEN = 'open'
LOST = 'lost'
CLOSED = 'closed'


class LineSplitter:
    """Default framing: CR and/or LF end a line; overlong lines are dropped.

    ``feed(data) -> list of str`` (ASCII, undecodable bytes replaced), ``reset()`` forgets
    a partial line.  ``dropped`` counts overlong lines.
    """

    def __init__(self, max_chars=256):
        self.max_chars = max_chars
        self.dropped = 0
        self._buf = bytearray()
        self._overlong = False

    def feed(self, data):
        out = []
        for byte in bytes(data):
            if byte in (0x0D, 0x0A):
                if self._buf and not self._overlong:
                    out.append(self._buf.decode('ascii', errors='replace'))
                self._buf.clear()
                self._overlong = False
            elif not self._overlong:
                if len(self._buf) >= self.max_chars:
                    self.dropped += 1
                    self._overlong = True
                    self._buf.clear()
                else:
                    self._buf.append(byte)
        return out

    def reset(self):
        self._buf.clear()
        self._overlong = False


def serial_opener(port, baud, timeout_s=0.1):
    """Return a callable that opens ``port`` with pyserial at ``baud``, 8N1.

    Parameters
    ----------
    port : str
        Device name (``/dev/ttyUSB0``, a pty link) or a pyserial URL (``loop://``).
    baud : int
        Bits per second.
    timeout_s : float
        Read timeout: how long one read waits for data, so ``stop()`` is honoured promptly.

    Returns
    -------
    callable
        ``open_port() -> serial.Serial``; it raises ``serial.SerialException`` or
        ``OSError`` when the device is not there.
    """
    def open_port():
        import serial

        return serial.serial_for_url(
            port, baudrate=int(baud), bytesize=serial.EIGHTBITS, parity=serial.PARITY_NONE,
            stopbits=serial.STOPBITS_ONE, timeout=timeout_s, xonxoff=False, rtscts=False)

    return open_port


def _describe(exc):
    text = str(exc) or exc.__class__.__name__
    return f'{exc.__class__.__name__}: {text}'


class SerialLineReader:
    """Read lines from a serial device in a thread of its own, reconnecting with backoff.

    Parameters
    ----------
    open_port : callable
        ``open_port()`` returns an object with ``read(n) -> bytes`` (returning b'' on a
        read timeout), ``close()`` and optionally ``in_waiting``; it raises when the device
        is absent.  See ``serial_opener``.
    on_line : callable
        ``on_line(item, stamp)`` for each framed item (a line, or what ``splitter``
        returns) with the ``clock()`` value when its last byte was read.  Called in the
        reader thread: it must not block (append to a deque, trigger a guard condition).
    on_state : callable, optional
        ``on_state(state, detail)`` on each change of state (ABSENT, OPEN, LOST, CLOSED).
    splitter : object, optional
        ``feed(bytes) -> list`` and ``reset()``; default ``LineSplitter()``.
    backoff_s : float
        First wait before reopening; doubled after each failure up to ``max_backoff_s``.
    max_backoff_s : float
        Longest wait between attempts (bounds the time to attach after the device returns).
    clock : callable
        Time source for the stamps (default ``time.monotonic``).
    read_size : int
        Most bytes taken in one read after the first byte of a burst.
    """

    def __init__(self, open_port, on_line, on_state=None, splitter=None, backoff_s=0.1,
                 max_backoff_s=1.0, clock=time.monotonic, read_size=4096, name='serial-lines'):
        self._open_port = open_port
        self._on_line = on_line
        self._on_state = on_state
        self.splitter = splitter if splitter is not None else LineSplitter()
        self.backoff_s = float(backoff_s)
        self.max_backoff_s = float(max_backoff_s)
        self._clock = clock
        self._read_size = int(read_size)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._port = None
        self.state = None
        self.detail = ''
        self.opens = 0            # successful opens (reconnects = opens - 1)
        self.losses = 0           # times an open device was lost
        self.bytes_read = 0
        self.callback_errors = 0

    # -- lifecycle
    def start(self):
        """Start the reader thread (returns at once; the device may be absent)."""
        self._thread.start()
        return self

    def stop(self, timeout_s=2.0):
        """Stop the thread and close the port; returns True when the thread has ended."""
        self._stop.set()
        port = self._port
        if port is not None:
            # Closing from here makes a read that is waiting return or raise at once.
            try:
                port.close()
            except Exception:  # noqa: BLE001 - closing a dead port may fail any way
                pass
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        return not self._thread.is_alive()

    @property
    def running(self):
        return self._thread.is_alive()

    # -- internals
    def _set_state(self, state, detail=''):
        if state == self.state and detail == self.detail:
            return
        self.state, self.detail = state, detail
        if self._on_state is not None:
            try:
                self._on_state(state, detail)
            except Exception:  # noqa: BLE001 - the owner's bug must not end the reader
                self.callback_errors += 1

    def _run(self):
        backoff = self.backoff_s
        while not self._stop.is_set():
            try:
                port = self._open_port()
            except Exception as exc:  # noqa: BLE001 - absent device: any error type
                self._set_state(ABSENT, _describe(exc))
                self._stop.wait(backoff)
                backoff = min(backoff * 2.0, self.max_backoff_s)
                continue
            self._port = port
            self.opens += 1
            self.splitter.reset()
            self._set_state(OPEN, '')
            try:
                self._read_until_lost(port)
            except Exception as exc:  # noqa: BLE001 - SerialException, OSError (EIO), ...
                if not self._stop.is_set():
                    self.losses += 1
                    self._set_state(LOST, _describe(exc))
            finally:
                self._port = None
                try:
                    port.close()
                except Exception:  # noqa: BLE001
                    pass
                self.splitter.reset()
            # Reopen soon: a device that comes back should be attached within a second.
            backoff = self.backoff_s
            self._stop.wait(backoff)
        self._set_state(CLOSED, '')

    def _read_until_lost(self, port):
        while not self._stop.is_set():
            # One byte waits up to the read timeout; then take whatever has arrived, so
            # a sentence is handed over as soon as its line end is read.
            data = port.read(1)
            if not data:
                continue
            waiting = getattr(port, 'in_waiting', 0) or 0
            if waiting:
                data += port.read(min(int(waiting), self._read_size))
            stamp = self._clock()
            self.bytes_read += len(data)
            for item in self.splitter.feed(data):
                try:
                    self._on_line(item, stamp)
                except Exception:  # noqa: BLE001 - the owner's bug must not end the reader
                    self.callback_errors += 1
