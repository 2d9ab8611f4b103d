"""Skid-steer mixer: ArduPilot's worked cases (REP 103 signs) and its laws, by hypothesis."""

import math

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import pytest

from watercraft_control.core.mixer import CommandOutOfRange
from watercraft_control.core.mixer import mix_skid_steer
from watercraft_control.core.mixer import twist_to_throttle_steering

unit = st.floats(-1.0, 1.0, allow_nan=False)
mixes = st.floats(0.0, 1.0, allow_nan=False)
asymmetries = st.floats(1.0, 4.0, allow_nan=False)


def test_ardupilot_example_throttle_and_right_turn_fair_mix():
    # ArduPilot: throttle 0.8, steering 0.6 right, MOT_STR_THR_MIX 0.5 -> left 1.00, right
    # 0.14.  Right turn is negative steering in REP 103; the port motor is the fast one.
    result = mix_skid_steer(0.8, -0.6, steering_throttle_mix=0.5, thrust_asymmetry=1.0)
    assert result.port == pytest.approx(1.0)
    assert result.starboard == pytest.approx(0.142857, abs=1e-5)
    assert round(result.starboard, 2) == 0.14
    assert result.steering_limited and result.throttle_limited


def test_ardupilot_example_pivot_with_asymmetry():
    # Pivot turn right with MOT_THST_ASYM 2.5: the astern motor reaches full astern while
    # the ahead motor only gives 0.40 (the same thrust, astern being 2.5 times weaker).
    result = mix_skid_steer(0.0, -1.0, steering_throttle_mix=0.5, thrust_asymmetry=2.5)
    assert result.port == pytest.approx(0.40)
    assert result.starboard == pytest.approx(-1.00)
    left = mix_skid_steer(0.0, 1.0, steering_throttle_mix=0.5, thrust_asymmetry=2.5)
    assert (left.port, left.starboard) == pytest.approx((-1.0, 0.4))


def test_steering_priority_and_throttle_priority_on_the_same_input():
    steer_first = mix_skid_steer(0.8, -0.6, steering_throttle_mix=1.0)
    assert (steer_first.port, steer_first.starboard) == pytest.approx((1.0, -0.2))
    throttle_first = mix_skid_steer(0.8, -0.6, steering_throttle_mix=0.0)
    assert (throttle_first.port, throttle_first.starboard) == pytest.approx((1.0, 0.6))


def test_no_saturation_is_plain_sum_and_left_turn_speeds_starboard():
    result = mix_skid_steer(0.4, 0.2)
    assert (result.port, result.starboard) == pytest.approx((0.2, 0.6))
    assert not result.steering_limited and not result.throttle_limited


def test_twist_scaling_and_clipping():
    assert twist_to_throttle_steering(0.75, 0.3, 1.5, 0.6) == pytest.approx((0.5, 0.5))
    assert twist_to_throttle_steering(9.0, -9.0, 1.5, 0.6) == (1.0, -1.0)
    with pytest.raises(ValueError):
        twist_to_throttle_steering(math.nan, 0.0, 1.5, 0.6)
    with pytest.raises(ValueError):
        twist_to_throttle_steering(0.0, 0.0, 0.0, 0.6)


def test_commands_far_beyond_the_maxima_are_refused_not_saturated():
    # up to the refusal ratio a command saturates; beyond it (1e308 m/s) it is refused
    assert twist_to_throttle_steering(2.2, 0.0, 1.5, 0.6, refuse_ratio=1.5) == (1.0, 0.0)
    assert twist_to_throttle_steering(0.0, -0.85, 1.5, 0.6, refuse_ratio=1.5) == (0.0, -1.0)
    for linear_x, angular_z in ((1e308, 0.0), (-2.3, 0.0), (0.0, 0.91)):
        with pytest.raises(CommandOutOfRange, match='beyond 1.5 x'):
            twist_to_throttle_steering(linear_x, angular_z, 1.5, 0.6, refuse_ratio=1.5)
    with pytest.raises(ValueError, match='refuse_ratio'):
        twist_to_throttle_steering(0.0, 0.0, 1.5, 0.6, refuse_ratio=0.5)


def test_non_finite_input_raises():
    with pytest.raises(ValueError):
        mix_skid_steer(math.inf, 0.0)


@settings(max_examples=300, deadline=None)
@given(unit, unit, mixes, asymmetries)
def test_outputs_in_range(throttle, steering, mix, asymmetry):
    result = mix_skid_steer(throttle, steering, mix, asymmetry)
    assert -1.0 <= result.port <= 1.0
    assert -1.0 <= result.starboard <= 1.0


@settings(max_examples=300, deadline=None)
@given(unit, unit, mixes, asymmetries)
def test_symmetric_mirror_turn_swaps_sides(throttle, steering, mix, asymmetry):
    right = mix_skid_steer(throttle, steering, mix, asymmetry)
    left = mix_skid_steer(throttle, -steering, mix, asymmetry)
    assert left.port == pytest.approx(right.starboard, abs=1e-9)
    assert left.starboard == pytest.approx(right.port, abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(unit, unit, unit, mixes, asymmetries)
def test_monotone_in_throttle(t1, t2, steering, mix, asymmetry):
    low, high = sorted((t1, t2))
    a = mix_skid_steer(low, steering, mix, asymmetry)
    b = mix_skid_steer(high, steering, mix, asymmetry)
    assert b.port >= a.port - 1e-9
    assert b.starboard >= a.starboard - 1e-9


@settings(max_examples=300, deadline=None)
@given(unit, unit, asymmetries)
def test_priority_respected(throttle, steering, asymmetry):
    lower = -1.0 / asymmetry
    best = 0.5 * (1.0 + lower)
    range_ = max(throttle, 0.0) - lower if throttle < best else 1.0 - best
    # steering first: the steering asked for survives whenever the throttle allows it
    steer_first = mix_skid_steer(throttle, steering, 1.0, asymmetry)
    assert steer_first.steering == pytest.approx(math.copysign(min(abs(steering), range_),
                                                               steering), abs=1e-9)
    # throttle first: the throttle survives (within the astern limit), steering gives way
    throttle_first = mix_skid_steer(throttle, steering, 0.0, asymmetry)
    assert throttle_first.throttle == pytest.approx(max(throttle, lower), abs=1e-9)
    # fair: when scaled, throttle and steering keep their ratio
    fair = mix_skid_steer(throttle, steering, 0.5, asymmetry)
    clamped_s = math.copysign(min(abs(steering), range_), steering)
    clamped_t = max(throttle, lower)
    if fair.throttle_limited and fair.steering_limited and abs(clamped_s) == abs(steering):
        assert fair.steering * clamped_t == pytest.approx(fair.throttle * clamped_s, abs=1e-9)
