"""Rotary switch calibration: targets at overlap midpoints, refusals naming switch and detent."""

import copy

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import pytest
import yaml

from watercraft_control.core.calibration import CalibrationError
from watercraft_control.core.calibration import DETENTS
from watercraft_control.core.calibration import dump_calibration
from watercraft_control.core.calibration import load_calibration
from watercraft_control.core.calibration import parse_calibration
from watercraft_msgs_py.paths import find_share_file


def _switch(axis, base):
    return {'axis': axis, 'detents': {
        d: {'cw': [base + 34 * i + 2, base + 34 * i + 12], 'ccw': [base + 34 * i - 2,
                                                                   base + 34 * i + 8]}
        for i, d in enumerate(DETENTS)}}


def good():
    return {'steps_per_rev': 400, 'port': _switch(1, -90), 'starboard': _switch(2, -85)}


def test_targets_are_midpoints_of_the_overlap_per_switch():
    cal = parse_calibration(good())
    # port detent -2: cw [-88, -78], ccw [-92, -82] -> overlap [-88, -82] -> -85
    assert cal.port.detents[-2].overlap == (-88, -82)
    assert cal.port.target(-2) == -85
    assert cal.starboard.target(-2) == -80
    assert cal.port.targets == {d: -85 + 34 * i for i, d in enumerate(DETENTS)}
    assert cal.steps_to_rad(100) == pytest.approx(3.14159265 / 2)


def test_interfaces_example_rows():
    data = good()
    data['port']['detents'][-2] = {'cw': [-90, -78], 'ccw': [-94, -82]}
    data['port']['detents'][5] = {'cw': [148, 160], 'ccw': [143, 155]}
    cal = parse_calibration(data)
    assert cal.port.target(-2) == -86
    assert cal.port.target(5) == 152        # overlap [148, 155]: 151.5 rounds half up


@settings(max_examples=200, deadline=None)
@given(st.integers(-500, 500), st.integers(0, 20), st.integers(0, 20), st.integers(0, 20))
def test_target_inside_both_ranges(start, width, shift, extra):
    data = good()
    detents = data['port']['detents']
    # replace detent 5 far above the others with random overlapping ranges
    lo = 400 + start % 100
    detents[5] = {'cw': [lo + shift, lo + shift + width + extra], 'ccw': [lo, lo + shift + width]}
    cal = parse_calibration(data)
    target = cal.port.target(5)
    assert detents[5]['cw'][0] <= target <= detents[5]['cw'][1]
    assert detents[5]['ccw'][0] <= target <= detents[5]['ccw'][1]


def test_refuses_ranges_that_do_not_overlap_naming_switch_and_detent():
    data = good()
    data['starboard']['detents'][3] = {'cw': [30, 35], 'ccw': [20, 25]}
    with pytest.raises(CalibrationError, match=r'starboard detent 3: .*do not overlap'):
        parse_calibration(data)


def test_refuses_a_range_overlapping_another_detent():
    data = good()
    data['port']['detents'][1]['cw'] = [0, 50]   # runs into detent 2's cw range [48, 58]
    with pytest.raises(CalibrationError, match=r'port detent 1: cw range .* overlaps detent 2'):
        parse_calibration(data)


@pytest.mark.parametrize('mutate, message', [
    (lambda d: d['port']['detents'].pop(4), r'port: missing detent\(s\) 4'),
    (lambda d: d['port']['detents'].update({7: {'cw': [0, 1], 'ccw': [0, 1]}}),
     r'port: unknown detent 7'),
    (lambda d: d['starboard'].update(axis=1), r'share axis 1'),
    (lambda d: d.update(steps_per_rev=0), r'steps_per_rev'),
    (lambda d: d['port']['detents'][2].update(cw=[10, 5]), r'port detent 2 cw: start 10'),
    (lambda d: d['port']['detents'][2].update(ccw=[1.5, 5]), r'port detent 2 ccw: .*integers'),
    (lambda d: d.pop('starboard'), r'starboard: missing'),
    (lambda d: d.update(ramp={'accs': 500, 'acci': 10, 'accf': 100}), r'ramp'),
])
def test_refusals(mutate, message):
    data = copy.deepcopy(good())
    mutate(data)
    with pytest.raises(CalibrationError, match=message):
        parse_calibration(data)


def test_refuses_detents_out_of_order():
    data = good()
    d = data['port']['detents']
    d[2], d[3] = d[3], d[2]
    with pytest.raises(CalibrationError, match=r'port detent 3: target .* out of order'):
        parse_calibration(data)


def test_dump_and_load_round_trip(tmp_path):
    cal = parse_calibration(good())
    path = tmp_path / 'rotary_switches.yaml'
    path.write_text(dump_calibration(cal, header='measured\non the bench'))
    text = path.read_text()
    assert text.startswith('# measured\n# on the bench\n')
    assert load_calibration(path) == cal
    assert yaml.safe_load(text)['port']['detents'][-2] == {'cw': [-88, -78], 'ccw': [-92, -82]}


def test_load_reports_the_file(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('steps_per_rev: [')
    with pytest.raises(CalibrationError, match='bad.yaml: not valid YAML'):
        load_calibration(path)
    with pytest.raises(CalibrationError, match='cannot read'):
        load_calibration(tmp_path / 'missing.yaml')


def test_shipped_calibration_is_valid_and_differs_per_switch():
    cal = load_calibration(find_share_file('config', 'rotary_switches.yaml'))
    assert cal.steps_per_rev == 400
    assert (cal.port.axis, cal.starboard.axis) == (1, 2)
    assert cal.port.targets != cal.starboard.targets
    for switch in (cal.port, cal.starboard):
        for detent, ranges in switch.detents.items():
            assert ranges.cw != ranges.ccw, (switch.side, detent)
