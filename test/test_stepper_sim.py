"""Stepper controller simulator: protocol, ramp, spring-loaded switches, faults, CLI."""

import pytest

from watercraft_control.core.calibration import DETENTS
from watercraft_control.core.calibration import Ramp
from watercraft_control.core.calibration import SIDES
from watercraft_control.core.kta290 import DeviceError
from watercraft_control.core.kta290 import KTA290
from watercraft_control.core.kta290 import open_serial
from watercraft_control.core.kta290 import ProtocolConfig
from watercraft_control.sim.stepper_sim import _Axis
from watercraft_control.sim.stepper_sim import make_true_calibration
from watercraft_control.sim.stepper_sim import StepperSimulator
from watercraft_msgs_py.testing import wait_for


@pytest.fixture
def sim():
    simulator = StepperSimulator(seed=7).start()
    yield simulator
    simulator.stop()


@pytest.fixture
def driver(sim):
    port = open_serial(sim.port)
    yield KTA290(port, ProtocolConfig(reply_timeout_s=0.1, retries=1))
    port.close()


def _settle(sim):
    wait_for(lambda: not sim.moving(), 5.0, description='motion finished')


def test_truth_differs_per_side_and_direction_with_gaps():
    truth = make_true_calibration(seed=7)
    assert truth.port.targets != truth.starboard.targets
    for switch in (truth.port, truth.starboard):
        for detent in DETENTS:
            r = switch.detents[detent]
            assert r.cw != r.ccw
        for lower, upper in zip(DETENTS, DETENTS[1:]):
            gap = range(switch.detents[lower].extent()[1] + 1, switch.detents[upper].extent()[0])
            assert len(gap) > 0
            assert all(switch.engaged_detent(p, 'cw') is None for p in gap)


def test_every_detent_engages_at_its_target_from_both_directions(sim, driver):
    truth = sim.truth
    for side in SIDES:
        switch = truth.switch(side)
        driver.set_ramp(switch.axis, Ramp(accs=2000, acci=200, accf=8000))   # quick test
        driver.define_position(switch.axis, switch.target(0))
        for detent in DETENTS:
            target = switch.target(detent)
            for approach in (-25, +25):              # from below (cw), from above (ccw)
                driver.move_to(switch.axis, target + approach)
                _settle(sim)
                driver.move_to(switch.axis, target)
                _settle(sim)
                assert sim.engaged_detent(side) == detent, (side, detent, approach)
                assert driver.read_positions()[switch.axis - 1] == target


def test_direction_matters_at_a_range_edge(sim, driver):
    switch = sim.truth.port
    driver.define_position(1, switch.target(0))
    r = switch.detents[3]
    edge = r.ccw[0]                                  # engaged from above only (cw starts later)
    assert edge < r.cw[0]
    driver.move_to(1, edge - 10)
    _settle(sim)
    driver.move_to(1, edge)
    _settle(sim)
    assert sim.engaged_detent('port') is None        # came clockwise: not yet engaged
    driver.move_to(1, edge + 20)
    _settle(sim)
    driver.move_to(1, edge)
    _settle(sim)
    assert sim.engaged_detent('port') == 3


def test_replies_and_refusals(sim):
    assert sim.handle_line('@1 PSTT') == '! 0 0 0 0'
    assert sim.handle_line('@1 ACCF 50000') == '?'
    assert sim.handle_line('@1 amov 3') == '?'
    assert sim.handle_line('@1 AMOV') == '?'
    assert sim.handle_line('@2 POSN 10') == '!'
    assert sim.counter('starboard') == 10
    sim.handle_line('@2 AMOV 400')
    assert sim.handle_line('@2 POSN 0') == '?'      # only while idle
    assert sim.handle_line('@1 STOP') == '!'
    assert not sim.moving()


def test_ramp_accelerates_and_brakes():
    axis = _Axis()
    axis.accs, axis.acci, axis.accf = 100, 100, 1000
    axis.target = 200
    dt, t, profile = 0.001, 0.0, []
    while axis.moving and t < 5.0:
        StepperSimulator._advance(axis, dt)
        t += dt
        profile.append((round(t, 3), axis.counter, axis.frequency))
    assert axis.counter == 200
    frequencies = [f for _, _, f in profile if f > 0]
    assert max(frequencies) == 1000
    # rising from ACCS by ACCI per step: 100 + 200 + ... + 900 Hz periods, then cruise
    accel_time = sum(1.0 / f for f in range(100, 1000, 100))
    cruise_steps = 200 - 2 * 9
    expected = 2 * accel_time + cruise_steps / 1000.0
    assert t == pytest.approx(expected, abs=0.01)


def test_faults_no_reply_and_garbage(sim, driver):
    sim.set_fault('no_reply')
    with pytest.raises(DeviceError, match='no reply'):
        driver.read_positions()
    sim.set_fault('garbage')
    with pytest.raises(DeviceError, match='unknown reply'):
        driver.read_positions()
    sim.set_fault(None)
    assert driver.read_positions() == (0, 0, 0, 0)
    with pytest.raises(ValueError):
        sim.set_fault('fire')


def test_garbage_never_reads_as_an_answer(sim, driver):
    # noise with a '?' or a digit in it would be an error reply or a position: not noise
    sim.set_fault('garbage')
    for _ in range(20):
        with pytest.raises(DeviceError, match='unknown reply'):
            driver.read_positions()


def test_power_loss_forgets_the_position_and_the_spring_centres_the_switch(sim, driver):
    switch = sim.truth.port
    driver.define_position(1, switch.target(0))
    gap_point = switch.detents[2].extent()[1] + 2    # just past detent 2, in the gap
    driver.move_to(1, gap_point)
    _settle(sim)
    assert sim.engaged_detent('port') is None
    sim.power_off()
    with pytest.raises(DeviceError):
        driver.read_positions()
    assert sim.shaft('port') == switch.target(2)     # the spring pulled it into detent 2
    assert sim.engaged_detent('port') == 2
    sim.power_on()
    assert driver.read_positions() == (0, 0, 0, 0)   # the count is gone


def test_a_line_taken_before_a_power_cut_is_never_answered_after_it(sim, driver):
    def cut_while_taking(line, t):
        sim.on_line = None
        sim.power_off()           # the cut lands between reading the line and answering it
        sim.power_on()
    sim.on_line = cut_while_taking
    with pytest.raises(DeviceError, match='no reply'):
        driver.command(1, 'PSTT', retries=0)
    assert driver.read_positions() == (0, 0, 0, 0)     # the next line is answered


def test_disconnect_and_reconnect(sim):
    port = open_serial(sim.port)
    driver = KTA290(port, ProtocolConfig(reply_timeout_s=0.2, retries=1))
    assert driver.read_positions() == (0, 0, 0, 0)
    sim.unplug()
    with pytest.raises(DeviceError):
        driver.read_positions()
    port.close()
    sim.plug()
    port = open_serial(sim.port)
    assert KTA290(port).read_positions() == (0, 0, 0, 0)
    port.close()


def test_cli_registers_sim_steppers():
    from watercraft_vision.tools.cli import build_parser

    args = build_parser().parse_args(['sim', 'steppers', '--link', '/tmp/x', '--seed', '3'])
    assert args.link == '/tmp/x' and args.seed == 3 and callable(args.handler)
