"""The calibration wizard, answered by a program watching the simulated switches."""

import pytest

from watercraft_control.core.calibration import CalibrationError
from watercraft_control.core.calibration import DETENTS
from watercraft_control.core.calibration import dump_calibration
from watercraft_control.core.calibration import load_calibration
from watercraft_control.core.calibration import Ramp
from watercraft_control.core.calibration import SIDES
from watercraft_control.core.kta290 import KTA290
from watercraft_control.core.kta290 import open_serial
from watercraft_control.core.kta290 import ProtocolConfig
from watercraft_control.sim.stepper_sim import make_true_calibration
from watercraft_control.sim.stepper_sim import StepperSimulator
from watercraft_control.tools.calibrate import calibrate
from watercraft_control.tools.calibrate import run_wizard
from watercraft_control.tools.calibrate import WizardAbort
from watercraft_control.tools.calibrate import WizardSettings
from watercraft_msgs_py.testing import wait_for

FAST = WizardSettings(sweep_from=-115, sweep_to=190, increment=1,
                      ramp=Ramp(accs=4000, acci=100, accf=8000))
# a prompt at every step in one pass each way (what the coarse and fine passes replace)
EVERY_STEP = WizardSettings(sweep_from=-115, sweep_to=190, increment=1, coarse_step=1,
                            ramp=FAST.ramp)


class Operator:
    """Answers the wizard's prompts as a person watching the switch would."""

    def __init__(self, sim, side):
        self.sim = sim
        self.side = side
        self.was = sim.engaged_detent(side)
        self.prompts = []

    def __call__(self, prompt):
        self.prompts.append(prompt)
        if 'press Enter' in prompt:
            self.side = 'port' if 'port' in prompt else 'starboard'
            self.was = self.sim.engaged_detent(self.side)
            return '\n'
        now = self.sim.engaged_detent(self.side)
        key = ''
        if self.was is not None and now != self.was:
            key += 'd'
        if now is not None and now != self.was:
            key += 'e'
        self.was = now
        return key + '\n'


@pytest.fixture
def sim():
    simulator = StepperSimulator(seed=11, tick_s=0.0005).start()
    yield simulator
    simulator.stop()


# The simulator is a thread of this process: on a starved machine it answers late, and
# these tests are about the wizard, not about the controller's timing.
PATIENT = ProtocolConfig(reply_timeout_s=1.0)


@pytest.fixture
def driver(sim):
    port = open_serial(sim.port, write_timeout_s=5.0)
    yield KTA290(port, protocol=PATIENT)
    port.close()


@pytest.mark.slow
def test_wizard_measures_the_hidden_truth_and_targets_engage(sim, driver, tmp_path):
    out = tmp_path / 'rotary_switches.yaml'
    said = []
    operator = Operator(sim, 'port')
    cal = calibrate(driver, SIDES, out, operator, said.append, FAST)
    assert out.exists() and load_calibration(out) == cal
    # coarse, then fine only around each change: a fraction of the 4 x 305 prompts of a
    # prompt per step, and every prompt says how far the wizard has got
    sweeps = [p for p in operator.prompts if ' cw ' in p or ' ccw ' in p]
    assert len(sweeps) < 500, len(sweeps)
    assert all('(coarse ' in p or '(fine, change ' in p for p in sweeps)
    assert any('(coarse 39/39)' in p for p in sweeps)
    assert any('wrote' in line for line in said)
    for side in SIDES:
        truth = sim.truth.switch(side)
        # the wizard's frame: 0 = where the switch stood at off when it started
        shift = truth.target(0)
        for detent in DETENTS:
            measured, true = cal.switch(side).detents[detent], truth.detents[detent]
            assert measured.cw == (true.cw[0] - shift, true.cw[1] - shift), (side, detent)
            assert measured.ccw == (true.ccw[0] - shift, true.ccw[1] - shift), (side, detent)
        assert sim.engaged_detent(side) == 0          # left at off
    # every detent of both switches engages at the calibrated target from both directions
    for side in SIDES:
        switch = cal.switch(side)
        driver.set_ramp(switch.axis, Ramp(accs=2000, acci=200, accf=8000))
        for detent in DETENTS:
            for approach in (-30, 30):
                for position in (switch.target(detent) + approach, switch.target(detent)):
                    driver.move_to(switch.axis, position)
                    wait_for(lambda: not sim.moving(), 5.0, description='motion finished')
                assert sim.engaged_detent(side) == detent, (side, detent, approach)


def test_one_side_keeps_the_other_from_the_existing_file(sim, driver, tmp_path):
    out = tmp_path / 'rotary_switches.yaml'
    out.write_text(dump_calibration(make_true_calibration(seed=99)))
    before = load_calibration(out)
    again = calibrate(driver, ('starboard',), out, Operator(sim, 'starboard'),
                      lambda text: None, FAST)
    assert again.port == before.port
    assert load_calibration(out).starboard == again.starboard
    shift = sim.truth.starboard.target(0)
    assert again.starboard.targets == {d: t - shift
                                       for d, t in sim.truth.starboard.targets.items()}


def test_quit_and_inconsistent_marks_write_nothing(sim, driver, tmp_path):
    out = tmp_path / 'rotary_switches.yaml'
    with pytest.raises(WizardAbort, match='quit'):
        calibrate(driver, SIDES, out, lambda prompt: 'q', lambda text: None, FAST)
    assert not out.exists()
    # an operator who never marks anything: detents never engaged
    with pytest.raises(WizardAbort, match=r'never engaged'):
        run_wizard(driver, 'port', 1, lambda prompt: '', lambda text: None,
                   WizardSettings(sweep_from=-20, sweep_to=20, ramp=FAST.ramp))
    assert not out.exists()


def test_non_overlapping_marks_are_refused_naming_the_detent(sim, driver):
    # an operator who reacts 12 increments late on the way back: every ccw range lands below
    # its cw range, so no position holds from both directions
    operator = Operator(sim, 'port')
    late = []

    def slow(prompt):
        answer = operator(prompt)
        if ' ccw ' not in prompt:
            return answer
        late.append(answer)
        return late.pop(0) if len(late) > 12 else '\n'

    with pytest.raises(CalibrationError, match=r'port detent -2: .*do not overlap'):
        run_wizard(driver, 'port', 1, slow, lambda text: None, EVERY_STEP)


def test_cli_registers_calibrate():
    from watercraft_vision.tools.cli import build_parser

    args = build_parser().parse_args(['calibrate', '--port', '/tmp/x', '--side', 'port'])
    assert args.side == 'port' and args.increment == 1 and callable(args.handler)


def test_cli_wizard_over_stdin_and_stdout(sim, tmp_path, monkeypatch):
    """`watercraft calibrate` itself, its prompts answered through stdin by a program."""
    import io
    import sys

    from watercraft_vision.tools.cli import main

    out = tmp_path / 'rotary_switches.yaml'
    out.write_text(dump_calibration(make_true_calibration(seed=5)))
    operator = Operator(sim, 'starboard')
    screen = io.StringIO()

    class Keyboard:
        def readline(self):
            text = screen.getvalue()
            prompt = text[text.rfind('\n') + 1:]
            return operator(prompt)

    monkeypatch.setattr(sys, 'stdout', screen)
    monkeypatch.setattr(sys, 'stdin', Keyboard())
    status = main(['calibrate', '--port', sim.port, '--side', 'starboard', '--out', str(out),
                   '--sweep-from', '-115', '--sweep-to', '190', '--speed-hz', '8000',
                   '--reply-timeout', '1'])
    monkeypatch.undo()
    assert status == 0, screen.getvalue()[-500:]
    written = load_calibration(out)
    shift = sim.truth.starboard.target(0)
    assert written.starboard.targets == {d: t - shift
                                         for d, t in sim.truth.starboard.targets.items()}
    assert 'wrote' in screen.getvalue()
    assert len(operator.prompts) < 300
