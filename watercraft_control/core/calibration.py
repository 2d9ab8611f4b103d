"""Rotary switch calibration: load, validate and write ``config/rotary_switches.yaml``.

Pure (PyYAML only).  Each switch is spring-loaded and engages a position only within an
angular range, which differs between the two switches and between clockwise and
anticlockwise approach (thesis appendix A).  The stepper must aim at the **midpoint of the
overlap** of the two ranges, so that the position holds from either direction.

File format, positions in motor steps (``steps_per_rev`` per turn, cw =
increasing steps)::

    steps_per_rev: 400
    port:
      axis: 1
      detents:
        -2: {cw: [-90, -78], ccw: [-94, -82]}
        ...
    starboard:
      axis: 2
      detents: { ... }

Optional, added by this project: ``ramp: {accs: Hz, acci: Hz/step, accf: Hz}`` (the
controller's speed ramp, applied at start).
"""

from dataclasses import dataclass
import math
from pathlib import Path

from watercraft_control.core.detents import MAX_DETENT
from watercraft_control.core.detents import MIN_DETENT

SIDES = ('port', 'starboard')
DETENTS = tuple(range(MIN_DETENT, MAX_DETENT + 1))
DIRECTIONS = ('cw', 'ccw')
MAX_FREQUENCY_HZ = 40000


class CalibrationError(ValueError):
    """A calibration that cannot be used; the message names the switch and the detent."""


@dataclass(frozen=True)
class Ramp:
    """Speed ramp of the stepper controller (``ACCS``, ``ACCI``, ``ACCF``)."""

    accs: int = 200     # start frequency, Hz
    acci: int = 20      # increment, Hz per step
    accf: int = 1200    # maximum frequency, Hz (<= 40 kHz)


@dataclass(frozen=True)
class DetentRange:
    """Engagement ranges of one detent, inclusive, in steps."""

    cw: tuple
    ccw: tuple

    @property
    def overlap(self):
        """The (start, end) of the steps engaged from both directions (may be empty)."""
        return max(self.cw[0], self.ccw[0]), min(self.cw[1], self.ccw[1])

    @property
    def target(self):
        """Midpoint of the overlap, rounded half up to a whole step."""
        low, high = self.overlap
        return int(math.floor((low + high) / 2.0 + 0.5))

    def extent(self):
        """(start, end) covering both ranges."""
        return min(self.cw[0], self.ccw[0]), max(self.cw[1], self.ccw[1])


@dataclass(frozen=True)
class SwitchCalibration:
    """One rotary switch: controller axis and per-detent ranges."""

    side: str
    axis: int
    detents: dict          # detent -> DetentRange

    def target(self, detent):
        """Step position to command for ``detent`` (-2..5)."""
        try:
            return self.detents[int(detent)].target
        except KeyError:
            raise CalibrationError(f'{self.side}: no detent {detent}') from None

    @property
    def targets(self):
        return {d: r.target for d, r in sorted(self.detents.items())}

    def engaged_detent(self, position, direction):
        """The detent whose ``direction`` ('cw'/'ccw') range holds ``position``, else None."""
        for detent, ranges in self.detents.items():
            low, high = getattr(ranges, direction)
            if low <= position <= high:
                return detent
        return None


@dataclass(frozen=True)
class Calibration:
    """Both switches and the steps per revolution of the steppers."""

    steps_per_rev: int
    port: SwitchCalibration
    starboard: SwitchCalibration
    ramp: Ramp = Ramp()

    def switch(self, side):
        if side not in SIDES:
            raise KeyError(f'unknown side {side!r}; expected port or starboard')
        return getattr(self, side)

    def steps_to_rad(self, steps):
        """Shaft angle in radians of a step position."""
        return 2.0 * math.pi * float(steps) / self.steps_per_rev


def _pair(value, side, detent, direction):
    where = f'{side} detent {detent} {direction}'
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise CalibrationError(f'{where}: expected [start, end], got {value!r}')
    try:
        start, end = (int(v) for v in value)
    except (TypeError, ValueError):
        raise CalibrationError(f'{where}: steps must be integers, got {value!r}') from None
    if any(isinstance(v, bool) or float(v) != int(v) for v in value):
        raise CalibrationError(f'{where}: steps must be integers, got {value!r}')
    if start > end:
        raise CalibrationError(f'{where}: start {start} is after end {end}')
    return start, end


def _overlaps(a, b):
    return a[0] <= b[1] and b[0] <= a[1]


def parse_switch(side, data):
    """Validate one switch's mapping; return a :class:`SwitchCalibration`.

    Raises
    ------
    CalibrationError
        Missing axis or detent, malformed range, cw and ccw ranges of a detent that do not
        overlap, a range that overlaps another detent's, or detents out of order.
    """
    if not isinstance(data, dict):
        raise CalibrationError(f'{side}: expected a mapping with axis and detents')
    axis = data.get('axis')
    if isinstance(axis, bool) or not isinstance(axis, int) or not 1 <= axis <= 4:
        raise CalibrationError(f'{side}: axis must be an integer 1 to 4, got {axis!r}')
    raw = data.get('detents')
    if not isinstance(raw, dict):
        raise CalibrationError(f'{side}: detents must be a mapping detent -> {{cw, ccw}}')
    detents = {}
    for key, ranges in raw.items():
        try:
            detent = int(key)
        except (TypeError, ValueError):
            raise CalibrationError(f'{side}: unknown detent {key!r}') from None
        if detent not in DETENTS:
            raise CalibrationError(f'{side}: unknown detent {detent} (expected -2..5)')
        if not isinstance(ranges, dict) or set(ranges) != set(DIRECTIONS):
            raise CalibrationError(f'{side} detent {detent}: expected {{cw: [..], ccw: [..]}}')
        detents[detent] = DetentRange(cw=_pair(ranges['cw'], side, detent, 'cw'),
                                      ccw=_pair(ranges['ccw'], side, detent, 'ccw'))
    missing = [d for d in DETENTS if d not in detents]
    if missing:
        raise CalibrationError(f'{side}: missing detent(s) {", ".join(map(str, missing))}')
    for detent in DETENTS:
        low, high = detents[detent].overlap
        if low > high:
            raise CalibrationError(
                f'{side} detent {detent}: cw range {list(detents[detent].cw)} and ccw range '
                f'{list(detents[detent].ccw)} do not overlap, so no position holds from both '
                'directions')
    for i, detent in enumerate(DETENTS):
        for other in DETENTS[i + 1:]:
            for direction in DIRECTIONS:
                a = getattr(detents[detent], direction)
                b = getattr(detents[other], direction)
                if _overlaps(a, b):
                    raise CalibrationError(
                        f'{side} detent {detent}: {direction} range {list(a)} overlaps '
                        f'detent {other} {direction} range {list(b)}')
    targets = [detents[d].target for d in DETENTS]
    increasing = all(a < b for a, b in zip(targets, targets[1:]))
    decreasing = all(a > b for a, b in zip(targets, targets[1:]))
    if not (increasing or decreasing):
        for detent, a, b in zip(DETENTS[1:], targets, targets[1:]):
            if (b - a) * (targets[-1] - targets[0]) <= 0:
                raise CalibrationError(
                    f'{side} detent {detent}: target {b} is out of order after detent '
                    f'{detent - 1} at {a}')
    return SwitchCalibration(side=side, axis=axis, detents=detents)


def parse_calibration(data):
    """Validate a calibration mapping (as loaded from YAML).

    Parameters
    ----------
    data : dict
        ``{'steps_per_rev': int, 'port': {...}, 'starboard': {...}, 'ramp': {...}?}``.

    Returns
    -------
    Calibration

    Raises
    ------
    CalibrationError
        With a message that names the switch and the detent at fault.
    """
    if not isinstance(data, dict):
        raise CalibrationError('calibration must be a mapping')
    steps = data.get('steps_per_rev')
    if isinstance(steps, bool) or not isinstance(steps, int) or not 200 <= steps <= 4000:
        raise CalibrationError(f'steps_per_rev must be an integer 200 to 4000, got {steps!r}')
    switches = {}
    for side in SIDES:
        if side not in data:
            raise CalibrationError(f'{side}: missing (both switches are calibrated separately)')
        switches[side] = parse_switch(side, data[side])
    if switches['port'].axis == switches['starboard'].axis:
        raise CalibrationError(f'port and starboard share axis {switches["port"].axis}')
    ramp_data = data.get('ramp') or {}
    try:
        ramp = Ramp(**{k: int(v) for k, v in ramp_data.items()})
    except TypeError as exc:
        raise CalibrationError(f'ramp: {exc}') from None
    if not 0 < ramp.accs <= ramp.accf <= MAX_FREQUENCY_HZ or ramp.acci <= 0:
        raise CalibrationError(f'ramp: need 0 < accs <= accf <= 40000 and acci > 0, got {ramp}')
    return Calibration(steps_per_rev=steps, port=switches['port'],
                       starboard=switches['starboard'], ramp=ramp)


def load_calibration(path):
    """Read and validate a calibration YAML file; :class:`CalibrationError` when unusable."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise CalibrationError(f'{path}: cannot read: {exc}') from None
    except yaml.YAMLError as exc:
        raise CalibrationError(f'{path}: not valid YAML: {exc}') from None
    try:
        return parse_calibration(data)
    except CalibrationError as exc:
        raise CalibrationError(f'{path}: {exc}') from None


def calibration_to_dict(calibration):
    """The plain mapping of a :class:`Calibration` (inverse of :func:`parse_calibration`)."""
    out = {'steps_per_rev': calibration.steps_per_rev}
    for side in SIDES:
        switch = calibration.switch(side)
        out[side] = {'axis': switch.axis, 'detents': {
            d: {'cw': list(r.cw), 'ccw': list(r.ccw)} for d, r in sorted(switch.detents.items())
        }}
    ramp = calibration.ramp
    out['ramp'] = {'accs': ramp.accs, 'acci': ramp.acci, 'accf': ramp.accf}
    return out


def dump_calibration(calibration, header=''):
    """YAML text of a calibration, one detent per line, ``header`` as leading comments."""
    data = calibration_to_dict(calibration)
    lines = [f'# {line}'.rstrip() for line in header.splitlines()]
    lines.append(f'steps_per_rev: {data["steps_per_rev"]}')
    for side in SIDES:
        lines.append(f'{side}:')
        lines.append(f'  axis: {data[side]["axis"]}')
        lines.append('  detents:              # [start, end] engaged, steps, per approach')
        for detent, ranges in data[side]['detents'].items():
            cw, ccw = ranges['cw'], ranges['ccw']
            lines.append(f'    {detent}: {{cw: [{cw[0]}, {cw[1]}], ccw: [{ccw[0]}, {ccw[1]}]}}')
    ramp = data['ramp']
    lines.append(f'ramp: {{accs: {ramp["accs"]}, acci: {ramp["acci"]}, accf: {ramp["accf"]}}}')
    return '\n'.join(lines) + '\n'
