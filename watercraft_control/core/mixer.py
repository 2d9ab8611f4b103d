"""Skid-steer (differential thrust) mixer, after ArduPilot Rover's skid-steering mixer.

Pure: no rclpy, no clock.  Signs follow REP 103: ``steering`` > 0 turns the boat to the
left (counter-clockwise seen from above, a positive yaw rate), which needs the starboard
motor faster than the port one::

    port      = throttle - steering
    starboard = throttle + steering

ArduPilot's own convention is the other way round (its steering > 0 is a right turn, which
speeds up the left motor); a right turn here is a negative ``steering``.

Saturation is handled as ArduPilot's ``AP_MotorsUGV::output_skid_steering`` does:

- ``thrust_asymmetry`` (``MOT_THST_ASYM``, >= 1) is how much more thrust the motors give
  ahead than astern at full command; the mixer works in "ahead-equivalent" units, where
  astern is limited to ``-1 / thrust_asymmetry``, and negative outputs are multiplied by the
  asymmetry at the end so that -1 means full astern.  The trolling motors' switches have 5
  ahead and 2 astern speeds, hence the default 2.5.
- The steering range available depends on the throttle: the widest range is at the throttle
  halfway between the limits ("best steering throttle").
- When throttle and steering together exceed the limits, ``steering_throttle_mix``
  (``MOT_STR_THR_MIX``, 0..1) picks what gives way: 0.5 scales both down fairly, 1 keeps
  the steering and lowers the throttle, 0 keeps the throttle and lowers the steering.
"""

from dataclasses import dataclass
import math


@dataclass(frozen=True)
class MixResult:
    """Port and starboard thrust in [-1, 1] (-1 full astern, 1 full ahead) and limit flags."""

    port: float
    starboard: float
    throttle: float          # throttle after saturation handling (ahead-equivalent units)
    steering: float          # steering after saturation handling (REP 103 sign)
    steering_limited: bool
    throttle_limited: bool


def _clip(value, low, high):
    return min(max(value, low), high)


def _interpolate(out_low, out_high, value, in_low, in_high):
    """Linear map of ``value`` from [in_low, in_high] onto [out_low, out_high], clamped."""
    if value <= in_low:
        return out_low
    if value >= in_high:
        return out_high
    return out_low + (out_high - out_low) * (value - in_low) / (in_high - in_low)


class CommandOutOfRange(ValueError):
    """A velocity command beyond what the boat is configured to mean (refused, not clipped)."""


def twist_to_throttle_steering(linear_x, angular_z, max_surge_speed, max_yaw_rate,
                               refuse_ratio=math.inf):
    """Scale a body-frame velocity command into throttle and steering in [-1, 1].

    Commands up to the maxima scale linearly; beyond them they saturate, up to
    ``refuse_ratio`` times the maxima; further out the command is refused: a cmd_vel of
    1e308 m/s is a sender's bug, not a request for full ahead.

    Parameters
    ----------
    linear_x : float
        Surge speed command, m/s, x forward (REP 103).
    angular_z : float
        Yaw rate command, rad/s, counter-clockwise (left turn) positive (REP 103).
    max_surge_speed : float
        Surge speed that means full throttle, m/s (> 0).
    max_yaw_rate : float
        Yaw rate that means full steering, rad/s (> 0).
    refuse_ratio : float
        Commands with ``|linear_x| > refuse_ratio * max_surge_speed`` or ``|angular_z| >
        refuse_ratio * max_yaw_rate`` are refused (>= 1; default: never).

    Returns
    -------
    (float, float)
        ``(throttle, steering)``, each clipped to [-1, 1]; steering > 0 turns left.

    Raises
    ------
    ValueError
        If an input is not finite or a maximum is not positive.
    CommandOutOfRange
        (a ValueError) If the command is beyond ``refuse_ratio`` times a maximum.
    """
    values = (linear_x, angular_z, max_surge_speed, max_yaw_rate)
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f'non-finite twist or scale: {values}')
    if max_surge_speed <= 0 or max_yaw_rate <= 0:
        raise ValueError('max_surge_speed and max_yaw_rate must be positive')
    if not refuse_ratio >= 1.0:
        raise ValueError(f'refuse_ratio must be >= 1, got {refuse_ratio!r}')
    if (abs(linear_x) > refuse_ratio * max_surge_speed
            or abs(angular_z) > refuse_ratio * max_yaw_rate):
        raise CommandOutOfRange(
            f'linear.x {linear_x:g} m/s or angular.z {angular_z:g} rad/s beyond '
            f'{refuse_ratio:g} x the maxima ({max_surge_speed:g} m/s, {max_yaw_rate:g} rad/s)')
    return (_clip(linear_x / max_surge_speed, -1.0, 1.0),
            _clip(angular_z / max_yaw_rate, -1.0, 1.0))


def mix_skid_steer(throttle, steering, steering_throttle_mix=0.5, thrust_asymmetry=1.0):
    """Mix throttle and steering into port and starboard thrust, ArduPilot style.

    Parameters
    ----------
    throttle : float
        Normalised throttle, -1 (full astern) to 1 (full ahead); clipped.
    steering : float
        Normalised steering, -1 (full right turn) to 1 (full left turn), REP 103; clipped.
    steering_throttle_mix : float
        Priority on saturation, 0..1 (``MOT_STR_THR_MIX``): 0.5 fair, above it steering
        wins, below it throttle wins.
    thrust_asymmetry : float
        Ahead thrust over astern thrust at full command (``MOT_THST_ASYM``); values below 1
        are treated as 1 (the mixer assumes ahead is the stronger direction).

    Returns
    -------
    MixResult
        ``port`` and ``starboard`` in [-1, 1], where -1 is full astern.

    Raises
    ------
    ValueError
        If an input is not finite.

    Notes
    -----
    Reproduces ArduPilot's worked cases (converted to REP 103 signs): throttle 0.8 with
    steering 0.6 to the right (``steering=-0.6``), mix 0.5, no asymmetry gives port 1.00 and
    starboard 0.14; a full right pivot with asymmetry 2.5 gives port 0.40 and starboard
    -1.00.
    """
    values = (throttle, steering, steering_throttle_mix, thrust_asymmetry)
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f'non-finite mixer input: {values}')
    throttle = _clip(throttle, -1.0, 1.0)
    steering = _clip(steering, -1.0, 1.0)
    asymmetry = max(thrust_asymmetry, 1.0)
    lower = -1.0 / asymmetry                  # astern limit in ahead-equivalent units
    best_throttle = 0.5 * (1.0 + lower)       # widest steering range here
    steering_limited = throttle_limited = False

    # Below the best steering throttle the mixer never raises the throttle, so the range
    # is what lies between the throttle and the astern limit.
    if throttle < best_throttle:
        steering_range = max(throttle, 0.0) - lower
    else:
        steering_range = 1.0 - best_throttle
    if abs(steering) > steering_range:
        steering = math.copysign(steering_range, steering)
        steering_limited = True
    if throttle < lower:
        throttle = lower
        throttle_limited = True

    high_out = throttle + abs(steering)
    low_out = throttle - abs(steering)
    saturation = max(high_out, low_out / lower)
    if saturation > 1.0:
        steering_in, throttle_in = steering, throttle
        mix = _clip(steering_throttle_mix, 0.0, 1.0)
        fair = 1.0 / saturation
        if mix >= 0.5:
            steering *= _interpolate(fair, 1.0, mix, 0.5, 1.0)
            if throttle >= best_throttle:
                throttle = 1.0 - abs(steering)
            else:
                throttle = abs(steering) + lower
        else:
            throttle *= _interpolate(fair, 1.0, 0.5 - mix, 0.0, 0.5)
            sign = 1.0 if steering > 0 else -1.0
            if throttle >= best_throttle:
                steering = (1.0 - throttle) * sign
            else:
                steering = (throttle - lower) * sign
        steering_limited |= abs(steering) < abs(steering_in)
        throttle_limited |= abs(throttle) < abs(throttle_in)

    port = throttle - steering
    starboard = throttle + steering
    # Back from ahead-equivalent units: astern thrust is the weaker one.
    if port < 0:
        port *= asymmetry
    if starboard < 0:
        starboard *= asymmetry
    return MixResult(port=_clip(port, -1.0, 1.0), starboard=_clip(starboard, -1.0, 1.0),
                     throttle=throttle, steering=steering,
                     steering_limited=steering_limited, throttle_limited=throttle_limited)
