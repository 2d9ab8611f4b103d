"""Heading logic: deviation and variation, magnetic or true, staleness, ENU yaw, rate."""

import math

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import pytest

from watercraft_control.core import compass
from watercraft_control.core import nmea
from watercraft_control.core.nmea import HeadingSentence


def _parse(text):
    return nmea.parse_sentence(text)


def test_hmr3000_vector_with_deviation_and_variation():
    sentence = _parse('$HCHDG,271.1,10.7,E,12.2,W*52')
    # magnetic = sensor + deviation (E +); true = magnetic + variation (W -)
    assert compass.corrected_heading_deg(sentence, 'magnetic') == pytest.approx(281.8)
    assert compass.corrected_heading_deg(sentence, 'true') == pytest.approx(269.6)


def test_hmr3000_vector_with_zero_corrections():
    sentence = _parse('$HCHDG,85.8,0.0,E,0.0,E*77')
    assert compass.corrected_heading_deg(sentence, 'magnetic') == pytest.approx(85.8)
    # The device's own variation (0.0 E) wins over the parameter.
    assert compass.corrected_heading_deg(sentence, 'true', 5.0) == pytest.approx(85.8)


def test_hdt_vectors_are_true_headings():
    assert compass.corrected_heading_deg(_parse('$HCHDT,86.2,T*15'), 'true') == \
        pytest.approx(86.2)
    # magnetic = true - variation
    assert compass.corrected_heading_deg(_parse('$HCHDT,0.9,T*20'), 'magnetic', 2.0) == \
        pytest.approx(358.9)


def test_unprogrammed_variation_falls_back_to_the_parameter():
    short = HeadingSentence('HC', 'HDG', 100.0)            # KVH short form
    assert compass.corrected_heading_deg(short, 'true', -3.5) == pytest.approx(96.5)
    assert compass.corrected_heading_deg(short, 'magnetic', -3.5) == pytest.approx(100.0)
    only_dev = HeadingSentence('HC', 'HDG', 100.0, deviation_deg=2.0)
    assert compass.corrected_heading_deg(only_dev, 'true', 1.0) == pytest.approx(103.0)


def test_hdm_to_true_uses_the_parameter():
    hdm = HeadingSentence('HC', 'HDM', 350.0)
    assert compass.corrected_heading_deg(hdm, 'true', 15.0) == pytest.approx(5.0)
    assert compass.corrected_heading_deg(hdm, 'magnetic', 15.0) == pytest.approx(350.0)


@pytest.mark.parametrize('sensor, deviation, expected', [
    (359.5, 1.0, 0.5), (0.5, -1.0, 359.5), (360.0, 0.0, 0.0), (359.9, 0.1, 0.0)])
def test_results_wrap_into_0_360(sensor, deviation, expected):
    sentence = HeadingSentence('HC', 'HDG', sensor, deviation_deg=deviation)
    value = compass.corrected_heading_deg(sentence, 'magnetic')
    assert 0.0 <= value < 360.0
    assert value == pytest.approx(expected, abs=1e-9)


def test_bad_reference_and_sentence_are_refused():
    with pytest.raises(ValueError, match='magnetic or true'):
        compass.corrected_heading_deg(HeadingSentence('HC', 'HDT', 1.0), 'grid')
    with pytest.raises(ValueError, match='not a heading sentence'):
        compass.corrected_heading_deg(HeadingSentence('GP', 'RMC', 1.0), 'true')
    assert compass.check_reference('true') == 'true'


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 359.99), st.floats(-30.0, 30.0), st.floats(-30.0, 30.0))
def test_all_three_sentences_agree_on_the_same_boat_heading(true, deviation, variation):
    magnetic = (true - variation) % 360.0
    sensor = (magnetic - deviation) % 360.0
    sentences = [HeadingSentence('HC', 'HDT', true),
                 HeadingSentence('HC', 'HDM', magnetic),
                 HeadingSentence('HC', 'HDG', sensor, deviation, variation),
                 HeadingSentence('HC', 'HDG', sensor, deviation, None)]
    for reference, want in (('true', true), ('magnetic', magnetic)):
        for sentence in sentences:
            got = compass.corrected_heading_deg(sentence, reference, variation)
            assert 0.0 <= got < 360.0
            assert math.isclose(((got - want + 180.0) % 360.0) - 180.0, 0.0, abs_tol=1e-9)


@pytest.mark.parametrize('heading, yaw', [
    (0.0, math.pi / 2), (90.0, 0.0), (180.0, -math.pi / 2), (270.0, math.pi),
    (45.0, math.pi / 4), (315.0, 3 * math.pi / 4)])
def test_enu_yaw_is_half_pi_minus_heading(heading, yaw):
    assert compass.enu_yaw_rad(heading) == pytest.approx(yaw, abs=1e-12)


def test_enu_yaw_is_continuous_across_north():
    before, after = compass.enu_yaw_rad(359.0), compass.enu_yaw_rad(1.0)
    assert before == pytest.approx(math.pi / 2 + math.radians(1.0))
    assert after == pytest.approx(math.pi / 2 - math.radians(1.0))


def test_orientation_covariance_puts_the_heading_variance_on_yaw():
    cov = compass.orientation_covariance(2.0)
    assert len(cov) == 9
    assert cov[8] == pytest.approx(math.radians(2.0) ** 2)
    assert cov[0] == cov[4] == compass.UNKNOWN_ANGLE_VARIANCE
    assert all(cov[i] == 0.0 for i in (1, 2, 3, 5, 6, 7))


def test_heading_filter_staleness_boundary():
    flt = compass.HeadingFilter(timeout_s=1.0)
    assert flt.current(0.0) is None and flt.age_s(0.0) is None and flt.stale(0.0)
    flt.update(compass.HeadingFix(10.0, 42.0, 'HDT'))
    assert flt.current(10.5).heading_deg == 42.0
    assert flt.current(11.0) is not None          # exactly timeout_s old: still fresh
    assert flt.current(11.001) is None and flt.stale(11.001)
    assert flt.age_s(12.0) == pytest.approx(2.0)
    assert flt.is_fresh(5.0, 6.0) and not flt.is_fresh(5.0, 6.5)
    with pytest.raises(ValueError):
        compass.HeadingFilter(0.0)


def test_rate_meter_measures_and_decays():
    meter = compass.RateMeter(window_s=2.0)
    assert meter.rate_hz(0.0) == 0.0
    for i in range(41):
        meter.add(i * 0.05)                   # 20 Hz for 2 s
    assert meter.rate_hz(2.0) == pytest.approx(20.0, rel=0.03)
    assert meter.rate_hz(10.0) == 0.0          # nothing in the window any more
