"""Sensing the shore relay: a serial port's modem-status pin, or the ``safety/relay_input`` topic.

No rclpy here.  The relay in both power circuits is held closed from shore (thesis
appendix A).  An auxiliary contact of the relay loops one of the port's output lines (DTR or
RTS, asserted by ``open_relay_port``) back into an input pin (CTS, DSR or CD): the pin reads
asserted while the relay is closed.  A broken wire, an unplugged adapter or a port that
cannot be opened reads as an open relay, so every failure of the sensing kills the boat.

``RelayMonitor`` polls the pin in a thread of its own (never on the ROS executor) and calls
back on every change; ``RelayTopicInput`` holds the state given on the topic by other
hardware (or ``watercraft sim shore``), with an optional staleness timeout.
"""

import math
import threading
import time

PINS = ('cts', 'dsr', 'cd')

# Errors a lost or absent serial port raises (pyserial's SerialException is an OSError
# subclass on current pyserial; listed for clarity and older versions).
try:
    from serial import SerialException as _SerialException
except ImportError:  # pragma: no cover - pyserial is a dependency
    _SerialException = OSError
PORT_ERRORS = (OSError, ValueError, _SerialException)


def check_pin(pin):
    """Return ``pin`` normalised (lower case) or raise ValueError when it is not a status pin.

    Parameters
    ----------
    pin : str
        ``'cts'``, ``'dsr'`` or ``'cd'`` (carrier detect; ``'dcd'`` is accepted too).

    Raises
    ------
    ValueError
        For any other name.
    """
    name = str(pin).strip().lower()
    if name == 'dcd':
        name = 'cd'
    if name not in PINS:
        raise ValueError(f'relay_pin must be one of {", ".join(PINS)}, got {pin!r}')
    return name


def read_relay(port, pin, invert=False):
    """Read the relay state from ``port``'s modem-status ``pin``.

    Parameters
    ----------
    port : object
        A pyserial port, or anything with boolean ``cts``, ``dsr``, ``cd`` attributes.
    pin : str
        One of ``PINS``.
    invert : bool
        True for sense hardware that asserts the pin while the relay is open.

    Returns
    -------
    bool
        True when the relay is closed (power on).

    Raises
    ------
    OSError, ValueError, serial.SerialException
        When the port is lost (the caller treats that as an open relay).
    """
    asserted = bool(getattr(port, check_pin(pin)))
    return asserted != bool(invert)


def open_relay_port(name, baud=9600):
    """Open serial port ``name`` for relay sensing and assert DTR and RTS (the loop's supply).

    Parameters
    ----------
    name : str
        Device (``/dev/ttyUSB0``) or a pyserial URL (``loop://`` in tests).
    baud : int
        Irrelevant to the status pins; any rate the adapter accepts.

    Returns
    -------
    serial.Serial
    """
    import serial

    port = serial.serial_for_url(name, baudrate=baud, timeout=0, do_not_open=True)
    port.dtr = True
    port.rts = True
    port.open()
    # Some drivers only apply the lines after open.
    port.dtr = True
    port.rts = True
    return port


class RelayMonitor:
    """Polls a serial modem-status pin for the shore relay state, in a thread of its own.

    Parameters
    ----------
    open_port : callable
        ``open_port() -> port`` (``lambda: open_relay_port('/dev/ttyUSB1')``, or a fake with
        ``.cts/.dsr/.cd`` in tests).  Raising OSError, ValueError or SerialException means the
        port is absent.
    pin : str
        ``'cts'``, ``'dsr'`` or ``'cd'``.
    on_change : callable, optional
        ``on_change(closed: bool, reason: str)``, called from the polling thread on the first
        reading and on every change.
    poll_period_s : float
        Pin polling period (s); the kill latency from a relay opening is at most this plus
        the reaction of the caller.
    reopen_period_s : float
        Wait (s) between attempts to reopen a lost port.
    invert : bool
        True when the pin is asserted while the relay is open.
    clock : callable
        Monotonic time source (s), injected for tests.

    Notes
    -----
    A lost port (an exception on open or on reading the pin) reads as an open relay: the
    sense wire is part of the safety loop.
    """

    def __init__(self, open_port, pin='cts', on_change=None, poll_period_s=0.01,
                 reopen_period_s=1.0, invert=False, clock=time.monotonic):
        self._open_port = open_port
        self.pin = check_pin(pin)
        self.on_change = on_change
        self.poll_period_s = float(poll_period_s)
        self.reopen_period_s = float(reopen_period_s)
        self.invert = bool(invert)
        self._clock = clock
        self._port = None
        self._last_open_attempt_s = None
        self.closed = None            # None until the first poll
        self.reason = 'not polled yet'
        self.last_error = None
        self.errors = 0
        self.reopens = 0
        self._stop = threading.Event()
        self._thread = None
        self._lock = threading.Lock()

    @property
    def port_open(self):
        return self._port is not None

    def poll(self):
        """Do one polling step (open the port if due, read the pin); returns ``closed``."""
        with self._lock:
            if self._port is None:
                now = self._clock()
                due = (self._last_open_attempt_s is None
                       or now - self._last_open_attempt_s >= self.reopen_period_s)
                if due:
                    self._last_open_attempt_s = now
                    try:
                        self._port = self._open_port()
                        self.reopens += 1
                    except PORT_ERRORS as exc:
                        self._fail(f'relay port cannot be opened: {exc}')
            if self._port is not None:
                try:
                    closed = read_relay(self._port, self.pin, self.invert)
                except PORT_ERRORS as exc:
                    self._drop_port()
                    self._fail(f'relay port lost: {exc}')
                else:
                    asserted = closed != self.invert
                    self._set(closed, f'{self.pin} {"asserted" if asserted else "not asserted"}')
            elif self.closed is None:
                self._set(False, self.reason)
            return self.closed

    def _fail(self, reason):
        self.errors += 1
        self.last_error = reason
        self._set(False, reason)

    def _drop_port(self):
        port, self._port = self._port, None
        try:
            port.close()
        except Exception:  # noqa: BLE001 - a lost port may fail to close; it is gone anyway
            pass

    def _set(self, closed, reason):
        changed = closed != self.closed
        self.closed = closed
        self.reason = reason
        if changed and self.on_change is not None:
            self.on_change(closed, reason)

    def start(self):
        """Start the polling thread (daemon); returns self."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(
                target=self._run, name=f'relay-{self.pin}', daemon=True)
            self._thread.start()
        return self

    def _run(self):
        while not self._stop.is_set():
            try:
                self.poll()
            except Exception as exc:  # noqa: BLE001 - the poller must outlive a bad callback
                self.errors += 1
                self.last_error = f'relay poll failed: {exc}'
            self._stop.wait(self.poll_period_s)

    def stop(self, timeout_s=1.0):
        """Stop the thread and close the port."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        with self._lock:
            if self._port is not None:
                self._drop_port()


class RelayTopicInput:
    """The relay state as given on ``safety/relay_input`` (std_msgs/Bool, true = closed).

    Parameters
    ----------
    timeout_s : float
        A reading older than this (s) counts as an open relay; 0 (default) keeps the last
        reading forever (the topic is latched state, published on change).

    Notes
    -----
    Pure: the node passes the receipt time (a steady clock, s) to ``on_message`` and to
    ``state``.
    """

    def __init__(self, timeout_s=0.0):
        timeout_s = float(timeout_s)
        if not math.isfinite(timeout_s) or timeout_s < 0.0:
            raise ValueError(f'relay_input_timeout_s must be >= 0, got {timeout_s!r}')
        self.timeout_s = timeout_s
        self.closed = None
        self.received_s = None
        self.messages = 0

    def on_message(self, now_s, closed):
        """A reading arrived at ``now_s``; returns the state now."""
        self.closed = bool(closed)
        self.received_s = float(now_s)
        self.messages += 1
        return self.state(now_s)

    def stale(self, now_s):
        """True when a timeout is set and the last reading is older than it."""
        return (self.timeout_s > 0.0 and self.received_s is not None
                and float(now_s) - self.received_s > self.timeout_s)

    def state(self, now_s):
        """True closed, False open (or stale), None when nothing was received yet."""
        if self.closed is None:
            return None
        if self.stale(now_s):
            return False
        return self.closed
