"""Simulated KTA-290 style stepper controller turning two spring-loaded rotary switches.

``watercraft sim steppers --link /tmp/steppers`` serves the protocol of ``core.kta290`` on a
pseudo-terminal; ``StepperSimulator`` is the same thing as a Python object for tests and
``watercraft run --sim``.

Model:

- The controller: axes 1 to 4, each with a step counter (what ``PSTT`` reports and ``POSN``
  sets; a power cycle resets it to 0), a target and the speed ramp (``ACCS`` start Hz,
  ``ACCI`` Hz added per step, ``ACCF`` top Hz): the step rate rises from ACCS by ACCI per
  step up to ACCF and falls the same way before the target.  Replies: ``!`` for an accepted
  command, ``! p1 p2 p3 p4`` for ``PSTT``, ``?`` for a malformed or refused one (``POSN``
  while moving).  Replies are paced at the baud rate.
- The switches (axis 1 port, 2 starboard): a hidden "true" calibration, different per side
  and per approach direction, with disengaged gaps between positions.  The detent engaged is
  the one whose range, for the direction the shaft last moved, holds the shaft.  The shaft
  follows the motor while powered (holding torque beats the spring); unpowered, the spring
  pulls it to the centre of the detent it is in (or nearest to).
- Faults: ``set_fault('no_reply')`` (commands are executed but not answered),
  ``set_fault('garbage')`` (replies are noise), ``unplug()`` / ``plug()`` (the cable),
  ``power_off()`` / ``power_on()`` (no answers meanwhile; the counter and ramp are lost).
"""

import random
import re
import signal
import sys
import threading
import time

from watercraft_control.core.calibration import DETENTS
from watercraft_control.core.calibration import parse_calibration
from watercraft_control.core.calibration import SIDES
from watercraft_control.sim.pty_device import PtyDevice

AXES = (1, 2, 3, 4)
SIDE_AXIS = {'port': 1, 'starboard': 2}
DEFAULT_RAMP = (200, 20, 1200)
COMMAND_RE = re.compile(r'^@([1-4]) ([A-Z]{4})(?: ([-+]?\d+))?$')


NOISE_BYTES = bytes(b for b in range(256) if bytes([b]) not in b'!?ERR+-0123456789\r\n')


def make_true_calibration(seed=0, steps_per_rev=400):
    """A plausible 'true' calibration: per side and direction ranges with gaps.

    Detent centres are about 34 steps apart (a 30 degree switch at 400 steps per turn),
    engagement ranges 9 to 13 steps wide, the clockwise range shifted 3 to 6 steps up from
    the anticlockwise one; everything jittered per side from ``seed``.
    """
    rng = random.Random(seed)
    data = {'steps_per_rev': steps_per_rev}
    for side in SIDES:
        base = -86 + rng.randint(-4, 4)
        spacing = 33 + rng.randint(0, 2)
        detents = {}
        for i, detent in enumerate(DETENTS):
            centre = base + spacing * i + rng.randint(-2, 2)
            width = rng.randint(9, 13)
            shift = rng.randint(3, 6)
            ccw_start = centre - (width + shift) // 2
            cw_start = ccw_start + shift
            detents[detent] = {'cw': [cw_start, cw_start + width],
                               'ccw': [ccw_start, ccw_start + width]}
        data[side] = {'axis': SIDE_AXIS[side], 'detents': detents}
    return parse_calibration(data)


class _Axis:
    def __init__(self, shaft=0):
        self.counter = 0          # controller's belief, steps
        self.offset = shaft       # shaft = counter + offset
        self.target = 0
        self.frequency = 0.0
        self.accs, self.acci, self.accf = DEFAULT_RAMP
        self.direction = 1        # +1 cw, -1 ccw: last motion
        self.phase_s = 0.0        # time owed to the next step

    @property
    def shaft(self):
        return self.counter + self.offset

    @property
    def moving(self):
        return self.target != self.counter


class StepperSimulator:
    """The simulated controller and switches on a :class:`PtyDevice`.

    Parameters
    ----------
    link : str, optional
        Symlink for the pty slave (what a client opens), e.g. ``/tmp/steppers``.
    baud : int
        Line speed used to pace replies (57600).
    truth : Calibration, optional
        The hidden true calibration; default :func:`make_true_calibration(seed)`.
    seed : int
    tick_s : float
        Motion integration step of the simulator thread.
    """

    def __init__(self, link=None, baud=57600, truth=None, seed=0, tick_s=0.002):
        self.truth = truth or make_true_calibration(seed)
        self._noise = random.Random(seed)     # the 'garbage' fault's bytes, repeatable
        self.baud = baud
        self.tick_s = tick_s
        self.device = PtyDevice(link=link, baud=baud)
        self._lock = threading.RLock()
        self.axes = {axis: _Axis() for axis in AXES}
        for side in SIDES:
            self.axes[SIDE_AXIS[side]].offset = self.truth.switch(side).target(0)
        self.powered = True
        # Counts power cuts and returns: a reply worked out before a cut is never sent after
        # the power is back (a real controller loses it with the power).
        self._power_epoch = 0
        self.fault = None
        self.received = []        # (monotonic time, line str) of every line received
        self._rx = b''
        self._running = False
        self._threads = []
        self._last_tick = None
        self.on_line = None       # callable(line, t) hook (benchmarks)

    # --- lifecycle -----------------------------------------------------------------------
    @property
    def port(self):
        return self.device.port

    def start(self):
        if self._running:
            return self
        self._running = True
        self._last_tick = time.monotonic()
        workers = ((self._serve, 'stepper_sim_rx'), (self._motion, 'stepper_sim_motion'))
        for target, name in workers:
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def stop(self):
        self._running = False
        for thread in self._threads:
            thread.join(2.0)
        self._threads = []
        self.device.unplug()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # --- faults --------------------------------------------------------------------------
    def set_fault(self, fault):
        """None, 'no_reply' or 'garbage'."""
        if fault not in (None, 'no_reply', 'garbage'):
            raise ValueError(f'unknown fault {fault!r}')
        self.fault = fault

    def unplug(self):
        self.device.unplug(remove_link=False)

    def plug(self):
        self.device.plug()

    def power_off(self):
        """Power cut: motion stops, no replies; the spring centres each switch in its detent."""
        with self._lock:
            self.powered = False
            self._power_epoch += 1
            for side in SIDES:
                axis = self.axes[SIDE_AXIS[side]]
                axis.target = axis.counter
                axis.frequency = 0.0
                centre = self._spring_centre(side, axis.shaft)
                axis.offset += centre - axis.shaft

    def power_on(self):
        """Power back: the counter starts at 0 wherever the shaft is; ramp at defaults."""
        with self._lock:
            for axis in self.axes.values():
                shaft = axis.shaft
                axis.counter = axis.target = 0
                axis.offset = shaft
                axis.accs, axis.acci, axis.accf = DEFAULT_RAMP
            self.powered = True
            self._power_epoch += 1

    def turn_by_hand(self, side, detent):
        """Someone turns a switch to ``detent`` (only unpowered: the motor holds it else)."""
        with self._lock:
            if self.powered:
                raise RuntimeError('the powered motor holds the shaft: power off first')
            axis = self.axes[SIDE_AXIS[side]]
            axis.offset += self.truth.switch(side).target(detent) - axis.shaft

    # --- observation ---------------------------------------------------------------------
    def shaft(self, side):
        """True shaft position of a switch, steps in the truth frame."""
        with self._lock:
            return self.axes[SIDE_AXIS[side]].shaft

    def counter(self, side):
        with self._lock:
            return self.axes[SIDE_AXIS[side]].counter

    def moving(self, side=None):
        with self._lock:
            sides = SIDES if side is None else (side,)
            return any(self.axes[SIDE_AXIS[s]].moving for s in sides)

    def engaged_detent(self, side):
        """The detent engaged on ``side`` now (-2..5), or None in a gap."""
        with self._lock:
            axis = self.axes[SIDE_AXIS[side]]
            direction = 'cw' if axis.direction > 0 else 'ccw'
            return self.truth.switch(side).engaged_detent(axis.shaft, direction)

    def received_lines(self, since_s=None):
        with self._lock:
            return [line for t, line in self.received if since_s is None or t >= since_s]

    def first_time(self, predicate, since_s):
        """Monotonic time of the first received line after ``since_s`` matching ``predicate``."""
        with self._lock:
            for t, line in self.received:
                if t >= since_s and predicate(line):
                    return t
        return None

    def time_both_commanded(self, targets, since_s):
        """When both axes had received ``AMOV`` to ``targets`` ({axis: steps}) after ``since_s``.

        Returns the monotonic time the later of the two lines arrived, or None.
        """
        times = []
        for axis, steps in targets.items():
            wanted = f'@{axis} AMOV {int(steps)}'
            t = self.first_time(lambda line, wanted=wanted: line == wanted, since_s)
            if t is None:
                return None
            times.append(t)
        return max(times)

    # --- the protocol --------------------------------------------------------------------
    def _spring_centre(self, side, shaft):
        switch = self.truth.switch(side)
        best = min(DETENTS, key=lambda d: abs(switch.target(d) - shaft))
        return switch.target(best)

    def handle_line(self, line):
        """Execute one command line (str, no terminator); return the reply text or None."""
        match = COMMAND_RE.match(line)
        if not match:
            return '?'
        axis_no, mnemonic, value = int(match.group(1)), match.group(2), match.group(3)
        value = None if value is None else int(value)
        axis = self.axes[axis_no]
        with self._lock:
            if mnemonic in ('PSTT', 'STOP'):
                if value is not None:
                    return '?'
                if mnemonic == 'PSTT':
                    return '! ' + ' '.join(str(self.axes[a].counter) for a in AXES)
                for each in self.axes.values():
                    each.target = each.counter
                    each.frequency = 0.0
                return '!'
            if value is None:
                return '?'
            if mnemonic == 'AMOV':
                axis.target = value
            elif mnemonic == 'RMOV':
                axis.target = axis.target + value
            elif mnemonic == 'POSN':
                if axis.moving:
                    return '?'
                axis.offset += axis.counter - value
                axis.counter = axis.target = value
            elif mnemonic in ('ACCS', 'ACCI', 'ACCF'):
                if not 0 < value <= 40000:
                    return '?'
                setattr(axis, mnemonic.lower(), value)
            else:
                return '?'
            return '!'

    def _reply(self, text, epoch):
        # ``epoch``: the power epoch of the line answered, taken while powered; any cut
        # since has changed it
        with self._lock:
            lost = epoch != self._power_epoch
        if lost or self.fault == 'no_reply':
            return
        if self.fault == 'garbage':
            # noise that reads as no reply the driver knows: no acknowledgement, error
            # marker or number in it (those would be answers, right or wrong)
            data = bytes(self._noise.choice(NOISE_BYTES) for _ in range(6)) + b'\r\n'
        else:
            data = text.encode('ascii') + b'\r\n'
        self.device.write_paced(data, self.baud)

    def _serve(self):
        while self._running:
            data = self.device.read(timeout=0.02)
            if not data:
                continue
            now = time.monotonic()
            self._rx += data
            while b'\n' in self._rx:
                raw, self._rx = self._rx.split(b'\n', 1)
                line = raw.rstrip(b'\r').decode('ascii', errors='replace')
                with self._lock:
                    self.received.append((now, line))
                    powered, epoch = self.powered, self._power_epoch
                if self.on_line is not None:
                    self.on_line(line, now)
                if not powered:
                    continue
                with self._lock:
                    if epoch != self._power_epoch:
                        continue          # power cut (and back) since the line came in
                    reply = self.handle_line(line)
                if reply is not None:
                    self._reply(reply, epoch)

    def _motion(self):
        while self._running:
            time.sleep(self.tick_s)
            now = time.monotonic()
            with self._lock:
                dt = now - self._last_tick
                self._last_tick = now
                if self.powered:
                    for axis in self.axes.values():
                        self._advance(axis, dt)

    @staticmethod
    def _advance(axis, dt):
        if not axis.moving:
            axis.frequency = 0.0
            axis.phase_s = 0.0
            return
        axis.phase_s += dt
        while axis.moving:
            if axis.frequency <= 0:
                axis.frequency = float(axis.accs)
            period = 1.0 / axis.frequency
            if axis.phase_s < period:
                break
            axis.phase_s -= period
            step = 1 if axis.target > axis.counter else -1
            axis.counter += step
            axis.direction = step
            remaining = abs(axis.target - axis.counter)
            # steps needed to slow down from here to accs
            braking = (axis.frequency - axis.accs) / max(axis.acci, 1)
            if remaining <= braking:
                axis.frequency = max(float(axis.accs), axis.frequency - axis.acci)
            else:
                axis.frequency = min(float(axis.accf), axis.frequency + axis.acci)
        if not axis.moving:
            axis.frequency = 0.0
            axis.phase_s = 0.0


# --- command line ----------------------------------------------------------------------------
def _run(args):
    sim = StepperSimulator(link=args.link, baud=args.baud, seed=args.seed)
    sim.start()
    print(f'stepper controller simulator on {sim.port} ({args.baud} baud); port axis 1, '
          'starboard axis 2.  Keys + Enter: n no-reply, g garbage, o ok, u unplug, '
          'l plug, p power off, P power on, q quit', flush=True)
    stop = threading.Event()
    # SIGINT and SIGTERM end it cleanly (a background job may inherit SIGINT ignored)
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())

    def keys():
        for line in sys.stdin:
            key = line.strip()
            if key == 'q':
                break
            actions = {'n': lambda: sim.set_fault('no_reply'),
                       'g': lambda: sim.set_fault('garbage'), 'o': lambda: sim.set_fault(None),
                       'u': sim.unplug, 'l': sim.plug, 'p': sim.power_off, 'P': sim.power_on}
            if key in actions:
                actions[key]()
                print(f'fault: {key}', flush=True)
        stop.set()

    if sys.stdin is not None and sys.stdin.isatty():
        threading.Thread(target=keys, daemon=True).start()
    last = None
    try:
        while not stop.wait(0.1):
            state = tuple(sim.engaged_detent(side) for side in SIDES)
            if state != last:
                last = state
                print(f'engaged: port {state[0]} starboard {state[1]} '
                      f'(shaft {sim.shaft("port")} / {sim.shaft("starboard")})', flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        sim.stop()
    return 0


def register(subparsers):
    parser = subparsers.add_parser(
        'steppers', help='simulated KTA-290 stepper controller with two rotary switches')
    parser.add_argument('--link', default='/tmp/watercraft_steppers',
                        help='symlink to create for the pty (what thrust_node opens)')
    parser.add_argument('--baud', type=int, default=57600)
    parser.add_argument('--seed', type=int, default=0,
                        help='seed of the hidden true calibration of the switches')
    parser.set_defaults(handler=_run)
