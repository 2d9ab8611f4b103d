"""``watercraft calibrate``: measure the rotary switches' engagement ranges on the boat.

The wizard turns one switch at a time slowly, first clockwise over the whole travel and then
anticlockwise back, stopping every ``--coarse-step`` steps; then it goes over the travel once
more each way, stopping at every ``--increment`` only where the switch changed in the coarse
pass.  At each stop the operator says what the switch did since the last stop (watching the
switch or listening for the motor), and each prompt shows how far the wizard has got:

- Enter: nothing changed;
- ``e``: a position has just engaged here;
- ``d``: the engaged position has just let go here;
- ``de``: both at once (let go of one and engaged the next within one increment);
- ``q``: abandon.

Clockwise the positions engage in the order -2, -1, 0 (off), 1 .. 5, anticlockwise in the
reverse order.  From the marks it builds each detent's cw and ccw ranges, validates them (a
detent whose ranges do not overlap is refused), returns the switch to off and writes the
calibration YAML (the other switch's section is kept when only one is measured).

Precondition: the switch is at **off** when the wizard starts; that place is step
``--start-position`` (default 0) of the file.  Prompts are plain lines on stdout and answers
plain lines on stdin, so a program can run the wizard (the tests do, against the simulator).
"""

from dataclasses import dataclass
from dataclasses import replace
from pathlib import Path
import sys
import time

from watercraft_control.core.calibration import Calibration
from watercraft_control.core.calibration import CalibrationError
from watercraft_control.core.calibration import DETENTS
from watercraft_control.core.calibration import dump_calibration
from watercraft_control.core.calibration import load_calibration
from watercraft_control.core.calibration import parse_switch
from watercraft_control.core.calibration import Ramp
from watercraft_control.core.calibration import SIDES
from watercraft_control.core.kta290 import DEFAULT_PROTOCOL
from watercraft_control.core.kta290 import DeviceError
from watercraft_control.core.kta290 import KTA290
from watercraft_control.core.kta290 import open_serial
from watercraft_msgs_py.cli import plain_text


class WizardAbort(Exception):
    """The operator quit, or the marks did not make a usable calibration."""


@dataclass
class WizardSettings:
    sweep_from: int = -120        # steps, below detent -2 (relative to off at start)
    sweep_to: int = 200           # steps, above detent 5
    increment: int = 1            # steps per prompt of the fine pass
    coarse_step: int = 8          # steps per prompt of the coarse pass (below the narrowest
                                  # engagement range; <= increment: one pass at increment)
    start_position: int = 0       # step count given to the off position at the start
    ramp: Ramp = Ramp(accs=100, acci=10, accf=200)   # slow: the operator must see it
    move_timeout_s: float = 10.0


def _wait_at(driver, axis, position, timeout_s, clock=time.monotonic):
    deadline = clock() + timeout_s
    while True:
        if driver.read_positions()[axis - 1] == position:
            return
        if clock() >= deadline:
            raise DeviceError(f'axis {axis} did not reach {position} within {timeout_s} s')
        time.sleep(0.001)


def _ranges_from_marks(marks, order, direction, sign, increment, side):
    """Turn (position, key) marks of one sweep into {detent: (start, end)}."""
    ranges = {}
    expected = list(order)
    engaged = None       # (detent, position where it engaged)
    for position, key in marks:
        if 'd' in key:
            if engaged is None:
                raise WizardAbort(f'{side} {direction}: "d" at {position} with nothing engaged')
            detent, start = engaged
            end = position - sign * increment
            ranges[detent] = (min(start, end), max(start, end))
            engaged = None
        if 'e' in key:
            if engaged is not None:
                raise WizardAbort(f'{side} {direction}: "e" at {position} while detent '
                                  f'{engaged[0]} is still engaged (mark "d" first)')
            if not expected:
                raise WizardAbort(f'{side} {direction}: more than {len(order)} engagements')
            engaged = (expected.pop(0), position)
    if engaged is not None:
        raise WizardAbort(f'{side} {direction}: detent {engaged[0]} never let go; sweep '
                          'further (--sweep-from / --sweep-to)')
    if expected:
        raise WizardAbort(f'{side} {direction}: detent(s) {", ".join(map(str, expected))} '
                          'never engaged')
    return ranges


ANSWERS = ('', 'e', 'd', 'de')


def _grid(start, end, step):
    """Positions after ``start`` up to ``end`` (both ways), ``step`` apart, ending at ``end``."""
    sign = 1 if end > start else -1
    points = list(range(start + sign * step, end, sign * step))
    return points + [end] if not points or points[-1] != end else points


def _ask_change(ask, prompt):
    key = ask(prompt).strip().lower()
    if key not in ANSWERS + ('q',):
        key = ask(f'{prompt.rstrip(": ")} (Enter, e, d, de or q): ').strip().lower()
        if key not in ANSWERS + ('q',):
            raise WizardAbort(f'unknown answer {key!r}')
    if key == 'q':
        raise WizardAbort('quit')
    return key


def _move(driver, axis, position, s):
    driver.move_to(axis, position)
    _wait_at(driver, axis, position, s.move_timeout_s)


def _coarse_pass(driver, axis, side, direction, start, end, ask, s):
    """Prompt every ``coarse_step``; return the intervals ``(before, at, answer)`` that changed."""
    changes = []
    positions = _grid(start, end, s.coarse_step)
    before = start
    for k, position in enumerate(positions, 1):
        _move(driver, axis, position, s)
        key = _ask_change(ask, f'{side} {direction} {position} (coarse {k}/{len(positions)}): ')
        if key:
            changes.append((before, position, key))
        before = position
    return changes


def _fine_pass(driver, axis, side, direction, end, changes, ask, s):
    """Travel to ``end`` again, prompting every ``increment`` only inside the
    intervals where the coarse pass saw a change; return the marks ``(position, answer)``.

    The travel is in one direction from a position below (or above) every detent, as the
    coarse pass's was, so the spring-loaded switch is in the same state at each position:
    hysteresis makes a switch approached from the other side engage elsewhere.
    """
    marks = []
    for n, (before, at, expected) in enumerate(changes, 1):
        _move(driver, axis, before, s)   # nothing changed on the way here (coarse pass)
        seen = ''
        for position in _grid(before, at, s.increment):
            _move(driver, axis, position, s)
            key = _ask_change(ask, f'{side} {direction} {position} (fine, change {n}/'
                                   f'{len(changes)}): ')
            if key:
                marks.append((position, key))
                seen += key
            if sorted(seen) == sorted(expected):
                break
        if sorted(seen) != sorted(expected):
            raise WizardAbort(f'{side} {direction}: between {before} and {at} the coarse pass '
                              f'saw "{expected}", the fine pass "{seen}"; run the wizard again')
    _move(driver, axis, end, s)
    return marks


def run_wizard(driver, side, axis, ask, say, settings=None):
    """Measure one switch; return its :class:`SwitchCalibration`.

    A coarse pass each way (a prompt every ``coarse_step``) finds the intervals where the
    switch changed; a fine pass each way then prompts every ``increment`` only inside them.
    The ranges are those a prompt at every increment would give, for about a sixth of the
    prompts at the defaults.  ``coarse_step`` must stay below the narrowest engagement
    range, or an engagement and its let-go could fall in one coarse interval unseen;
    ``coarse_step <= increment`` prompts at every increment in one pass each way.

    Parameters
    ----------
    driver : KTA290
        Connected to the stepper controller.
    side : str
        'port' or 'starboard'.
    axis : int
        Controller axis of that switch.
    ask : callable
        ``ask(prompt) -> str``: shows a prompt and returns the operator's answer (``input``).
    say : callable
        ``say(text)``: prints a line.
    settings : WizardSettings

    Raises
    ------
    WizardAbort
        The operator quit or the marks were inconsistent.
    CalibrationError
        The ranges measured are not usable (e.g. a detent's cw and ccw ranges do not
        overlap); the message names the detent.
    """
    s = settings or WizardSettings()
    if s.increment <= 0 or s.coarse_step <= 0 or s.sweep_from >= s.sweep_to:
        raise ValueError('need increment > 0, coarse_step > 0 and sweep_from < sweep_to')
    say(f'{side}: the wizard turns the switch through every speed, ahead and astern; with '
        'the relay closed the propeller WILL turn: moor the boat, keep people clear')
    answer = ask(f'Set the {side} switch at OFF by hand (stepper axis {axis}), then press '
                 'Enter (q to quit): ').strip().lower()
    if answer == 'q':
        raise WizardAbort('quit')
    driver.stop()
    driver.set_ramp(axis, s.ramp)
    driver.define_position(axis, s.start_position)
    say(f'{side}: moving to {s.sweep_from} (anticlockwise) to start the clockwise sweep')
    _move(driver, axis, s.sweep_from, s)
    answer = ask(f'{side}: at {s.sweep_from}, below every position (nothing engaged); press '
                 'Enter to start the clockwise sweep (q to quit): ').strip().lower()
    if answer == 'q':
        raise WizardAbort('quit')
    say('At each position, what changed since the last prompt: Enter = nothing, '
        'e = a position engaged, d = it let go, de = both, q = quit')
    ends = {'cw': (s.sweep_from, s.sweep_to), 'ccw': (s.sweep_to, s.sweep_from)}
    two_level = s.coarse_step > s.increment
    try:
        if two_level:
            coarse = {}
            for direction in ('cw', 'ccw'):
                coarse[direction] = _coarse_pass(driver, axis, side, direction,
                                                 *ends[direction], ask, s)
            say(f'{side}: {len(coarse["cw"]) + len(coarse["ccw"])} changes found; now in '
                f'steps of {s.increment} around each')
            marks = {direction: _fine_pass(driver, axis, side, direction, ends[direction][1],
                                           coarse[direction], ask, s)
                     for direction in ('cw', 'ccw')}
        else:
            marks = {}
            for direction in ('cw', 'ccw'):
                fine = replace(s, coarse_step=s.increment)
                changes = _coarse_pass(driver, axis, side, direction, *ends[direction],
                                       ask, fine)
                marks[direction] = [(at, key) for _, at, key in changes]
    except WizardAbort:
        driver.stop()
        raise
    sweeps = {}
    for direction, sign in (('cw', 1), ('ccw', -1)):
        order = DETENTS if direction == 'cw' else tuple(reversed(DETENTS))
        sweeps[direction] = _ranges_from_marks(marks[direction], order, direction, sign,
                                               s.increment, side)
    data = {'axis': axis, 'detents': {
        d: {'cw': list(sweeps['cw'][d]), 'ccw': list(sweeps['ccw'][d])} for d in DETENTS}}
    switch = parse_switch(side, data)
    off = switch.target(0)
    _move(driver, axis, off, s)
    for detent in DETENTS:
        r = switch.detents[detent]
        say(f'{side} detent {detent:+d}: cw {list(r.cw)} ccw {list(r.ccw)} -> target '
            f'{r.target}')
    say(f'{side}: back at off ({off})')
    return switch


def calibrate(driver, sides, out_path, ask, say, settings=None, axes=None,
              steps_per_rev=400):
    """Measure ``sides`` and write ``out_path``; the other side is kept from the old file.

    Returns
    -------
    Calibration
        What was written.
    """
    axes = axes or {'port': 1, 'starboard': 2}
    out_path = Path(out_path)
    switches = {}
    ramp = Ramp()
    if out_path.exists():
        try:
            old = load_calibration(out_path)
            switches = {side: old.switch(side) for side in SIDES}
            ramp = old.ramp
            steps_per_rev = old.steps_per_rev
        except CalibrationError as exc:
            say(f'existing {out_path} unusable ({exc}); it will be replaced')
    for side in sides:
        switches[side] = run_wizard(driver, side, axes[side], ask, say, settings)
    missing = [side for side in SIDES if side not in switches]
    if missing:
        raise WizardAbort(f'{", ".join(missing)} not calibrated and not in {out_path}: '
                          'calibrate both (--side both)')
    calibration = Calibration(steps_per_rev=steps_per_rev, port=switches['port'],
                              starboard=switches['starboard'], ramp=ramp)
    header = (f'Rotary switch calibration measured with `watercraft calibrate` on '
              f'{time.strftime("%Y-%m-%d %H:%M", time.gmtime())} UTC ({", ".join(sides)}).\n'
              'Positions in steps relative to the off position at the start of the wizard.')
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_suffix(out_path.suffix + '.tmp')
    tmp.write_text(dump_calibration(calibration, header=header))
    tmp.replace(out_path)
    say(f'wrote {out_path}')
    return calibration


def _handler(args):
    from watercraft_msgs_py.cli import CommandError

    sides = SIDES if args.side == 'both' else (args.side,)
    if not 0 < args.speed_hz <= 40000:
        raise CommandError('--speed-hz must be in (0, 40000]')
    speed = int(args.speed_hz)
    settings = WizardSettings(sweep_from=args.sweep_from, sweep_to=args.sweep_to,
                              increment=args.increment, coarse_step=args.coarse_step,
                              start_position=args.start_position,
                              ramp=Ramp(accs=max(1, speed // 2), acci=10, accf=speed))

    def ask(prompt):
        sys.stdout.write(prompt)
        sys.stdout.flush()
        line = sys.stdin.readline()
        if not line:
            raise WizardAbort('end of input')
        return line

    def say(text):
        print(text, flush=True)

    try:
        port = open_serial(args.port, args.baud,
                           write_timeout_s=max(0.5, 2.0 * args.reply_timeout))
    except Exception as exc:  # noqa: BLE001 - pyserial raises several kinds
        raise CommandError(f'cannot open {args.port}: {exc}') from None
    try:
        protocol = replace(DEFAULT_PROTOCOL, reply_timeout_s=args.reply_timeout)
        calibrate(KTA290(port, protocol=protocol), sides, args.out, ask, say, settings,
                  axes={'port': args.port_axis, 'starboard': args.starboard_axis})
    except (WizardAbort, CalibrationError, DeviceError) as exc:
        raise CommandError(f'calibration not written: {exc}') from None
    finally:
        port.close()
    return 0


def _positive_seconds(text):
    import argparse
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number of seconds: {text!r}') from None
    if not (value > 0 and value < 60):
        raise argparse.ArgumentTypeError(f'must be in (0, 60) s, got {text}')
    return value


def register(subparsers):
    parser = subparsers.add_parser(
        'calibrate', help='measure the rotary switches (interactive; writes the YAML)',
        description=plain_text(__doc__.split('\n\n')[0]))
    parser.add_argument('--port', required=True, help='serial port of the stepper controller')
    parser.add_argument('--baud', type=int, default=57600)
    parser.add_argument('--reply-timeout', type=_positive_seconds, default=0.5, metavar='S',
                        help='seconds to wait for each reply of the controller before a retry '
                             '(default 0.5: the wizard waits for a person anyway, and a busy '
                             'laptop or USB adapter may answer late; thrust_node keeps 0.1)')
    parser.add_argument('--side', choices=('port', 'starboard', 'both'), default='both')
    parser.add_argument('--out', default='config/rotary_switches.yaml',
                        help='calibration file to write (default: %(default)s)')
    parser.add_argument('--sweep-from', type=int, default=WizardSettings.sweep_from)
    parser.add_argument('--sweep-to', type=int, default=WizardSettings.sweep_to)
    parser.add_argument('--increment', type=int, default=WizardSettings.increment,
                        help='steps per prompt of the fine pass (1 for exact ranges)')
    parser.add_argument('--coarse-step', type=int, default=WizardSettings.coarse_step,
                        help='steps per prompt of the coarse pass, below the narrowest '
                        'engagement range (default: %(default)s; <= --increment: one pass)')
    parser.add_argument('--start-position', type=int, default=0,
                        help='step count of the off position at the start')
    parser.add_argument('--speed-hz', type=int, default=200,
                        help='top step rate of the sweep moves (slow, so it can be watched)')
    parser.add_argument('--port-axis', type=int, default=1)
    parser.add_argument('--starboard-axis', type=int, default=2)
    parser.set_defaults(handler=_handler)
