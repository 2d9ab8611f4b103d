"""Thrust to rotary-switch detents: quantisation with hysteresis, and a slew limiter.

Pure, time injected.  Each trolling motor's speed switch has 5 ahead speeds (detents 1..5),
off (0) and 2 astern speeds (-1, -2) (thesis appendix A).  A normalised thrust in [-1, 1]
(the mixer's output, -1 full astern) maps linearly onto ``[-2, 5]`` with the two halves
scaled separately: ``level = 5 t`` ahead, ``level = 2 t`` astern.
"""

import math

MIN_DETENT = -2
MAX_DETENT = 5
OFF = 0
_EPS_S = 1e-9      # float sums of periods must not miss an interval by a rounding error


def thrust_to_level(thrust, ahead_detents=MAX_DETENT, astern_detents=-MIN_DETENT):
    """Continuous detent level of a normalised thrust.

    Parameters
    ----------
    thrust : float
        Normalised thrust in [-1, 1] (clipped), -1 full astern, 1 full ahead.
    ahead_detents, astern_detents : int
        Number of ahead and astern positions of the switch (5 and 2).

    Returns
    -------
    float
        Level in [-astern_detents, ahead_detents]; 0 is off.
    """
    thrust = min(max(float(thrust), -1.0), 1.0)
    return thrust * (ahead_detents if thrust >= 0 else astern_detents)


def quantise(thrust, previous=OFF, hysteresis=0.2, ahead_detents=MAX_DETENT,
             astern_detents=-MIN_DETENT):
    """Nearest detent of ``thrust``, keeping ``previous`` inside a hysteresis band.

    Parameters
    ----------
    thrust : float
        Normalised thrust in [-1, 1].
    previous : int
        The detent chosen last time.
    hysteresis : float
        Extra width, in detent units (0 <= h < 0.5), that the level must pass beyond the
        halfway point between two detents before the choice changes; so a command hovering
        at a boundary does not make the switch chatter.

    Returns
    -------
    int
        Detent in [-astern_detents, ahead_detents].

    Raises
    ------
    ValueError
        If ``thrust`` is not finite or ``hysteresis`` is outside [0, 0.5).
    """
    if not math.isfinite(thrust):
        raise ValueError(f'thrust must be finite, got {thrust!r}')
    if not 0.0 <= hysteresis < 0.5:
        raise ValueError(f'hysteresis must be in [0, 0.5), got {hysteresis!r}')
    level = thrust_to_level(thrust, ahead_detents, astern_detents)
    if abs(level - previous) <= 0.5 + hysteresis:
        return int(previous)
    # round half away from zero, then clamp: the band above already rejected small moves
    nearest = int(math.floor(abs(level) + 0.5)) * (1 if level >= 0 else -1)
    return max(-astern_detents, min(ahead_detents, nearest))


class DetentQuantiser:
    """Stateful :func:`quantise` for one switch."""

    def __init__(self, hysteresis=0.2, ahead_detents=MAX_DETENT, astern_detents=-MIN_DETENT):
        self.hysteresis = hysteresis
        self.ahead_detents = ahead_detents
        self.astern_detents = astern_detents
        self.detent = OFF

    def __call__(self, thrust):
        self.detent = quantise(thrust, self.detent, self.hysteresis, self.ahead_detents,
                               self.astern_detents)
        return self.detent

    def reset(self, detent=OFF):
        self.detent = int(detent)


def _sign(value):
    return (value > 0) - (value < 0)


class DetentSlew:
    """Slew limiter for one switch: one detent per interval, reversals pause at off.

    Parameters
    ----------
    detent_interval_s : float
        Minimum time between two successive one-detent steps, s.
    reverse_delay_s : float
        Time the switch must rest at off before it moves to the other direction, s
        (as ArduPilot's ``MOT_REV_DELAY``).

    Notes
    -----
    ``step(now_s, target)`` returns the detent to command now.  ``force(now_s, detent)``
    jumps at once (a stop overrides the slew) and counts as a change, so the reverse delay
    and the interval both start from it.
    """

    def __init__(self, detent_interval_s=0.25, reverse_delay_s=1.0):
        if detent_interval_s < 0 or reverse_delay_s < 0:
            raise ValueError('detent_interval_s and reverse_delay_s must be >= 0')
        self.detent_interval_s = float(detent_interval_s)
        self.reverse_delay_s = float(reverse_delay_s)
        self.detent = OFF
        self._last_change_s = -math.inf
        self._off_since_s = -math.inf
        self._last_direction = 0       # sign of the last non-off detent

    def force(self, now_s, detent=OFF):
        """Command ``detent`` immediately (a stop), bypassing the slew."""
        detent = int(detent)
        if detent != self.detent:
            self._set(now_s, detent)
        return self.detent

    def _set(self, now_s, detent):
        if detent == OFF and self.detent != OFF:
            self._off_since_s = now_s
        if detent != OFF:
            self._last_direction = _sign(detent)
        self.detent = detent
        self._last_change_s = now_s

    def step(self, now_s, target):
        """The detent to command at ``now_s`` on the way to ``target``."""
        target = int(target)
        if target == self.detent:
            return self.detent
        if now_s - self._last_change_s < self.detent_interval_s - _EPS_S:
            return self.detent
        if self.detent == OFF:
            reversing = self._last_direction != 0 and _sign(target) != self._last_direction
            if reversing and now_s - self._off_since_s < self.reverse_delay_s - _EPS_S:
                return self.detent
            self._set(now_s, _sign(target))
        elif _sign(target) != _sign(self.detent):
            # reversing (or stopping): head for off first
            self._set(now_s, self.detent - _sign(self.detent))
        else:
            self._set(now_s, self.detent + _sign(target - self.detent))
        return self.detent

    def reset(self, detent=OFF):
        """Forget history (after re-establishing positions)."""
        self.detent = int(detent)
        self._last_change_s = -math.inf
        self._off_since_s = -math.inf
        self._last_direction = _sign(self.detent)
