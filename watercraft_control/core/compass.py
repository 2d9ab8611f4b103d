"""Heading logic of the fluxgate compass (pure, no ROS, time injected).

From a parsed sentence (``watercraft_control.core.nmea.HeadingSentence``) to the heading the
boat publishes (thesis appendix A; sentences as ``nmea`` parses them):

- HDG carries the magnetic *sensor* heading; magnetic heading = sensor + deviation, true
  heading = magnetic + variation (deviation and variation east positive).  Fields the
  device has not been programmed with (empty) fall back to the parameters:
  deviation 0, variation ``magnetic_variation_deg``.
- HDM carries the magnetic heading, HDT the true heading; the other reference is reached
  with ``magnetic_variation_deg``.
- ENU yaw (REP 103) = pi/2 - heading, through ``watercraft_msgs_py.frames``.

``HeadingFilter`` keeps the latest heading with its stamp and says when it is stale, and
``RateMeter`` measures the sentence rate for diagnostics.
"""

from collections import deque
from dataclasses import dataclass
import math

from watercraft_msgs_py.frames import heading_deg_to_enu_yaw
from watercraft_msgs_py.frames import wrap_deg_360

MAGNETIC = 'magnetic'
TRUE = 'true'
REFERENCES = (MAGNETIC, TRUE)

# Roll and pitch are not measured by a heading-only compass: a variance far larger than any
# real one tells a fusion filter to ignore them (REP 145 keeps -1 for "no orientation").
UNKNOWN_ANGLE_VARIANCE = 1.0e6


def check_reference(reference):
    """Return ``reference`` if it is ``'magnetic'`` or ``'true'``; raise ValueError else."""
    if reference not in REFERENCES:
        raise ValueError(f'heading_reference must be magnetic or true, not {reference!r}')
    return reference


def corrected_heading_deg(sentence, reference=MAGNETIC, magnetic_variation_deg=0.0):
    """Heading of one sentence in the wanted reference, degrees in [0, 360).

    Parameters
    ----------
    sentence : HeadingSentence
        A parsed HDG, HDM or HDT sentence.
    reference : {'magnetic', 'true'}
        Which north the result is measured from.
    magnetic_variation_deg : float
        Variation (declination) in degrees, east positive, used when the sentence carries
        none (HDG with empty variation fields, HDM, HDT).

    Returns
    -------
    float
        Degrees clockwise from the chosen north, in [0, 360).

    Raises
    ------
    ValueError
        Unknown ``reference`` or sentence id.

    Notes
    -----
    magnetic = sensor + deviation; true = magnetic + variation (all degrees, east
    positive), the convention of NMEA 0183 HDG.  An HDG sentence's own variation wins over
    the parameter: a device programmed with a variation knows it for its place.
    """
    check_reference(reference)
    sid = sentence.sentence_id
    if sid == 'HDG':
        magnetic = sentence.heading_deg + (sentence.deviation_deg or 0.0)
        variation = (sentence.variation_deg if sentence.variation_deg is not None
                     else magnetic_variation_deg)
        value = magnetic if reference == MAGNETIC else magnetic + variation
    elif sid == 'HDM':
        value = (sentence.heading_deg if reference == MAGNETIC
                 else sentence.heading_deg + magnetic_variation_deg)
    elif sid == 'HDT':
        value = (sentence.heading_deg if reference == TRUE
                 else sentence.heading_deg - magnetic_variation_deg)
    else:
        raise ValueError(f'not a heading sentence: {sid!r}')
    return wrap_deg_360(value)


def enu_yaw_rad(heading_deg):
    """ENU yaw (rad, counter-clockwise from east, (-pi, pi]) of a compass heading.

    Parameters
    ----------
    heading_deg : float
        Degrees clockwise from north.

    Returns
    -------
    float
        pi/2 - radians(heading), wrapped (REP 103).
    """
    return heading_deg_to_enu_yaw(heading_deg)


def orientation_covariance(heading_stddev_deg):
    """Row-major 3x3 orientation covariance (rad^2) for a heading-only measurement.

    Parameters
    ----------
    heading_stddev_deg : float
        Standard deviation of the heading, degrees.

    Returns
    -------
    list of float
        Nine values: roll and pitch ``UNKNOWN_ANGLE_VARIANCE`` (not measured), yaw the
        heading variance in rad^2, zero off the diagonal.
    """
    yaw_var = math.radians(float(heading_stddev_deg)) ** 2
    return [UNKNOWN_ANGLE_VARIANCE, 0.0, 0.0,
            0.0, UNKNOWN_ANGLE_VARIANCE, 0.0,
            0.0, 0.0, yaw_var]


@dataclass
class HeadingFix:
    """One heading with the time it was received (seconds, the caller's clock)."""

    stamp_s: float
    heading_deg: float
    sentence_id: str


class HeadingFilter:
    """The latest heading and whether it is fresh; times are injected (seconds).

    Parameters
    ----------
    timeout_s : float
        A heading older than this is stale: never published again, reported in diagnostics.
    """

    def __init__(self, timeout_s):
        if not timeout_s > 0.0:
            raise ValueError(f'timeout_s must be positive, got {timeout_s}')
        self.timeout_s = float(timeout_s)
        self.latest = None

    def is_fresh(self, stamp_s, now_s):
        """True when something received at ``stamp_s`` may still be published at ``now_s``."""
        return (now_s - stamp_s) <= self.timeout_s

    def update(self, fix):
        """Keep ``fix`` (a HeadingFix) as the latest heading."""
        self.latest = fix

    def age_s(self, now_s):
        """Seconds since the latest heading, or None when none was ever received."""
        return None if self.latest is None else now_s - self.latest.stamp_s

    def current(self, now_s):
        """The latest HeadingFix if fresh at ``now_s``, else None."""
        if self.latest is None or not self.is_fresh(self.latest.stamp_s, now_s):
            return None
        return self.latest

    def stale(self, now_s):
        """True when no fresh heading is available at ``now_s``."""
        return self.current(now_s) is None


class RateMeter:
    """Events per second over a sliding window (seconds, injected)."""

    def __init__(self, window_s=5.0):
        self.window_s = float(window_s)
        self._stamps = deque()

    def add(self, stamp_s):
        self._stamps.append(stamp_s)
        self._trim(stamp_s)

    def _trim(self, now_s):
        while self._stamps and self._stamps[0] < now_s - self.window_s:
            self._stamps.popleft()

    def rate_hz(self, now_s):
        """Events per second in the window ending at ``now_s`` (0.0 with fewer than two)."""
        self._trim(now_s)
        if len(self._stamps) < 2:
            return 0.0
        span = now_s - self._stamps[0]
        return (len(self._stamps) - 1) / span if span > 0 else 0.0
