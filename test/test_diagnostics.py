"""Diagnostics helpers: levels only rise, input health, DiagnosticArray conversion."""

from builtin_interfaces.msg import Time

from watercraft_msgs_py.diagnostics import ERROR
from watercraft_msgs_py.diagnostics import ErrorCounter
from watercraft_msgs_py.diagnostics import HealthReport
from watercraft_msgs_py.diagnostics import OK
from watercraft_msgs_py.diagnostics import report_input_health
from watercraft_msgs_py.diagnostics import to_diagnostic_array
from watercraft_msgs_py.diagnostics import WARN


def test_escalate_never_lowers_the_level_and_joins_messages_of_a_level():
    report = HealthReport('watercraft: x')
    report.escalate(WARN, 'slow')
    report.escalate(WARN, 'late')
    assert (report.level, report.message) == (WARN, 'slow; late')
    report.escalate(ERROR, 'device lost')
    report.escalate(WARN, 'ignored now')
    assert (report.level, report.message) == (ERROR, 'device lost')


def test_error_counter_says_when_a_kind_is_new():
    errors = ErrorCounter()
    assert errors.add('bad_image') and not errors.add('bad_image') and errors.add('nan')
    assert errors.total == 3
    assert errors.as_values() == {'errors.bad_image': 2, 'errors.nan': 1}


def test_input_health_warns_on_stale_input_and_on_skipped_frames():
    errors = ErrorCounter()
    fresh = report_input_health(HealthReport('a'), errors, now_s=10.0, last_input_s=9.5,
                                started_s=0.0, stale_after_s=2.0, what='camera frame')
    assert fresh.level == OK
    never = report_input_health(HealthReport('b'), errors, now_s=3.0, last_input_s=None,
                                started_s=0.0, stale_after_s=2.0, what='camera frame')
    assert never.level == WARN and 'no camera frame for 3.0 s' in never.message
    errors.add('bad_image')
    bad = report_input_health(HealthReport('c'), errors, now_s=10.0, last_input_s=9.9,
                              started_s=0.0, stale_after_s=2.0, what='camera frame')
    assert bad.level == WARN and '1 bad frame(s) skipped' in bad.message
    assert bad.values['errors.bad_image'] == 1


def test_diagnostic_array_carries_level_name_and_values():
    report = HealthReport('watercraft: heading_node', hardware_id='compass', level=ERROR,
                          message='device lost', values={'rate_hz': 9.9})
    array = to_diagnostic_array([report], Time(sec=5))
    (status,) = array.status
    assert status.level == bytes([ERROR]) and status.name == 'watercraft: heading_node'
    assert status.hardware_id == 'compass' and status.message == 'device lost'
    assert [(kv.key, kv.value) for kv in status.values] == [('rate_hz', '9.9')]
    assert array.header.stamp.sec == 5
