"""The thrust controller: commands, kill state and staleness to the detents to command now.

Pure: no rclpy, no clock (every method takes ``now_s``, monotonic seconds).  thrust_node
translates messages into these calls and sends :meth:`ThrustController.update`'s detents to
the stepper drive; the safety tests drive it directly.

Invariants (the safety contract):

- it starts stopped and killed (killed until told otherwise);
- a kill, a kill state not heard for ``kill_timeout_s``, or a command older than
  ``cmd_timeout_s`` gives (0, 0) at once, overriding the slew;
- after a stop for kill (or stale kill state) or a power cycle, motion resumes only when the
  kill is clear (and positions are known) AND a command newer than that moment arrives;
- neutral first: after any such stop, after a command timeout and after a refused command,
  the switches stay off until the command has been neutral (zero thrust on both sides, within
  ``neutral_band``) for ``neutral_hold_s`` after that moment; only a later non-zero command
  moves them.  A command held through a kill and a re-arm therefore never restarts the
  motors (ArduPilot refuses to arm unless the throttle is at zero; ISO 13850: a reset must
  not restart the machine);
- non-finite or out-of-range commands are refused and counted, never used, and they stop
  the switches (the sender is not doing what it means to).
"""

from dataclasses import dataclass
import math

from watercraft_control.core.detents import DetentQuantiser
from watercraft_control.core.detents import DetentSlew
from watercraft_control.core.detents import MAX_DETENT
from watercraft_control.core.detents import MIN_DETENT
from watercraft_control.core.detents import OFF

SIDES = ('port', 'starboard')


@dataclass(frozen=True)
class ThrustConfig:
    """Timing and quantisation of the thrust controller (seconds; detent units)."""

    detent_interval_s: float = 0.25
    reverse_delay_s: float = 1.0
    cmd_timeout_s: float = 0.5
    kill_timeout_s: float = 0.5
    hysteresis: float = 0.2
    neutral_hold_s: float = 0.2
    neutral_band: float = 0.02
    ahead_detents: int = MAX_DETENT
    astern_detents: int = -MIN_DETENT

    def __post_init__(self):
        for name in ('detent_interval_s', 'reverse_delay_s', 'cmd_timeout_s', 'kill_timeout_s',
                     'neutral_hold_s'):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f'{name} must be a finite number >= 0, got {value!r}')
        if self.cmd_timeout_s <= 0 or self.kill_timeout_s <= 0:
            raise ValueError('cmd_timeout_s and kill_timeout_s must be > 0')
        if not 0 <= self.hysteresis < 0.5:
            raise ValueError(f'hysteresis must be in [0, 0.5), got {self.hysteresis!r}')
        if self.neutral_hold_s >= self.cmd_timeout_s:
            # a neutral command must still be fresh when its hold is complete
            raise ValueError(f'neutral_hold_s ({self.neutral_hold_s!r}) must be shorter than '
                             f'cmd_timeout_s ({self.cmd_timeout_s!r})')
        if not 0 <= self.neutral_band < 0.1:
            raise ValueError(f'neutral_band must be in [0, 0.1), got {self.neutral_band!r}')


class ThrustController:
    """Command and safety state of both switches (see module docstring for invariants).

    Parameters
    ----------
    config : ThrustConfig, optional
    """

    def __init__(self, config=None):
        self.config = config or ThrustConfig()
        c = self.config
        self._quantisers = {s: DetentQuantiser(c.hysteresis, c.ahead_detents, c.astern_detents)
                            for s in SIDES}
        self._slews = {s: DetentSlew(c.detent_interval_s, c.reverse_delay_s) for s in SIDES}
        self._killed = True
        self._kill_cause = 'killed: no kill state heard yet'
        self._kill_heard_s = None
        self._clear_since_s = None      # when the kill last went clear (motion needs newer)
        self._positions_known = True
        self._positions_since_s = -math.inf
        self._command = None            # (time, port, starboard)
        # Neutral-first gate: closed at every reason to stop; opened by a neutral command
        # that started after the closing and lasted neutral_hold_s.
        self._gate_closed_s = -math.inf
        self._neutral_ok = False
        self._neutral_since_s = None
        self.rejected = 0
        self.rejected_reasons = {}
        self.stops = 0
        self._reason = 'starting: killed until told otherwise'
        self._detents = (OFF, OFF)

    # --- inputs ------------------------------------------------------------------------
    def on_command(self, now_s, port, starboard):
        """Take a normalised [port, starboard] thrust command in [-1, 1].

        Returns
        -------
        bool
            False (and counted in ``rejected``) for NaN, infinite or out-of-range values.
        """
        try:
            values = (float(port), float(starboard))
        except (TypeError, ValueError):
            return self._reject('not a number')
        if not all(math.isfinite(v) for v in values):
            return self._reject('not finite')
        if not all(-1.0 <= v <= 1.0 for v in values):
            return self._reject('out of range')
        previous = self._command
        if previous is not None and now_s - previous[0] > self.config.cmd_timeout_s:
            # the command stream stopped in between: that timeout closes the gate too
            self._close_gate(previous[0] + self.config.cmd_timeout_s)
        self._command = (now_s, values[0], values[1])
        self._track_neutral(now_s)
        return True

    def refuse(self, now_s, reason):
        """Count a command refused before it got here (e.g. by the twist scaling) and stop.

        Returns
        -------
        bool
            Always False, as :meth:`on_command` returns for a refused command.
        """
        self._reject(reason, now_s)
        return False

    def _reject(self, reason, now_s=None):
        self.rejected += 1
        self.rejected_reasons[reason] = self.rejected_reasons.get(reason, 0) + 1
        if self._command is not None:
            # a refused command voids the last good one: stop, neutral first again
            now_s = self._command[0] if now_s is None else now_s
            self._command = None
            self._close_gate(now_s)
        return False

    def _is_neutral(self, port, starboard):
        band = self.config.neutral_band
        return abs(port) <= band and abs(starboard) <= band

    def _close_gate(self, at_s):
        self._gate_closed_s = max(self._gate_closed_s, at_s)
        self._neutral_ok = False
        if self._neutral_since_s is not None and self._neutral_since_s <= at_s:
            self._neutral_since_s = None

    def _track_neutral(self, now_s):
        """Open the gate once the current command has been neutral for neutral_hold_s."""
        if self._neutral_ok or self._command is None:
            return
        stamp, port, starboard = self._command
        if not self._is_neutral(port, starboard) or stamp <= self._gate_closed_s:
            self._neutral_since_s = None
            return
        if self._neutral_since_s is None:
            self._neutral_since_s = stamp
        if now_s - self._neutral_since_s >= self.config.neutral_hold_s:
            self._neutral_ok = True

    def on_kill_state(self, now_s, killed):
        """The kill state as heard from the safety node (also to refresh its freshness)."""
        killed = bool(killed)
        stale = self._kill_stale(now_s)
        if killed:
            self._killed = True
            self._kill_cause = 'killed'
            self._close_gate(now_s)
        elif self._killed or stale:
            # a clear after a kill, or after a silence, starts a new era: old commands die
            self._killed = False
            self._clear_since_s = now_s
            self._close_gate(now_s)
        self._kill_heard_s = now_s

    def on_power_restored(self, now_s):
        """The relay closed again: the controllers lost their positions; stop until known."""
        self._positions_known = False
        self._close_gate(now_s)
        self._force_stop(now_s, 'power restored: positions must be re-established')

    def on_positions_established(self, now_s):
        """The drive has defined the positions again (after power or device loss)."""
        self._positions_known = True
        self._positions_since_s = now_s
        self._close_gate(now_s)

    def on_device_lost(self, now_s):
        """The stepper controller stopped answering: stop; positions re-established later."""
        self._positions_known = False
        self._close_gate(now_s)
        self._force_stop(now_s, 'stepper controller lost')

    # --- state -------------------------------------------------------------------------
    @property
    def killed(self):
        return self._killed

    @property
    def positions_known(self):
        return self._positions_known

    @property
    def stopped_reason(self):
        """Why the switches are held at off now ('' while moving or free to move)."""
        return self._reason

    @property
    def detents(self):
        return self._detents

    @property
    def needs_neutral(self):
        """True while motion waits for a neutral command (after a kill, timeout, refusal)."""
        return not self._neutral_ok

    def _kill_stale(self, now_s):
        heard = self._kill_heard_s
        return heard is None or now_s - heard > self.config.kill_timeout_s

    def _force_stop(self, now_s, reason):
        if self._detents != (OFF, OFF) or not self._reason:
            self.stops += 1
        for side in SIDES:
            self._slews[side].force(now_s, OFF)
            self._quantisers[side].reset(OFF)
        self._detents = (OFF, OFF)
        self._reason = reason

    def _stop_reason(self, now_s):
        if self._killed:
            return self._kill_cause
        if self._kill_stale(now_s):
            return f'kill state not heard for {self.config.kill_timeout_s:g} s'
        if not self._positions_known:
            return 'positions not established'
        if self._command is None:
            return 'no command yet'
        stamp = self._command[0]
        if self._clear_since_s is not None and stamp <= self._clear_since_s:
            return 'waiting for a command newer than the re-arm'
        if stamp <= self._positions_since_s:
            return 'waiting for a command newer than the re-established positions'
        if now_s - stamp > self.config.cmd_timeout_s:
            self._close_gate(stamp + self.config.cmd_timeout_s)
            return f'command older than {self.config.cmd_timeout_s:g} s'
        self._track_neutral(now_s)
        if not self._neutral_ok:
            return (f'waiting for a neutral command (zero thrust for '
                    f'{self.config.neutral_hold_s:g} s) before moving again')
        return ''

    def update(self, now_s):
        """The (port, starboard) detents to command at ``now_s``, each -2..5."""
        reason = self._stop_reason(now_s)
        if reason:
            if reason.startswith('kill state not heard') and not self._killed:
                # a silent safety node counts as a kill: fresh clear + fresh command needed
                self._killed = True
                self._kill_cause = reason = f'killed: {reason}'
            if self._detents != (OFF, OFF) or self._reason != reason:
                self._force_stop(now_s, reason)
            return self._detents
        self._reason = ''
        _, port, starboard = self._command
        out = []
        for side, thrust in zip(SIDES, (port, starboard)):
            target = self._quantisers[side](thrust)
            out.append(self._slews[side].step(now_s, target))
        self._detents = tuple(out)
        return self._detents
