"""The thread that owns the stepper controller and keeps both switches where it is told.

:class:`SwitchDrive` opens the port (with backoff), sets the ramp, defines the positions,
moves the switches to the detents it is told, polls positions, and on any device failure
reports it, closes the port and reconnects, putting the switches back at off first.  The
protocol itself is :mod:`watercraft_control.core.kta290`.

Level-triggered: the drive keeps the latest target it was given and converges to it
whatever happened in between (a set-up after a reconnection moves to off first and then on
to that target, never overwriting it).  Its caller hands it its current target on every
update; a command stamped with an older ``epoch`` (the drive's connection count at the
caller's last 'ready') means off, so a target decided before a failure was noticed never
restarts the motors after the reconnection.

Position at start-up (documented precondition): the controller counts steps from where it is
told it stands.  At the first connection both switches must be at **off**; the drive then
defines each axis's position as the off target (``POSN``).  After a power cycle of the
controller together with the shore relay (``reestablish``) the drive defines each axis at
the last position it knew (the switches are spring-loaded and stay in their detent when
unpowered).  The relay's opening comes first (``power_cut``): a reset count the drive meets
before the closing reaches it (the controller can answer first) is the cut's, and the
closing sets up as usual.  After a lost link the powered controller kept its count: the
drive reads it (``PSTT``), since a move cut short by the set-up's STOP ends where the count
says.

A count that cannot be where the drive left it (a power cycle of the controller alone
resets it to 0; a jump between two polls) is never driven from: the drive stops the axes,
reports state ``'untrusted'`` and waits for :meth:`SwitchDrive.switches_at_off`, called once
someone has made sure that both switches are at off (README, "Stepper controller reset"); a
lost link meanwhile does not set up again (a count read then has nothing to be checked
against), and a relay cycle does not clear it.

Counts on the wire: every step value the drive writes (``POSN``, ``AMOV``) is the calibrated
value plus ``count_offset_steps`` (10000 by default), and every count it reads (``PSTT``)
has it taken off again before anything else sees it (:func:`to_wire`, :func:`from_wire`);
everything else (calibration, :attr:`SwitchDrive.known_positions`,
:attr:`SwitchDrive.positions`, ``on_positions``) is in calibrated steps.  Why: a reset
controller counts from 0, and the calibrated positions straddle 0 (off at about -15 steps,
ahead 5 at about +150), so without the offset a reset during a move through 0 (off to 3)
left a count inside the span the axis could have moved over and passed for trusted.  With
it, a reset reads as minus the offset in calibrated steps, far outside anything the
switches can reach, at any moment.  The offset must clear the calibration's reach by more
than a turn, and the counts must fit a signed 16-bit register (the controller's width is
not public): :func:`check_count_offset`.  0 is refused: a reset's count would then lie among
the positions again.
"""

import threading
import time

from watercraft_control.core.calibration import SIDES
from watercraft_control.core.detents import OFF
from watercraft_control.core.kta290 import DEFAULT_PROTOCOL
from watercraft_control.core.kta290 import DeviceError
from watercraft_control.core.kta290 import KTA290

# 25 turns of a 400-step switch: far from 0 and from any calibrated position, and within a
# signed 16-bit count.
DEFAULT_COUNT_OFFSET_STEPS = 10000
# The controller's register width is not public: assume the narrowest plausible, signed 16 bit.
COUNT_LIMIT_STEPS = 2 ** 15 - 1


def to_wire(steps, offset):
    """The count the controller is given (``POSN``, ``AMOV``) for calibrated ``steps``."""
    return int(steps) + offset


def off_counts_on_wire(calibration, offset=DEFAULT_COUNT_OFFSET_STEPS):
    """Per axis, the count of the ``AMOV`` to off on the wire (what rigs and benches that
    watch the wire for a stop look for)."""
    return {calibration.switch(side).axis: to_wire(calibration.switch(side).target(OFF), offset)
            for side in SIDES}


def from_wire(count, offset):
    """Calibrated steps of a count the controller reports (``PSTT``)."""
    return int(count) - offset


def calibration_reach(calibration):
    """The largest distance (steps) from 0 of any engagement range of either switch."""
    return max(abs(step) for side in SIDES
               for ranges in calibration.switch(side).detents.values()
               for step in ranges.extent())


def check_count_offset(offset, calibration, tolerance_steps=0):
    """Return ``offset`` if a reset's count 0 lies clear of every reachable count, else raise.

    Clear: more than a turn (``steps_per_rev``) plus ``tolerance_steps`` beyond the
    calibration's reach, either sign; and the offset counts must fit a signed 16-bit count.

    Raises
    ------
    ValueError
        Not an integer, too small (0 included: the reset count would lie among the
        positions), or too large for the count register.
    """
    if isinstance(offset, bool) or not isinstance(offset, int):
        raise ValueError(f'count_offset_steps must be an integer, got {offset!r}')
    reach = calibration_reach(calibration)
    least = reach + calibration.steps_per_rev + tolerance_steps
    if abs(offset) < least:
        raise ValueError(
            f'count_offset_steps {offset} is too small: at least {least} steps either sign '
            f'(the calibration reaches {reach} steps from 0), else the count 0 of a '
            'reset controller can pass for a position the switches can reach')
    if abs(offset) + reach > COUNT_LIMIT_STEPS:
        raise ValueError(
            f'count_offset_steps {offset} is too large: offset counts reach '
            f'{abs(offset) + reach} steps, beyond a signed 16-bit count ({COUNT_LIMIT_STEPS})')
    return offset


class UntrustedCount(Exception):
    """The controller's step count is not where the drive left it (a reset, a jump)."""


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
        ``on_state(state: str, message: str)``; states 'connecting', 'ready', 'failed',
        'untrusted'.  Called from the drive's thread; :attr:`epoch` is already that of a
        new 'ready'.
    on_positions : callable, optional
        ``on_positions({'port': steps, 'starboard': steps})`` after each poll.
    count_tolerance_steps : int
        How far (steps) a polled count may lie outside the range the axis can have moved in
        since the last poll before it counts as untrusted.
    count_offset_steps : int
        Added to every step value on the wire and taken off every count read (module
        docstring): a reset controller's count 0 then lies far from any reachable count.
        Checked by :func:`check_count_offset` (``ValueError``).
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
                 clock=time.monotonic, on_wire=None, count_tolerance_steps=2,
                 count_offset_steps=DEFAULT_COUNT_OFFSET_STEPS):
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
        self.count_tolerance_steps = int(count_tolerance_steps)
        self.count_offset_steps = check_count_offset(count_offset_steps, calibration,
                                                     self.count_tolerance_steps)
        self._cond = threading.Condition()
        self._running = False
        self._thread = None
        self._desired = {side: OFF for side in SIDES}
        self._sent = {side: None for side in SIDES}
        self._stop_pending = False
        self._setup_pending = True
        # POSN is needed only where the controller's count is not to be trusted: at the
        # first connection (the documented precondition: both switches at off), after a
        # power cycle with the relay (reestablish) and after switches_at_off.  After a lost
        # link the powered controller kept its count, and a move cut short by the STOP of
        # the set-up ended where PSTT says.
        self._define_pending = True
        # Counts the requests to define the positions: a set-up whose request was followed
        # by another while it ran (a second relay cycle) defines them again before moving.
        self._define_requests = 0
        self._untrusted = False
        self._untrusted_message = ''
        # The relay is open (power_cut .. reestablish): the controller's power is cut, and a
        # reset count seen meanwhile is the cut's, not a fault's.  ``_cut_while_trusted``:
        # the count was trusted when the cut began (a distrust from before it still needs
        # switches_at_off).
        self._power_cut = False
        self._cut_while_trusted = False
        self._port = None
        self._driver = None
        self._next_poll_s = 0.0
        self.state = 'connecting'
        self.message = 'not connected yet'
        self.known_positions = {side: calibration.switch(side).target(OFF) for side in SIDES}
        # Where each axis's count can be: the span from the last polled count to every target
        # sent since (None: not defined yet).
        self._bounds = {side: None for side in SIDES}
        self.positions = {}
        self.connects = 0
        self.failures = 0
        self.epoch = 0
        self.stale_commands = 0

    # --- called from other threads -------------------------------------------------------
    def start(self):
        with self._cond:
            if self._running:
                return
            self._running = True
        self._thread = threading.Thread(target=self._run, name='switch_drive', daemon=True)
        self._thread.start()

    def close(self, timeout_s=2.0):
        """Put the switches at off (if connected and trusted), stop the thread, close the port."""
        with self._cond:
            self._running = False
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._safe_close()

    def command(self, port_detent, starboard_detent, epoch=None):
        """Ask for these detents; the latest request wins, whatever the drive is doing.

        ``epoch`` (optional) is the :attr:`epoch` of the last 'ready' the caller has seen: a
        command from an older one asks for off (it was decided before a reconnection).
        """
        with self._cond:
            if epoch is not None and epoch != self.epoch:
                self.stale_commands += 1
                self._desired = {side: OFF for side in SIDES}
            else:
                self._desired = {'port': int(port_detent), 'starboard': int(starboard_detent)}
            self._cond.notify_all()

    def stop_now(self):
        """Kill: STOP and both switches to off before anything else."""
        with self._cond:
            self._desired = {side: OFF for side in SIDES}
            self._stop_pending = True
            self._cond.notify_all()

    def power_cut(self):
        """The shore relay opened: the controller loses its power (and its count) until
        :meth:`reestablish`.

        The controller can be back, answering with a reset count, before the relay's closing
        reaches :meth:`reestablish`; that count is then the cut's, and the reestablish that
        follows defines the positions as after any relay cycle instead of leaving the drive
        'untrusted'.
        """
        with self._cond:
            if not self._power_cut:
                self._power_cut = True
                self._cut_while_trusted = not self._untrusted

    def reestablish(self):
        """Positions lost (controller power-cycled with the relay): define them again, then
        go to off.

        A count distrusted before the relay opened stays distrusted (it needs
        :meth:`switches_at_off`); one distrusted while it was open is cleared.
        """
        with self._cond:
            explained = self._power_cut and self._cut_while_trusted
            self._power_cut = False
            if self._untrusted and not explained:
                return
            self._untrusted = False
            self._desired = {side: OFF for side in SIDES}
            self._setup_pending = True
            self._define_pending = True
            self._define_requests += 1
            self._cond.notify_all()

    def switches_at_off(self):
        """Both switches are at off (checked by someone): define the counts there, go on.

        The documented way out of the 'untrusted' state (and usable any time the boat is
        stopped and the switches are known to be at off).
        """
        with self._cond:
            self.known_positions = {side: self.calibration.switch(side).target(OFF)
                                    for side in SIDES}
            self._desired = {side: OFF for side in SIDES}
            self._untrusted = False
            self._power_cut = False
            self._setup_pending = True
            self._define_pending = True
            self._define_requests += 1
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

    def _check_counts(self, counts, what):
        """Raise UntrustedCount unless each count lies where its axis can have moved."""
        tolerance = self.count_tolerance_steps
        for side in SIDES:
            bounds = self._bounds[side]
            count = counts[side]
            if bounds is not None and not bounds[0] - tolerance <= count <= bounds[1] + tolerance:
                raw = to_wire(count, self.count_offset_steps)
                raise UntrustedCount(
                    f'{side} count {count} (controller count {raw}) {what}, where the drive '
                    f'left it at {bounds[0]}..{bounds[1]}: the controller was reset (power '
                    'cycle without the relay?) or slipped; stopped, not driving from it')

    def _counts(self, driver):
        counts = driver.read_positions()
        return {side: from_wire(counts[self.calibration.switch(side).axis - 1],
                                self.count_offset_steps) for side in SIDES}

    def _setup(self, driver):
        """Stop, set the ramps, define or read the positions, then move both to off.

        Returns False, before any move, when a reestablish or switches_at_off came while it
        ran: the counts it defined or read may be gone with a second power cycle, and the
        set-up runs again (defining them) before anything moves.
        """
        # STOP first: POSN is only accepted while idle.
        driver.stop()
        for side in SIDES:
            driver.set_ramp(self.calibration.switch(side).axis, self.calibration.ramp)
        with self._cond:
            define = self._define_pending
            requests = self._define_requests
        if define:
            for side in SIDES:
                driver.define_position(self.calibration.switch(side).axis,
                                       to_wire(self.known_positions[side],
                                               self.count_offset_steps))
                self._bounds[side] = (self.known_positions[side],) * 2
        else:
            # Read twice: a reply the controller worked out before the link went (sent late,
            # or held by an adapter) can answer the first read; the second is answered after
            # the input was flushed, by the controller as it is now.  Both must be trusted.
            for _ in range(2):
                counts = self._counts(driver)
                self._check_counts(counts, 'after the reconnection')
            for side in SIDES:
                self.known_positions[side] = counts[side]
                self._bounds[side] = (counts[side],) * 2
        with self._cond:
            if self._define_requests != requests:
                # asked again meanwhile: set up again, defining, before any move
                self._define_pending = self._setup_pending = True
                return False
            if define:
                self._define_pending = False
            self._setup_pending = False
        for side in SIDES:
            self._move(driver, side, OFF)
        return True

    def _move(self, driver, side, detent):
        switch = self.calibration.switch(side)
        target = switch.target(detent)
        # widened before the line goes out: a reply lost after the controller took the move
        # must not make the count it then reports look untrustworthy
        low, high = self._bounds[side] or (target, target)
        self._bounds[side] = (min(low, target), max(high, target))
        driver.move_to(switch.axis, to_wire(target, self.count_offset_steps))
        self._sent[side] = detent
        self.known_positions[side] = target

    def _poll(self, driver):
        counts = self._counts(driver)
        self._check_counts(counts, 'polled')
        for side in SIDES:
            target = self.known_positions[side]
            self._bounds[side] = (min(counts[side], target), max(counts[side], target))
        self.positions = counts
        self.on_positions(dict(counts))

    def cycle(self, driver):
        """One pass of the work loop on a connected driver (tests call it directly)."""
        with self._cond:
            stop_pending, self._stop_pending = self._stop_pending, False
            setup_pending = self._setup_pending
        if setup_pending:
            if not self._setup(driver):
                return
            with self._cond:
                self.epoch += 1
            self._set_state('ready', 'connected; positions defined; switches at off')
            return
        if stop_pending:
            driver.stop()
            for side in SIDES:
                self._move(driver, side, OFF)
        with self._cond:
            desired = dict(self._desired)     # read late: the newest target wins
        for side in SIDES:
            if desired[side] != self._sent[side]:
                self._move(driver, side, desired[side])
        now = self.clock()
        if now >= self._next_poll_s:
            self._next_poll_s = now + self.poll_interval_s
            self._poll(driver)

    def _work_pending(self):
        if not self._running or self._setup_pending:
            return True
        if self._untrusted:
            return self._stop_pending
        return self._stop_pending or self._desired != self._sent

    def _untrusted_cycle(self, driver):
        # Only STOP reaches the wire: no move from a count that cannot be trusted.
        with self._cond:
            stop_pending, self._stop_pending = self._stop_pending, False
        if stop_pending:
            driver.stop()

    def _lose(self, message):
        self.failures += 1
        self._safe_close()
        with self._cond:
            # no set-up from a distrusted count: it waits for switches_at_off (or the relay)
            self._setup_pending = not self._untrusted
            self._sent = {side: None for side in SIDES}
            # the drive's own stop: a target from before the failure is not resumed
            self._desired = {side: OFF for side in SIDES}
        self._set_state('failed', message)

    def _distrust(self, driver, message):
        with self._cond:
            if self._define_pending:
                # a reestablish or switches_at_off came while the count was read: it
                # explains the count; set up again, defining the positions
                self._setup_pending = True
                return
            self._untrusted = True
            if self._power_cut and self._cut_while_trusted:
                message = ('controller count reset while the shore relay is open: positions '
                           'defined again when it closes')
            self._untrusted_message = message
            self._setup_pending = False
            self._desired = {side: OFF for side in SIDES}
        self._bounds = {side: None for side in SIDES}
        try:
            driver.stop()
        except DeviceError:
            pass
        self._set_state('untrusted', message)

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
                    untrusted = self._untrusted
                    if not untrusted:
                        self._setup_pending = True
                self.connects += 1
                if untrusted:
                    self._set_state('untrusted', self._untrusted_message)
            try:
                with self._cond:
                    untrusted = self._untrusted and not self._setup_pending
                if untrusted:
                    self._untrusted_cycle(self._driver)
                else:
                    self.cycle(self._driver)
                backoff = self.reconnect_min_s
            except UntrustedCount as exc:
                self._distrust(self._driver, str(exc))
            except DeviceError as exc:
                self._lose(f'stepper controller lost: {exc}')
                continue
            with self._cond:
                if self._untrusted and not self._setup_pending:
                    timeout = None
                else:
                    timeout = max(0.0, self._next_poll_s - self.clock())
                self._cond.wait_for(self._work_pending, timeout)
        # leaving: switches to off if the controller still answers and its count is trusted
        if self._driver is not None and not self._untrusted:
            try:
                self._driver.stop()
                for side in SIDES:
                    self._move(self._driver, side, OFF)
            except DeviceError:
                pass
        self._safe_close()
