"""Detents: thrust to level, quantisation with hysteresis, slew and reverse delay."""

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import pytest

from watercraft_control.core.detents import DetentQuantiser
from watercraft_control.core.detents import DetentSlew
from watercraft_control.core.detents import quantise
from watercraft_control.core.detents import thrust_to_level


def test_levels_scale_ahead_and_astern_separately():
    assert thrust_to_level(1.0) == 5.0
    assert thrust_to_level(-1.0) == -2.0
    assert thrust_to_level(0.5) == 2.5
    assert thrust_to_level(-0.5) == -1.0
    assert thrust_to_level(3.0) == 5.0


@pytest.mark.parametrize('thrust, detent', [
    (0.0, 0), (0.09, 0), (0.2, 1), (0.4, 2), (0.6, 3), (0.8, 4), (1.0, 5),
    (-0.5, -1), (-1.0, -2), (-0.2, 0)])
def test_quantise_from_off_without_hysteresis(thrust, detent):
    assert quantise(thrust, previous=0, hysteresis=0.0) == detent


def test_hysteresis_keeps_a_hovering_command_on_its_detent():
    q = DetentQuantiser(hysteresis=0.2)
    assert q(0.6) == 3                        # level 3.0
    # hovering around the 3/4 boundary (level 3.5) does not chatter
    for thrust in (0.69, 0.71, 0.72, 0.69, 0.73, 0.70):
        assert q(thrust) == 3
    assert q(0.75) == 4                       # level 3.75 > 3.5 + 0.2
    for thrust in (0.71, 0.69, 0.67):         # level 3.55 .. 3.35: inside 4's band
        assert q(thrust) == 4
    assert q(0.65) == 3                       # level 3.25 < 4 - 0.7


def test_quantise_rejects_bad_values():
    with pytest.raises(ValueError):
        quantise(float('nan'))
    with pytest.raises(ValueError):
        quantise(0.5, hysteresis=0.5)


@settings(max_examples=300, deadline=None)
@given(st.floats(-1, 1), st.integers(-2, 5), st.floats(0, 0.45))
def test_quantise_is_within_reach_of_the_level(thrust, previous, hysteresis):
    detent = quantise(thrust, previous, hysteresis)
    assert -2 <= detent <= 5
    assert abs(detent - thrust_to_level(thrust)) <= 0.5 + hysteresis + 1e-9


def test_slew_one_detent_per_interval():
    slew = DetentSlew(detent_interval_s=0.25, reverse_delay_s=1.0)
    seen = [(t, slew.step(t, 5)) for t in [0.0, 0.1, 0.25, 0.3, 0.5, 0.75, 1.0, 1.1, 1.5]]
    assert seen == [(0.0, 1), (0.1, 1), (0.25, 2), (0.3, 2), (0.5, 3), (0.75, 4), (1.0, 5),
                    (1.1, 5), (1.5, 5)]


def test_reversal_passes_through_off_and_waits():
    slew = DetentSlew(detent_interval_s=0.1, reverse_delay_s=1.0)
    slew.step(0.0, 2)
    slew.step(0.1, 2)
    assert slew.detent == 2
    t, trace = 0.2, []
    while t < 2.0:
        trace.append((round(t, 1), slew.step(t, -2)))
        t += 0.1
    detents = [d for _, d in trace]
    assert detents[:2] == [1, 0]              # down through 1 to off
    off_at = trace[1][0]
    first_astern = next(t for t, d in trace if d < 0)
    assert first_astern == pytest.approx(off_at + 1.0)
    assert -2 in detents and detents.index(-2) == detents.index(-1) + 1


def test_same_direction_after_off_needs_no_reverse_delay():
    slew = DetentSlew(detent_interval_s=0.1, reverse_delay_s=5.0)
    slew.step(0.0, 1)
    slew.step(0.2, 0)
    assert slew.step(0.3, 1) == 1


def test_force_overrides_slew_and_starts_the_reverse_delay():
    slew = DetentSlew(detent_interval_s=0.25, reverse_delay_s=1.0)
    for t in (0.0, 0.25, 0.5):
        slew.step(t, 5)
    assert slew.detent == 3
    assert slew.force(0.51, 0) == 0
    assert slew.step(0.9, -1) == 0            # reverse delay counts from the forced stop
    assert slew.step(1.52, -1) == -1
