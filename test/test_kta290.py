"""KTA-290 protocol: exact bytes, reply parsing in one place, timeouts and retries, the drive."""

import time

import pytest

from watercraft_control.core.calibration import Ramp
from watercraft_control.core.kta290 import DeviceError
from watercraft_control.core.kta290 import format_command
from watercraft_control.core.kta290 import KTA290
from watercraft_control.core.kta290 import open_serial
from watercraft_control.core.kta290 import parse_reply
from watercraft_control.core.kta290 import ProtocolConfig
from watercraft_control.core.switch_drive import check_count_offset
from watercraft_control.core.switch_drive import DEFAULT_COUNT_OFFSET_STEPS
from watercraft_control.core.switch_drive import SwitchDrive
from watercraft_control.core.switch_drive import to_wire
from watercraft_control.core.switch_drive import UntrustedCount
from watercraft_control.core.thrust_logic import ThrustConfig
from watercraft_control.core.thrust_logic import ThrustController
from watercraft_control.sim.stepper_sim import make_true_calibration
from watercraft_control.sim.stepper_sim import SIDE_AXIS
from watercraft_control.sim.stepper_sim import StepperSimulator
from watercraft_msgs_py.testing import wait_for


def wire(steps):
    """The count on the wire for calibrated ``steps`` (the drive's default offset added)."""
    return to_wire(steps, DEFAULT_COUNT_OFFSET_STEPS)


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class FakePort:
    """A pyserial-like port answering each written line from ``answer(line) -> bytes``."""

    def __init__(self, answer, clock):
        self.answer = answer
        self.clock = clock
        self.written = []
        self.pending = b''

    def write(self, data):
        self.written.append(data)
        self.pending += self.answer(data) or b''

    def read(self, n):
        if not self.pending:
            self.clock.t += 0.01          # a read with nothing to read waits its timeout
            return b''
        data, self.pending = self.pending[:n], self.pending[n:]
        return data

    def reset_input_buffer(self):
        self.pending = b''


@pytest.mark.parametrize('args, expected', [
    ((1, 'AMOV', 120), b'@1 AMOV 120\r\n'),
    ((2, 'amov', -94), b'@2 AMOV -94\r\n'),
    ((1, 'POSN', 0), b'@1 POSN 0\r\n'),
    ((1, 'PSTT'), b'@1 PSTT\r\n'),
    ((1, 'STOP'), b'@1 STOP\r\n'),
    ((4, 'ACCF', 40000), b'@4 ACCF 40000\r\n'),
])
def test_format_command_exact_bytes(args, expected):
    assert format_command(*args) == expected


@pytest.mark.parametrize('args', [
    (0, 'AMOV', 1), (5, 'AMOV', 1), (1, 'JUMP', 1), (1, 'AMOV'), (1, 'PSTT', 3),
    (1, 'AMOV', 1.5), (True, 'AMOV', 1)])
def test_format_command_refuses(args):
    with pytest.raises(ValueError):
        format_command(*args)


def test_parse_reply_default_assumptions():
    assert parse_reply(b'!\r\n').kind == 'ack'
    assert parse_reply(b'@1 AMOV 120 !').kind == 'ack'
    assert parse_reply(b'?').kind == 'error'
    assert parse_reply(b'').kind == 'unknown'
    assert parse_reply(b'#$%').kind == 'unknown'
    reply = parse_reply(b'! 12 -40 0 7', 'PSTT')
    assert reply.kind == 'ack' and reply.positions == (12, -40, 0, 7)
    assert parse_reply(b'! 12 -40', 'PSTT').kind == 'unknown'


def test_parse_reply_is_configurable():
    protocol = ProtocolConfig(ack_pattern=r'^OK', error_pattern=r'^NAK',
                              position_pattern=r'P\d=([-+]?\d+)', axis_count=2)
    assert parse_reply('OK', protocol=protocol).kind == 'ack'
    assert parse_reply('!', protocol=protocol).kind == 'unknown'
    assert parse_reply('NAK 3', protocol=protocol).kind == 'error'
    assert parse_reply('OK P1=5 P2=-6', 'PSTT', protocol).positions == (5, -6)
    assert format_command(2, 'STOP', protocol=protocol) == b'@2 STOP\r\n'


def test_driver_sends_and_accepts():
    clock = FakeClock()
    port = FakePort(lambda line: b'! 1 2 3 4\r\n' if b'PSTT' in line else b'!\r\n', clock)
    driver = KTA290(port, clock=clock)
    driver.set_ramp(1, Ramp(accs=100, acci=5, accf=900))
    driver.define_position(2, -15)
    driver.move_to(1, 33)
    assert driver.read_positions() == (1, 2, 3, 4)
    driver.stop()
    assert b''.join(port.written) == (b'@1 ACCS 100\r\n@1 ACCI 5\r\n@1 ACCF 900\r\n'
                                      b'@2 POSN -15\r\n@1 AMOV 33\r\n@1 PSTT\r\n@1 STOP\r\n')


def test_driver_never_hangs_on_a_silent_device():
    clock = FakeClock()
    port = FakePort(lambda line: b'', clock)
    driver = KTA290(port, ProtocolConfig(reply_timeout_s=0.1, retries=2), clock=clock)
    with pytest.raises(DeviceError, match=r'@1 AMOV 5: no reply after 3 attempt'):
        driver.move_to(1, 5)
    assert port.written == [b'@1 AMOV 5\r\n'] * 3
    assert clock.t == pytest.approx(0.3, abs=0.02)


def test_driver_retries_after_garbage_and_error_replies():
    clock = FakeClock()
    replies = iter([b'\xff\x00zz\r\n', b'?\r\n', b'!\r\n'])
    port = FakePort(lambda line: next(replies), clock)
    driver = KTA290(port, clock=clock)
    driver.move_to(2, 7)
    assert port.written == [b'@2 AMOV 7\r\n'] * 3
    assert driver.garbage_lines == 2 and driver.retries_used == 2


def test_driver_abandons_retries_when_aborted():
    clock = FakeClock()
    port = FakePort(lambda line: b'', clock)
    driver = KTA290(port, clock=clock, abort=lambda: True)
    with pytest.raises(DeviceError):
        driver.read_positions()
    assert len(port.written) == 1


def test_port_failure_is_a_device_error():
    class Broken:
        def write(self, data):
            raise OSError('gone')

        def read(self, n):
            raise OSError('gone')

    with pytest.raises(DeviceError, match='write failed'):
        KTA290(Broken()).stop()


def _expected_setup(cal):
    lines = ['@1 STOP']
    for axis in (1, 2):
        lines += [f'@{axis} ACCS {cal.ramp.accs}', f'@{axis} ACCI {cal.ramp.acci}',
                  f'@{axis} ACCF {cal.ramp.accf}']
    p, s = cal.port.target(0), cal.starboard.target(0)
    lines += [f'@1 POSN {wire(p)}', f'@2 POSN {wire(s)}', f'@1 AMOV {wire(p)}',
              f'@2 AMOV {wire(s)}']
    return lines


def test_scripted_sequence_gives_the_exact_byte_stream():
    """ThrustController + drive over the simulator's pty, a fake clock: the exact lines."""
    clock = FakeClock()
    with StepperSimulator(seed=3) as sim:
        cal = sim.truth
        port = open_serial(sim.port)
        sent = []
        drive = SwitchDrive(lambda: port, cal, poll_interval_s=0.5, clock=clock,
                            on_wire=lambda data, t: sent.append(data))
        driver = drive.make_driver(port, clock=time.monotonic)   # real reply timeouts
        controller = ThrustController(ThrustConfig(detent_interval_s=0.1, reverse_delay_s=0.3,
                                                   cmd_timeout_s=0.5, kill_timeout_s=1.0,
                                                   neutral_hold_s=0.0))
        script = [  # (time, kill state or None, command or None)
            (0.0, False, None), (0.05, None, (0.0, 0.0)), (0.1, None, (0.4, 0.2)),
            (0.2, None, (0.4, 0.2)),
            (0.3, None, (0.4, 0.2)), (0.4, None, (-1.0, 0.2)), (0.5, None, (-1.0, 0.2)),
            (0.6, None, (-1.0, 0.2)), (0.8, None, (-1.0, 0.2)), (0.9, None, (-1.0, 0.2)),
            (1.0, True, (-1.0, 0.2)), (1.1, None, (1.0, 1.0)), (1.2, False, None),
            (1.25, None, (0.0, 0.0)), (1.3, None, (0.2, 0.2))]
        seen = []
        drive.cycle(driver)                          # set-up; poll due at 0.0
        for t, kill, command in script:
            clock.t = t
            if kill is not None:
                controller.on_kill_state(t, kill)
            if command is not None:
                controller.on_command(t, *command)
            detents = controller.update(t)
            seen.append(detents)
            if kill:
                drive.stop_now()
            else:
                drive.command(*detents)
            drive.cycle(driver)
        port.close()

    def p(detent):
        return wire(cal.port.target(detent))

    def s(detent):
        return wire(cal.starboard.target(detent))
    assert seen == [(0, 0), (0, 0), (1, 1), (2, 1), (2, 1), (1, 1), (0, 1), (0, 1), (-1, 1),
                    (-2, 1), (0, 0), (0, 0), (0, 0), (0, 0), (1, 1)]
    expected = _expected_setup(cal) + [
        '@1 PSTT',                                              # 0.0: first poll
        f'@1 AMOV {p(1)}', f'@2 AMOV {s(1)}',                   # 0.1
        f'@1 AMOV {p(2)}',                                      # 0.2
        f'@1 AMOV {p(1)}',                                      # 0.4: reversing via 1
        f'@1 AMOV {p(0)}', '@1 PSTT',                           # 0.5: off; poll due
        f'@1 AMOV {p(-1)}',                                     # 0.8: reverse delay over
        f'@1 AMOV {p(-2)}',                                     # 0.9
        '@1 STOP', f'@1 AMOV {p(0)}', f'@2 AMOV {s(0)}',        # 1.0: kill, overriding
        '@1 PSTT',                                              #      the slew; poll due
        f'@1 AMOV {p(1)}', f'@2 AMOV {s(1)}']                   # 1.3: fresh command
    assert [line.decode().strip() for line in sent] == expected
    assert sim.received_lines() == expected


def test_drive_reports_a_lost_controller_and_recovers():
    states = []
    with StepperSimulator(seed=1) as sim:
        drive = reconnecting_drive(sim, lambda state, message: states.append((state, message)))
        drive.start()
        try:
            wait_for(lambda: drive.ready, 3.0, description='drive ready')
            drive.command(3, 2)
            wait_for(lambda: (sim.engaged_detent('port'), sim.engaged_detent('starboard'))
                     == (3, 2) and not sim.moving(), 3.0, description='at 3 / 2')
            sim.set_fault('no_reply')
            wait_for(lambda: drive.state == 'failed', 3.0, description='failure reported')
            assert 'no reply' in drive.message
            sim.set_fault(None)
            wait_for(lambda: drive.ready and not sim.moving(), 3.0, description='recovered')
            # safe state after the reconnection: both at off, positions kept
            assert (sim.engaged_detent('port'), sim.engaged_detent('starboard')) == (0, 0)
            drive.command(-2, 5)
            wait_for(lambda: (sim.engaged_detent('port'), sim.engaged_detent('starboard'))
                     == (-2, 5) and not sim.moving(), 3.0, description='at -2 / 5')
            sim.unplug()
            wait_for(lambda: drive.state == 'failed', 3.0, description='unplug reported')
            sim.plug()
            wait_for(lambda: drive.ready and not sim.moving(), 5.0, description='replugged')
            assert (sim.engaged_detent('port'), sim.engaged_detent('starboard')) == (0, 0)
            assert drive.failures >= 2 and drive.connects >= 2
        finally:
            drive.close()
    assert [s for s, _ in states].count('ready') >= 3


def test_a_link_lost_mid_move_keeps_the_controllers_count():
    """The set-up's STOP cuts a move short; the count (PSTT), not the target, is the truth.

    Redefining the position at the commanded target after a lost link (as at a power cycle)
    would leave the count off by the unfinished part of the move, and later detents would
    miss their engagement ranges.
    """
    with StepperSimulator(seed=2) as sim:
        drive = reconnecting_drive(sim)
        drive.start()
        try:
            wait_for(lambda: drive.ready, 3.0, description='drive ready')
            drive.command(-2, 5)
            wait_for(lambda: sim.moving(), 3.0, description='moving')
            since = time.monotonic()
            sim.unplug()             # the link goes while both axes are on their way
            wait_for(lambda: drive.state == 'failed', 3.0, description='unplug reported')
            sim.plug()
            wait_for(lambda: drive.ready and not sim.moving(), 5.0, description='replugged')
            assert not any('POSN' in line for line in sim.received_lines(since)), \
                'a lost link must not redefine the positions'
            assert (sim.engaged_detent('port'), sim.engaged_detent('starboard')) == (0, 0)
            drive.command(-2, 5)
            wait_for(lambda: (sim.engaged_detent('port'), sim.engaged_detent('starboard'))
                     == (-2, 5) and not sim.moving(), 5.0, description='at -2 / 5 again')
            # and a power cycle still redefines them (the controller forgot its count)
            since = time.monotonic()
            drive.reestablish()
            wait_for(lambda: any('POSN' in line for line in sim.received_lines(since)), 3.0,
                     description='POSN after reestablish')
        finally:
            drive.close()


def engaged(sim):
    return sim.engaged_detent('port'), sim.engaged_detent('starboard')


def reconnecting_drive(sim, on_state=None):
    """A drive on ``sim`` that polls, gives up on silence and reconnects quickly."""
    return SwitchDrive(lambda: open_serial(sim.port), sim.truth, poll_interval_s=0.05,
                       reconnect_min_s=0.05, reconnect_max_s=0.2,
                       protocol=ProtocolConfig(reply_timeout_s=0.15, retries=2),
                       on_state=on_state)


def drives_to(drive, sim, port, starboard):
    """Command these detents and wait until both switches rest engaged in them."""
    drive.command(port, starboard)
    wait_for(lambda: engaged(sim) == (port, starboard) and not sim.moving(), 5.0,
             description=f'at {port} / {starboard}')


def drive_to_3_2(drive, sim):
    """Start ``drive`` and bring both switches to detents 3 / 2."""
    drive.start()
    wait_for(lambda: drive.ready, 3.0, description='drive ready')
    drive.command(3, 2)
    wait_for(lambda: engaged(sim) == (3, 2) and not sim.moving(), 5.0,
             description='at 3 / 2')


def test_a_target_set_while_the_drive_re_establishes_itself_is_reached():
    """Level, not edge: a target given during the set-up is not overwritten by its off."""
    with StepperSimulator(seed=1) as sim:
        cal = sim.truth
        drive = SwitchDrive(lambda: open_serial(sim.port), cal, poll_interval_s=0.05)
        during_setup, armed = [], []

        def on_wire(data, t):
            # the race, provoked: the newest target arrives while the set-up is under way
            if armed and data.startswith(b'@1 POSN') and not during_setup:
                during_setup.append(t)
                drive.command(3, 2)
        drive.on_wire = on_wire
        drive.start()
        try:
            wait_for(lambda: drive.ready, 3.0, description='drive ready')
            armed.append(True)
            drive.reestablish()                    # a second set-up, racing the command
            wait_for(lambda: during_setup, 3.0, description='target set during the set-up')
            wait_for(lambda: engaged(sim) == (3, 2) and not sim.moving(), 5.0,
                     description='at the latest target 3 / 2')
            assert drive.ready
        finally:
            drive.close()


def test_a_command_from_before_a_reconnection_means_off():
    with StepperSimulator(seed=1) as sim:
        drive = SwitchDrive(lambda: open_serial(sim.port), sim.truth, poll_interval_s=0.05)
        drive.start()
        try:
            wait_for(lambda: drive.ready, 3.0, description='drive ready')
            epoch = drive.epoch
            drive.command(2, 2, epoch=epoch)
            wait_for(lambda: engaged(sim) == (2, 2) and not sim.moving(), 5.0,
                     description='at 2 / 2')
            drive.reestablish()
            wait_for(lambda: drive.ready and drive.epoch == epoch + 1, 3.0,
                     description='ready again')
            drive.command(4, 4, epoch=epoch)       # decided before the reconnection
            assert drive.stale_commands == 1
            drive.command(1, 1, epoch=epoch + 1)
            wait_for(lambda: engaged(sim) == (1, 1) and not sim.moving(), 5.0,
                     description='at 1 / 1')
        finally:
            drive.close()


def _amov_away_from_off(sim, cal, since):
    off = {f'@{cal.switch(s).axis} AMOV {wire(cal.switch(s).target(0))}'
           for s in ('port', 'starboard')}
    return [line for line in sim.received_lines(since)
            if 'AMOV' in line and line not in off]


@pytest.mark.parametrize('blip', [False, True])
def test_a_controller_reset_without_the_relay_is_detected_and_never_driven_from(blip):
    """Power cycle of the controller alone: count 0 where the drive left 3 / 2 (or a jump).

    ``blip``: power back before the drive noticed the silence (the next poll sees a jump);
    otherwise the link is lost first and the reconnection finds the count.
    """
    states = []
    with StepperSimulator(seed=2) as sim:
        cal = sim.truth
        drive = reconnecting_drive(sim, lambda state, message: states.append(state))
        try:
            drive_to_3_2(drive, sim)
            sim.power_off()
            if not blip:
                wait_for(lambda: drive.state == 'failed', 3.0, description='lost')
            since = time.monotonic()
            sim.power_on()                          # the count restarts at 0 at 3 / 2
            wait_for(lambda: drive.state == 'untrusted', 10.0, description='reset detected')
            assert 'controller count 0' in drive.message and 'not driving' in drive.message
            drive.command(1, 1)                     # nobody may drive from that count
            drive.stop_now()
            wait_for(lambda: any(line.endswith('STOP') for line in sim.received_lines(since)),
                     3.0, description='STOP still sent')
            assert _amov_away_from_off(sim, cal, since) == []
            assert not any('AMOV' in line for line in sim.received_lines(since))
            assert engaged(sim) == (3, 2)           # left where it was, not driven anywhere
            # the documented procedure: relay open, both switches to off, then switches_at_off
            sim.power_off()
            sim.turn_by_hand('port', 0)
            sim.turn_by_hand('starboard', 0)
            sim.power_on()
            drive.switches_at_off()
            wait_for(lambda: drive.ready and not sim.moving(), 5.0, description='ready')
            assert sim.counter('port') == wire(cal.port.target(0))
            drives_to(drive, sim, 2, 5)            # the detents engage where they should
        finally:
            drive.close()
    assert 'untrusted' in states


def on_first_poll(sim, action):
    """Call ``action()`` when the simulator receives its first PSTT from now on.

    Returns the list that then holds that line's arrival time (empty until then).
    """
    seen = []

    def on_line(line, t):
        if line.endswith('PSTT') and not seen:
            seen.append(t)
            action()
    sim.on_line = on_line
    return seen


def _untrusted_after_a_reset(drive, sim):
    """The controller alone power-cycled at 3 / 2: the drive distrusts its count."""
    drive_to_3_2(drive, sim)
    sim.power_off()
    wait_for(lambda: drive.state == 'failed', 3.0, description='lost')
    sim.power_on()
    wait_for(lambda: drive.state == 'untrusted', 10.0, description='reset detected')


def _killed_at_off(drive, sim):
    """Bring the switches to 3 / 2, then kill: both back at off (the relay may open)."""
    drive_to_3_2(drive, sim)
    drive.stop_now()
    wait_for(lambda: engaged(sim) == (0, 0) and not sim.moving(), 5.0, description='at off')


def test_a_controller_back_before_the_relay_closes_is_set_up_when_it_closes():
    """The relay cycle's race: the controller answers again (count reset) before the
    relay's closing reaches the drive, which first distrusts the count.  That distrust is
    the cut's: the reestablish that follows defines the positions and the drive moves."""
    with StepperSimulator(seed=2) as sim:
        cal = sim.truth
        drive = reconnecting_drive(sim)
        try:
            _killed_at_off(drive, sim)
            drive.power_cut()
            sim.power_off()
            wait_for(lambda: drive.state == 'failed', 3.0, description='lost')
            sim.power_on()                          # back, counting from 0
            wait_for(lambda: drive.state == 'untrusted', 10.0, description='count seen')
            assert 'relay is open' in drive.message
            since = time.monotonic()
            drive.reestablish()                     # the relay's closing arrives
            wait_for(lambda: drive.ready and not sim.moving(), 5.0, description='ready')
            assert any('POSN' in line for line in sim.received_lines(since))
            assert sim.counter('port') == wire(cal.port.target(0))
            drives_to(drive, sim, 2, 5)
        finally:
            drive.close()


def test_a_count_distrusted_before_the_relay_opened_still_needs_the_switches_at_off():
    with StepperSimulator(seed=2) as sim:
        cal = sim.truth
        drive = reconnecting_drive(sim)
        try:
            _untrusted_after_a_reset(drive, sim)
            since = time.monotonic()
            drive.power_cut()                       # a relay cycle does not explain it
            sim.power_off()
            sim.power_on()
            drive.reestablish()
            drive.command(1, 1)
            time.sleep(0.5)
            assert drive.state == 'untrusted'
            assert not any('AMOV' in line or 'POSN' in line
                           for line in sim.received_lines(since))
            assert engaged(sim) == (3, 2)
            drive.switches_at_off()                 # not at off really: the test only
            wait_for(lambda: drive.ready, 5.0, description='ready')  # checks the way out
            assert any('POSN' in line for line in sim.received_lines(since))
            assert sim.counter('port') == wire(cal.port.target(0))
        finally:
            drive.close()


def test_a_link_lost_while_the_count_is_distrusted_never_moves_from_it():
    """The reconnection after a lost link (seen by a kill's STOP: a distrusted drive does not
    poll) would read the count again; from a distrusted one, with no range left to check it
    against, it must not set up and move to off."""
    states = []
    with StepperSimulator(seed=2) as sim:
        drive = reconnecting_drive(sim, lambda state, message: states.append(state))
        try:
            _untrusted_after_a_reset(drive, sim)
            message = drive.message
            since = time.monotonic()
            sim.unplug()
            drive.stop_now()                        # a kill: its STOP finds the link gone
            wait_for(lambda: drive.state == 'failed', 3.0, description='unplug seen')
            del states[:]
            sim.plug()
            wait_for(lambda: drive.state == 'untrusted', 5.0, description='untrusted again')
            drive.command(1, 1)
            time.sleep(0.5)
            assert drive.state == 'untrusted' and drive.message == message
            assert 'ready' not in states
            assert not any('AMOV' in line or 'POSN' in line
                           for line in sim.received_lines(since))
            assert engaged(sim) == (3, 2)
        finally:
            drive.close()


def test_a_reestablish_while_the_set_up_reads_the_count_defines_the_positions():
    """The relay's closing lands while a reconnection's set-up reads the (reset) count:
    it is not lost, and the count it explains is not distrusted."""
    with StepperSimulator(seed=2) as sim:
        drive = reconnecting_drive(sim)
        try:
            drive_to_3_2(drive, sim)
            sim.power_off()
            wait_for(lambda: drive.state == 'failed', 3.0, description='lost')
            read = on_first_poll(sim, drive.reestablish)
            since = time.monotonic()
            sim.power_on()
            wait_for(lambda: read, 10.0, description='count read')
            wait_for(lambda: drive.ready and not sim.moving(), 5.0, description='ready')
            assert any('POSN' in line for line in sim.received_lines(since))
            drives_to(drive, sim, 2, 5)
        finally:
            sim.on_line = None
            drive.close()


def test_a_second_relay_cycle_during_the_defining_set_up_defines_the_positions_again():
    """Two relay cycles in a row: the second lands while the set-up of the first defines
    the positions, after the port axis's POSN.  The port count is then reset again: the
    set-up must define it again before moving, not move "to off" from the reset count
    (25 turns away on the wire) nor end distrusted."""
    with StepperSimulator(seed=2) as sim:
        cal = sim.truth
        drive = reconnecting_drive(sim)
        try:
            _killed_at_off(drive, sim)
            cycled = []

            def second_cycle(line, t):
                # the starboard POSN arrives: the power goes and comes back before it is
                # answered (lost with the power), the port axis's count with it
                if ' POSN ' in line and line.startswith('@2') and not cycled:
                    cycled.append(t)
                    drive.power_cut()
                    sim.power_off()
                    sim.power_on()
                    drive.reestablish()
            drive.power_cut()
            sim.power_off()
            sim.power_on()
            since = time.monotonic()
            sim.on_line = second_cycle
            drive.reestablish()
            wait_for(lambda: cycled, 5.0, description='the second cycle')
            wait_for(lambda: drive.ready and not sim.moving(), 5.0, description='ready')
            time.sleep(0.3)                         # polls: a reset count would show
            assert drive.state == 'ready', (drive.state, drive.message)
            assert sim.counter('port') == wire(cal.port.target(0))
            assert engaged(sim) == (0, 0)
            posn = [line for line in sim.received_lines(since) if 'POSN' in line]
            assert len(posn) >= 3, posn             # both axes defined again after the cut
            drives_to(drive, sim, 2, 5)
        finally:
            sim.on_line = None
            drive.close()


def test_a_reply_from_before_a_reset_answering_late_is_not_trusted():
    """A position reply worked out before the power cut reaches the drive after it.

    A late answer (a USB adapter's buffer, a starved process) to the last poll before the
    cut says 3 / 2 where the reset controller now counts 0: the reconnection must not take
    it for the count, and must not drive from 0.
    """
    states = []
    with StepperSimulator(seed=2) as sim:
        drive = reconnecting_drive(sim, lambda state, message: states.append(state))
        try:
            drive_to_3_2(drive, sim)
            before = sim.handle_line('@1 PSTT')           # the reply it gives at 3 / 2
            sim.power_off()
            wait_for(lambda: drive.state == 'failed', 3.0, description='lost')
            late = on_first_poll(sim, lambda: sim.device.write_paced(before.encode() + b'\r\n'))
            since = time.monotonic()
            sim.power_on()                          # the count restarts at 0 at 3 / 2
            wait_for(lambda: drive.state in ('untrusted', 'ready'), 10.0,
                     description='reconnected')
            assert late, 'the late reply was never sent'
            assert drive.state == 'untrusted' and 'controller count 0' in drive.message
            assert not any('AMOV' in line for line in sim.received_lines(since))
        finally:
            sim.on_line = None
            drive.close()
    assert 'ready' not in states[states.index('failed'):]


def _sim_port(sim, clock):
    """A port answered at once by ``sim.handle_line``.

    The simulator's threads are not started: nothing moves unless the test turns it.
    """
    def answer(line):
        if not sim.powered:
            return b''
        return (sim.handle_line(line.decode('ascii').strip()) + '\r\n').encode('ascii')
    return FakePort(answer, clock)


def _turn(sim, side, steps):
    """The motor of ``side`` makes ``steps`` steps of the move it was given."""
    with sim._lock:
        axis = sim.axes[SIDE_AXIS[side]]
        axis.counter += steps if axis.target > axis.counter else -steps


def test_a_reset_polled_mid_move_through_0_is_not_trusted():
    """A reset within one poll of a move through 0 is still caught.

    Off (-15 steps, seed 0) to 3 (+89 port): the last poll came at -10, so a reset
    controller's count 0, taken as calibrated steps, would lie inside the span the axis can
    have moved over.  Deterministic: the simulator answers in the caller's thread and moves
    only when turned.
    """
    clock = FakeClock()
    sim = StepperSimulator(seed=0)
    try:
        cal = sim.truth
        port = _sim_port(sim, clock)
        drive = SwitchDrive(lambda: port, cal, poll_interval_s=0.2, clock=clock)
        driver = drive.make_driver(port)
        drive.cycle(driver)                          # set-up: positions defined at off
        assert drive.ready
        drive.command(3, 3)
        drive.cycle(driver)                          # both moves sent; first poll, at off
        _turn(sim, 'port', 5)
        _turn(sim, 'starboard', 5)
        clock.t += 0.2
        drive.cycle(driver)                          # polled mid-move, below 0
        for side in ('port', 'starboard'):
            switch = cal.switch(side)
            assert drive.positions[side] == switch.target(0) + 5 < 0 < switch.target(3)
            assert sim.counter(side) == wire(switch.target(0) + 5)
        sim.power_off()                              # the controller alone, within a poll
        sim.power_on()
        clock.t += 0.2
        written = len(port.written)
        with pytest.raises(UntrustedCount, match=r'^port count .*controller count 0\)'):
            drive.cycle(driver)
        assert port.written[written:] == [b'@1 PSTT\r\n']    # no move from that count
    finally:
        sim.stop()


def test_the_count_offset_must_clear_the_calibration():
    cal = make_true_calibration(0)
    assert check_count_offset(DEFAULT_COUNT_OFFSET_STEPS, cal) == DEFAULT_COUNT_OFFSET_STEPS
    assert check_count_offset(-DEFAULT_COUNT_OFFSET_STEPS, cal) == -DEFAULT_COUNT_OFFSET_STEPS
    for bad in (0, 100, -400, 32700, True, 10000.0, '10000'):
        with pytest.raises(ValueError, match='count_offset_steps'):
            check_count_offset(bad, cal)
    with pytest.raises(ValueError, match='too small'):
        SwitchDrive(lambda: None, cal, count_offset_steps=0)
