"""KTA-290 style stepper controller: the ASCII protocol and a request/response driver.

The protocol: lines ``@<axis> <MNEMONIC>[ <integer>]`` ended by CR LF, upper
case, axis 1 to 4.  The reply format is not public, so everything the driver assumes about
replies sits in one place, :class:`ProtocolConfig`, and is applied by :func:`parse_reply`
only.  The default assumption: each command is answered by one line; a line containing
``!`` means accepted (or completed); ``PSTT`` is answered by one line holding the four axes'
positions as integers, in axis order.

Two layers, each testable alone (the thread that owns the port is
:class:`watercraft_control.core.switch_drive.SwitchDrive`):

- pure formatting and parsing (:func:`format_command`, :func:`parse_reply`);
- :class:`KTA290`, a request/response driver over an injected pyserial-like port (anything
  with ``write``, ``read`` and ``reset_input_buffer``): timeout, retry, then
  :class:`DeviceError`; it never waits longer than ``reply_timeout_s * (retries + 1)``.
"""

from dataclasses import dataclass
import re
import time


class DeviceError(Exception):
    """The controller did not answer, answered nonsense, or the port failed."""


@dataclass(frozen=True)
class ProtocolConfig:
    """Everything assumed about the wire format, in one configurable place.

    ``ack_pattern``, ``error_pattern`` and ``position_pattern`` are regular expressions
    (searched in a reply line).  ``stop_axis`` is the axis address put on ``STOP`` (which
    stops every axis at once).
    """

    terminator: bytes = b'\r\n'
    encoding: str = 'ascii'
    ack_pattern: str = '!'
    error_pattern: str = r'\?|ERR'
    position_pattern: str = r'[-+]?\d+'
    axis_count: int = 4
    stop_axis: int = 1
    reply_timeout_s: float = 0.1
    retries: int = 2
    max_line_bytes: int = 128


DEFAULT_PROTOCOL = ProtocolConfig()
MNEMONICS = ('AMOV', 'RMOV', 'POSN', 'PSTT', 'STOP', 'ACCS', 'ACCI', 'ACCF')
NO_VALUE = ('PSTT', 'STOP')


@dataclass(frozen=True)
class Reply:
    """A parsed reply line: ``kind`` is 'ack', 'error' or 'unknown'."""

    kind: str
    text: str
    positions: tuple = None


def format_command(axis, mnemonic, value=None, protocol=DEFAULT_PROTOCOL):
    """The bytes of one command line.

    Parameters
    ----------
    axis : int
        Controller axis, 1 to ``protocol.axis_count``.
    mnemonic : str
        One of ``MNEMONICS``.
    value : int, optional
        The integer argument (steps or Hz); required except for ``PSTT`` and ``STOP``.

    Returns
    -------
    bytes
        e.g. ``b'@1 AMOV 120\\r\\n'``.

    Raises
    ------
    ValueError
        Unknown mnemonic, axis out of range, missing, superfluous or non-integer value.
    """
    mnemonic = str(mnemonic).upper()
    if mnemonic not in MNEMONICS:
        raise ValueError(f'unknown mnemonic {mnemonic!r}')
    if isinstance(axis, bool) or not isinstance(axis, int) or not (
            1 <= axis <= protocol.axis_count):
        raise ValueError(f'axis must be 1 to {protocol.axis_count}, got {axis!r}')
    if mnemonic in NO_VALUE:
        if value is not None:
            raise ValueError(f'{mnemonic} takes no value')
        text = f'@{axis} {mnemonic}'
    else:
        if value is None or isinstance(value, bool) or int(value) != value:
            raise ValueError(f'{mnemonic} needs an integer value, got {value!r}')
        text = f'@{axis} {mnemonic} {int(value)}'
    return text.encode(protocol.encoding) + protocol.terminator


def parse_reply(line, mnemonic=None, protocol=DEFAULT_PROTOCOL):
    """Classify one reply line (the one place that knows the reply format).

    Parameters
    ----------
    line : bytes or str
        One line, with or without its terminator.
    mnemonic : str, optional
        The command it answers; for ``PSTT`` the positions are extracted.

    Returns
    -------
    Reply
        ``kind`` 'error' if ``error_pattern`` matches, else 'ack' if ``ack_pattern`` matches
        (and, for PSTT, exactly ``axis_count`` integers are found), else 'unknown'.
    """
    if isinstance(line, bytes):
        text = line.decode(protocol.encoding, errors='replace')
    else:
        text = str(line)
    text = text.strip()
    if re.search(protocol.error_pattern, text):
        return Reply('error', text)
    if not re.search(protocol.ack_pattern, text):
        return Reply('unknown', text)
    if mnemonic == 'PSTT':
        numbers = re.findall(protocol.position_pattern, text)
        if len(numbers) != protocol.axis_count:
            return Reply('unknown', text)
        return Reply('ack', text, tuple(int(n) for n in numbers))
    return Reply('ack', text)


class KTA290:
    """Request/response driver over an injected, already open pyserial-like port.

    Parameters
    ----------
    port : object
        Has ``write(bytes)``, ``read(n)`` (returning b'' after its own short timeout) and,
        optionally, ``reset_input_buffer()``.  Its read timeout should be short (about
        10 ms); :class:`SwitchDrive` opens ports that way.
    protocol : ProtocolConfig
    clock : callable
        Monotonic seconds (injected for tests).
    on_wire : callable, optional
        ``on_wire(data: bytes, t: float)`` after every write (tracing, benchmarks).
    abort : callable, optional
        ``abort() -> bool``; when true, retries are abandoned early (a stop is waiting).
    """

    def __init__(self, port, protocol=DEFAULT_PROTOCOL, clock=time.monotonic, on_wire=None,
                 abort=None):
        self.port = port
        self.protocol = protocol
        self.clock = clock
        self.on_wire = on_wire
        self.abort = abort or (lambda: False)
        self._buffer = b''
        self.retries_used = 0
        self.garbage_lines = 0

    def _read_line(self, deadline):
        terminator = self.protocol.terminator
        while True:
            if terminator in self._buffer:
                line, self._buffer = self._buffer.split(terminator, 1)
                return line
            if len(self._buffer) > self.protocol.max_line_bytes:
                self._buffer = b''
                return b'\x00overlong'
            if self.clock() >= deadline:
                return None
            try:
                chunk = self.port.read(max(1, getattr(self.port, 'in_waiting', 0) or 1))
            except Exception as exc:  # noqa: BLE001 - pyserial raises several kinds
                raise DeviceError(f'read failed: {exc}') from exc
            if chunk:
                self._buffer += chunk

    def _write(self, data):
        try:
            self.port.write(data)
            flush = getattr(self.port, 'flush', None)
            if flush is not None:
                flush()
        except Exception as exc:  # noqa: BLE001
            raise DeviceError(f'write failed: {exc}') from exc
        if self.on_wire is not None:
            self.on_wire(data, self.clock())

    def command(self, axis, mnemonic, value=None, retries=None):
        """Send one command and return its :class:`Reply` (kind 'ack').

        Raises
        ------
        DeviceError
            After ``retries + 1`` attempts with no acceptable reply (timeout, garbage or an
            error reply), or when the port fails.
        """
        data = format_command(axis, mnemonic, value, self.protocol)
        retries = self.protocol.retries if retries is None else retries
        failure = 'no reply'
        for attempt in range(retries + 1):
            if attempt:
                self.retries_used += 1
                if self.abort():
                    break
            self._buffer = b''
            reset = getattr(self.port, 'reset_input_buffer', None)
            if reset is not None:
                try:
                    reset()
                except Exception as exc:  # noqa: BLE001
                    raise DeviceError(f'port failed: {exc}') from exc
            self._write(data)
            line = self._read_line(self.clock() + self.protocol.reply_timeout_s)
            if line is None:
                failure = 'no reply'
                continue
            reply = parse_reply(line, mnemonic.upper(), self.protocol)
            if reply.kind == 'ack':
                return reply
            self.garbage_lines += 1
            failure = f'{reply.kind} reply {reply.text[:40]!r}'
        text = data.decode(self.protocol.encoding).strip()
        raise DeviceError(f'{text}: {failure} after {retries + 1} attempt(s)')

    def set_ramp(self, axis, ramp):
        """ACCS, ACCI, ACCF for one axis from a calibration ``Ramp``."""
        self.command(axis, 'ACCS', ramp.accs)
        self.command(axis, 'ACCI', ramp.acci)
        self.command(axis, 'ACCF', ramp.accf)

    def define_position(self, axis, steps):
        """POSN: the axis is now at ``steps`` (only while idle)."""
        self.command(axis, 'POSN', steps)

    def move_to(self, axis, steps):
        """AMOV: absolute move to ``steps``."""
        self.command(axis, 'AMOV', steps)

    def read_positions(self):
        """PSTT: the positions of all axes (tuple, axis 1 first)."""
        return self.command(1, 'PSTT').positions

    def stop(self):
        """STOP: every axis stops at once."""
        self.command(self.protocol.stop_axis, 'STOP')


def open_serial(port_name, baud=57600, read_timeout_s=0.01, write_timeout_s=0.5):
    """Open a pyserial port (8N1) with the short read timeout :class:`KTA290` expects."""
    import serial

    return serial.serial_for_url(port_name, baudrate=baud, bytesize=8, parity='N', stopbits=1,
                                 timeout=read_timeout_s, write_timeout=write_timeout_s)
