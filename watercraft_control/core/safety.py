"""The kill latch of the boat: pure logic, time injected (no rclpy, no clock reads).

On the boat a 12 V relay in both power circuits (motors on 12 V, stepper controllers on 24 V)
is held closed from shore through the umbilical; opening it cuts the propellers' power
(thesis appendix A).  ``SafetyLatch`` is the software's model of that cut-off and of the
other kill sources:

- ``relay``: the shore relay is open (or its state is unknown, or its sense line is lost);
- ``heartbeat``: no shore heartbeat for longer than ``heartbeat_timeout_s``;
- ``trigger``: a software kill (the ``safety/trigger_kill`` service, or any program);
- ``thrust``: the thrust controller reports a failure (only when ``monitor_thrust``).

The latch starts killed and stays killed until ``rearm`` succeeds, which it does only when
every source is clear at that moment; a refusal says why.  Re-arming never starts motion by
itself: the thrust controller needs a command newer than the re-arm (thrust_logic.py).
"""

from dataclasses import dataclass
import math

RELAY = 'relay'
HEARTBEAT = 'heartbeat'
TRIGGER = 'trigger'
THRUST = 'thrust'
STARTUP = 'start-up'

SOURCES = (RELAY, HEARTBEAT, TRIGGER, THRUST)


@dataclass
class SafetyConfig:
    """Settings of the latch.

    Attributes
    ----------
    heartbeat_timeout_s : float
        A heartbeat older than this (s) is lost: kill.  Must be positive.
    relay_required : bool
        True (the boat): the relay must be known closed for a re-arm; an unknown relay state
        blocks it.  False (no relay sensing wired): only a reading that says open kills.
    monitor_thrust : bool
        Whether a failed thrust controller is a kill source (an unknown state then blocks a
        re-arm until the controller has reported healthy).
    rearm_holdoff_s : float
        A re-arm is refused until the kill is at least this old (s), so that every node has
        heard the kill (its state is republished) before it can be cleared: a kill and a
        re-arm in quick succession must not merge into 'armed' in a depth-1 latched topic.
    """

    heartbeat_timeout_s: float = 0.5
    relay_required: bool = True
    monitor_thrust: bool = False
    rearm_holdoff_s: float = 0.0

    def __post_init__(self):
        timeout = float(self.heartbeat_timeout_s)
        if not math.isfinite(timeout) or timeout <= 0.0:
            raise ValueError(f'heartbeat_timeout_s must be a positive number, got {timeout!r}')
        self.heartbeat_timeout_s = timeout
        holdoff = float(self.rearm_holdoff_s)
        if not math.isfinite(holdoff) or holdoff < 0.0:
            raise ValueError(f'rearm_holdoff_s must be >= 0, got {holdoff!r}')
        self.rearm_holdoff_s = holdoff


class SafetyLatch:
    """The latched kill state from the relay, the heartbeat, triggers and the thrust state.

    Parameters
    ----------
    config : SafetyConfig, optional
        Defaults: 0.5 s heartbeat timeout, relay required, thrust not monitored.

    Notes
    -----
    Every method takes ``now_s``, a monotonic time in seconds from the caller's clock (the
    node uses a steady clock so that a paused simulated clock cannot stop the watchdog).
    ``killed`` changes from False to True at the first ``on_*`` or ``update`` call that sees
    a source not clear, and from True to False only in a successful ``rearm``.
    ``causes`` lists what killed the boat since the last re-arm, in order of occurrence
    (``'start-up: ...'`` first after construction).
    """

    def __init__(self, config=None):
        self.config = config or SafetyConfig()
        self._killed = True
        self._causes = [f'{STARTUP}: killed until the first re-arm']
        self._killed_at_s = None
        self._last_heartbeat_s = None
        self._relay_closed = None         # None = never sensed
        self._thrust_failed = None        # None = never reported
        self._trigger_reason = None
        self._rearmed_at_s = None
        self.kill_count = 0

    # -- inputs --------------------------------------------------------------------------
    def on_heartbeat(self, now_s):
        """A heartbeat from shore arrived at ``now_s`` (s); returns ``killed``."""
        self._last_heartbeat_s = float(now_s)
        return self.update(now_s)

    def on_relay(self, now_s, closed):
        """The relay was sensed ``closed`` (True = power on) at ``now_s``; returns ``killed``."""
        self._relay_closed = bool(closed)
        return self.update(now_s)

    def on_trigger(self, now_s, reason='software trigger'):
        """A software kill at ``now_s`` with a human-readable ``reason``; returns ``killed``."""
        self._trigger_reason = str(reason) or 'software trigger'
        return self.update(now_s)

    def on_thrust_failed(self, now_s, failed):
        """The thrust controller reported ``failed`` (True = failed) at ``now_s``."""
        self._thrust_failed = bool(failed)
        return self.update(now_s)

    # -- evaluation ----------------------------------------------------------------------
    def heartbeat_age(self, now_s):
        """Seconds since the last heartbeat, or None when none has arrived."""
        if self._last_heartbeat_s is None:
            return None
        return float(now_s) - self._last_heartbeat_s

    def blockers(self, now_s):
        """The sources that are not clear at ``now_s``, as ``{source: reason}``.

        Parameters
        ----------
        now_s : float
            Current time (s), same clock as the inputs.

        Returns
        -------
        dict of str to str
            Empty when a re-arm would succeed (a pending trigger is not listed: the re-arm
            acknowledges it).
        """
        blocking = {}
        if self._relay_closed is False:
            blocking[RELAY] = 'shore relay open (no power on motors and stepper controllers)'
        elif self._relay_closed is None and self.config.relay_required:
            blocking[RELAY] = 'shore relay state unknown (no reading from its sense line)'
        age = self.heartbeat_age(now_s)
        timeout = self.config.heartbeat_timeout_s
        if age is None:
            blocking[HEARTBEAT] = 'no shore heartbeat received yet'
        elif age > timeout:
            blocking[HEARTBEAT] = f'shore heartbeat lost ({age:.2f} s old > {timeout:.2f} s)'
        if self.config.monitor_thrust:
            if self._thrust_failed:
                blocking[THRUST] = 'thrust controller failed'
            elif self._thrust_failed is None:
                blocking[THRUST] = 'thrust controller state unknown'
        return blocking

    def update(self, now_s):
        """Evaluate every source at ``now_s`` (s) and latch a kill; returns ``killed``."""
        active = self.blockers(now_s)
        if self._trigger_reason is not None:
            active[TRIGGER] = self._trigger_reason
        # Once armed, a source can only leave the clear state by a real loss (a reading
        # never becomes unknown again), so every blocker here is a reason to kill.
        for source, reason in active.items():
            self._latch(now_s, source, reason)
        return self._killed

    def _latch(self, now_s, source, reason):
        if not self._killed:
            self._killed = True
            self._killed_at_s = float(now_s)
            self._causes = []
            self.kill_count += 1
        # One entry per source: the first reason it gave since the last re-arm.
        prefix = f'{source}:'
        if not any(cause.startswith(prefix) for cause in self._causes):
            self._causes.append(f'{source}: {reason}')

    def rearm(self, now_s):
        """Clear the kill if every source is clear at ``now_s``.

        Parameters
        ----------
        now_s : float
            Current time (s).

        Returns
        -------
        ok : bool
            True when the latch is now armed (also when it already was).
        reason : str
            What was done, or every source that refused the re-arm, joined by '; '.

        Notes
        -----
        A pending software trigger is acknowledged (cleared) by a successful re-arm only.
        Re-arming never commands motion: the thrust controller waits for a fresh command.
        Within ``rearm_holdoff_s`` of a kill the re-arm is refused (the start-up kill has no
        hold-off: nothing was armed before it).
        """
        self.update(now_s)
        blocking = self.blockers(now_s)
        reasons = [blocking[source] for source in SOURCES if source in blocking]
        holdoff = self.config.rearm_holdoff_s
        if self._killed and self._killed_at_s is not None:
            age = float(now_s) - self._killed_at_s
            if age < holdoff:
                reasons.append(f'killed {age:.2f} s ago: re-arm possible {holdoff:.2f} s '
                               'after a kill')
        if reasons:
            return False, 'rearm refused: ' + '; '.join(reasons)
        was_killed = self._killed
        self._trigger_reason = None
        self._killed = False
        self._causes = []
        if not was_killed:
            return True, 'already armed'
        self._rearmed_at_s = float(now_s)
        return True, 'armed: motion resumes only on a fresh command'

    # -- state ---------------------------------------------------------------------------
    @property
    def killed(self):
        """True while the boat is killed (the latched state)."""
        return self._killed

    @property
    def causes(self):
        """Why the boat is killed: tuple of ``'<source>: <reason>'``; empty when armed."""
        return tuple(self._causes)

    @property
    def relay_closed(self):
        """Last relay reading: True closed, False open, None never sensed."""
        return self._relay_closed

    @property
    def last_heartbeat_s(self):
        """Time (s) of the last heartbeat, or None."""
        return self._last_heartbeat_s

    @property
    def killed_at_s(self):
        """Time (s) of the last transition to killed (None while killed since start-up)."""
        return self._killed_at_s

    @property
    def rearmed_at_s(self):
        """Time (s) of the last successful re-arm from the killed state, or None."""
        return self._rearmed_at_s
