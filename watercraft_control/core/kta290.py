"""KTA-290 style stepper controller: the ASCII protocol, a driver, and a reconnecting drive.

The protocol: lines ``@<axis> <MNEMONIC>[ <integer>]`` ended by CR LF, upper
case, axis 1 to 4.  The reply format is not public, so everything the driver assumes about
replies sits in one place, :class:`ProtocolConfig`, and is applied by :func:`parse_reply`
only.  The default assumption: each command is answered by one line; a line containing
``!`` means accepted (or completed); ``PSTT`` is answered by one line holding the four axes'
positions as integers, in axis order.

Three layers, each testable alone:

- pure formatting and parsing (:func:`format_command`, :func:`parse_reply`);
- :class:`KTA290`, a request/response driver over an injected pyserial-like port (anything
  with ``write``, ``read`` and ``reset_input_buffer``): timeout, retry, then
  :class:`DeviceError`; it never waits longer than ``reply_timeout_s * (retries + 1)``;
- :class:`SwitchDrive`, the thread that owns the port: opens it (with backoff), sets the
  ramp, defines the positions, moves the switches to the detents it is told, polls
  positions, and on any device failure reports it, closes the port and reconnects, putting
  the switches back at off first.

Position at start-up (documented precondition): the controller counts steps from where it is
told it stands.  At the first connection both switches must be at **off**; the drive then
defines each axis's position as the off target (``POSN``).  After a power cycle of the
controller (which forgets its count; ``reestablish``) the drive defines each axis at the last
position it knew (the switches are spring-loaded and stay in their detent when unpowered).
After a lost link the powered controller kept its count: the drive reads it (``PSTT``)
instead, since a move cut short by the set-up's STOP ends where the count says, not at its
target.  Either way it then moves both to off.  A switch turned by hand in between needs the
boat's switches set to off and the node restarted.
"""

from dataclasses import dataclass
import re
import threading
import time

from watercraft_control.core.calibration import SIDES
from watercraft_control.core.detents import OFF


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


def open_serial(port_name, baud=57600, read_timeout_s=0.01):
    """Open a pyserial port (8N1) with the short read timeout :class:`KTA290` expects."""
    import serial

    return serial.serial_for_url(port_name, baudrate=baud, bytesize=8, parity='N', stopbits=1,
                                 timeout=read_timeout_s, write_timeout=0.5)


class SwitchDrive:
    """The thread that owns the stepper controller and keeps both switches where told.

    Parameters
    ----------
    open_port : callable
        ``open_port() -> port`` (pyserial-like, see :class:`KTA290`); raises on failure.
    calibration : watercraft_control.core.calibration.Calibration
    protocol : ProtocolConfig
    poll_interval_s : float
        Period of the ``PSTT`` position poll, which doubles as the liveness check.
    reconnect_min_s, reconnect_max_s : float
        Backoff between attempts to open the port again.
    on_state : callable, optional
        ``on_state(state: str, message: str)``; states 'connecting', 'ready', 'failed'.
    on_positions : callable, optional
        ``on_positions({'port': steps, 'starboard': steps})`` after each poll.
    clock, on_wire : see :class:`KTA290`.

    Notes
    -----
    ``command(port_detent, starboard_detent)`` and ``stop_now()`` return at once; the thread
    wakes on them.  ``stop_now()`` (a kill) sends ``STOP`` then ``AMOV`` to the off targets
    ahead of anything else; a command being answered at that moment finishes first (a few
    milliseconds), and retries of a silent device are cut short.
    """

    def __init__(self, open_port, calibration, protocol=DEFAULT_PROTOCOL, poll_interval_s=0.2,
                 reconnect_min_s=0.2, reconnect_max_s=2.0, on_state=None, on_positions=None,
                 clock=time.monotonic, on_wire=None):
        self.open_port = open_port
        self.calibration = calibration
        self.protocol = protocol
        self.poll_interval_s = poll_interval_s
        self.reconnect_min_s = reconnect_min_s
        self.reconnect_max_s = reconnect_max_s
        self.on_state = on_state or (lambda state, message: None)
        self.on_positions = on_positions or (lambda positions: None)
        self.clock = clock
        self.on_wire = on_wire
        self._cond = threading.Condition()
        self._running = False
        self._thread = None
        self._desired = {side: OFF for side in SIDES}
        self._sent = {side: None for side in SIDES}
        self._stop_pending = False
        self._setup_pending = True
        # POSN is needed only where the controller's count is not to be trusted: at the
        # first connection (the documented precondition: both switches at off) and after a
        # power cycle (reestablish).  After a lost link the powered controller kept its
        # count, and a move cut short by the STOP of the set-up ended where PSTT says.
        self._define_pending = True
        self._port = None
        self._driver = None
        self._next_poll_s = 0.0
        self._failures = 0
        self.state = 'connecting'
        self.message = 'not connected yet'
        self.known_positions = {side: calibration.switch(side).target(OFF) for side in SIDES}
        self.positions = {}
        self.connects = 0
        self.failures = 0

    # --- called from other threads -------------------------------------------------------
    def start(self):
        with self._cond:
            if self._running:
                return
            self._running = True
        self._thread = threading.Thread(target=self._run, name='switch_drive', daemon=True)
        self._thread.start()

    def close(self, timeout_s=2.0):
        """Put the switches at off (if connected), stop the thread and close the port."""
        with self._cond:
            self._running = False
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._safe_close()

    def command(self, port_detent, starboard_detent):
        """Ask for these detents (the thread moves when they differ from what it sent)."""
        with self._cond:
            self._desired = {'port': int(port_detent), 'starboard': int(starboard_detent)}
            self._cond.notify_all()

    def stop_now(self):
        """Kill: STOP and both switches to off before anything else."""
        with self._cond:
            self._desired = {side: OFF for side in SIDES}
            self._stop_pending = True
            self._cond.notify_all()

    def reestablish(self):
        """Positions lost (controller power-cycled): define them again, then go to off."""
        with self._cond:
            self._desired = {side: OFF for side in SIDES}
            self._setup_pending = True
            self._define_pending = True
            self._cond.notify_all()

    @property
    def ready(self):
        return self.state == 'ready'

    def make_driver(self, port, clock=None):
        """The :class:`KTA290` this drive uses on ``port`` (tests run :meth:`cycle` on it)."""
        return KTA290(port, self.protocol, clock or self.clock, self.on_wire,
                      abort=lambda: self._stop_pending or not self._running)

    # --- the thread ----------------------------------------------------------------------
    def _set_state(self, state, message):
        self.state, self.message = state, message
        self.on_state(state, message)

    def _safe_close(self):
        port, self._port, self._driver = self._port, None, None
        if port is not None:
            try:
                port.close()
            except Exception:  # noqa: BLE001 - closing a dead port may fail; nothing to do
                pass

    def _setup(self, driver):
        # STOP first: POSN is only accepted while idle.
        driver.stop()
        for side in SIDES:
            driver.set_ramp(self.calibration.switch(side).axis, self.calibration.ramp)
        with self._cond:
            define = self._define_pending
        if define:
            for side in SIDES:
                driver.define_position(self.calibration.switch(side).axis,
                                       self.known_positions[side])
        else:
            counts = driver.read_positions()
            for side in SIDES:
                self.known_positions[side] = counts[self.calibration.switch(side).axis - 1]
        with self._cond:
            self._define_pending = False
            self._setup_pending = False
            self._desired = {side: OFF for side in SIDES}
            self._stop_pending = False
        for side in SIDES:
            self._move(driver, side, OFF)

    def _move(self, driver, side, detent):
        switch = self.calibration.switch(side)
        target = switch.target(detent)
        driver.move_to(switch.axis, target)
        self._sent[side] = detent
        self.known_positions[side] = target

    def _poll(self, driver):
        positions = driver.read_positions()
        self.positions = {side: positions[self.calibration.switch(side).axis - 1]
                          for side in SIDES}
        self.on_positions(dict(self.positions))

    def cycle(self, driver):
        """One pass of the work loop on a connected driver (tests call it directly)."""
        with self._cond:
            stop_pending, self._stop_pending = self._stop_pending, False
            setup_pending = self._setup_pending
            desired = dict(self._desired)
        if setup_pending:
            self._setup(driver)
            self._set_state('ready', 'connected; positions defined; switches at off')
            return
        if stop_pending:
            driver.stop()
            for side in SIDES:
                self._move(driver, side, OFF)
        for side in SIDES:
            if desired[side] != self._sent[side]:
                self._move(driver, side, desired[side])
        now = self.clock()
        if now >= self._next_poll_s:
            self._next_poll_s = now + self.poll_interval_s
            self._poll(driver)

    def _work_pending(self):
        return (not self._running or self._stop_pending or self._setup_pending
                or self._desired != self._sent)

    def _run(self):
        backoff = self.reconnect_min_s
        while True:
            with self._cond:
                if not self._running:
                    break
            if self._driver is None:
                try:
                    self._port = self.open_port()
                except Exception as exc:  # noqa: BLE001 - any failure to open is retried
                    self._set_state('failed', f'cannot open port: {exc}')
                    with self._cond:
                        self._cond.wait_for(lambda: not self._running, backoff)
                    backoff = min(backoff * 2.0, self.reconnect_max_s)
                    continue
                self._driver = self.make_driver(self._port)
                with self._cond:
                    self._setup_pending = True
                self.connects += 1
            try:
                self.cycle(self._driver)
                backoff = self.reconnect_min_s
            except DeviceError as exc:
                self.failures += 1
                self._safe_close()
                with self._cond:
                    self._setup_pending = True
                    self._sent = {side: None for side in SIDES}
                self._set_state('failed', f'stepper controller lost: {exc}')
                continue
            with self._cond:
                timeout = max(0.0, self._next_poll_s - self.clock())
                self._cond.wait_for(self._work_pending, timeout)
        # leaving: switches to off if the controller still answers
        if self._driver is not None:
            try:
                self._driver.stop()
                for side in SIDES:
                    self._move(self._driver, side, OFF)
            except DeviceError:
                pass
        self._safe_close()
