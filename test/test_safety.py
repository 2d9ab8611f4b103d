"""SafetyLatch: each kill source, the latch, refused and accepted re-arms, start-up killed."""

import pytest

from watercraft_control.core.safety import SafetyConfig
from watercraft_control.core.safety import SafetyLatch


def armed_latch(now=0.0, **config):
    """A latch re-armed at ``now`` with a heartbeat and the relay closed."""
    latch = SafetyLatch(SafetyConfig(**config))
    latch.on_heartbeat(now)
    latch.on_relay(now, True)
    if latch.config.monitor_thrust:
        latch.on_thrust_failed(now, False)
    ok, reason = latch.rearm(now)
    assert ok, reason
    return latch


def test_starts_killed_with_start_up_cause():
    latch = SafetyLatch()
    assert latch.killed
    assert latch.update(0.0) is True
    assert latch.causes[0].startswith('start-up')


def test_start_up_rearm_refused_without_heartbeat_and_relay():
    latch = SafetyLatch()
    ok, reason = latch.rearm(0.0)
    assert not ok
    assert 'heartbeat' in reason and 'relay' in reason
    assert latch.killed


def test_rearm_accepted_when_every_source_clear():
    latch = SafetyLatch()
    latch.on_heartbeat(1.0)
    latch.on_relay(1.0, True)
    ok, reason = latch.rearm(1.1)
    assert ok, reason
    assert not latch.killed
    assert latch.causes == ()
    assert latch.rearmed_at_s == 1.1


def test_relay_opening_kills_at_once_and_latches():
    latch = armed_latch()
    assert latch.on_relay(0.1, False) is True
    assert latch.causes[0].startswith('relay')
    latch.on_relay(0.2, True)
    latch.on_heartbeat(0.2)
    # Closed again: still killed until someone re-arms.
    assert latch.update(0.25) is True
    ok, _ = latch.rearm(0.3)
    assert ok and not latch.killed


def test_rearm_refused_while_relay_open_names_the_relay():
    latch = armed_latch()
    latch.on_relay(0.1, False)
    latch.on_heartbeat(0.2)
    ok, reason = latch.rearm(0.2)
    assert not ok
    assert 'relay open' in reason
    assert 'heartbeat' not in reason
    assert latch.killed


def test_heartbeat_lost_after_timeout_not_before():
    latch = armed_latch(0.0, heartbeat_timeout_s=0.5)
    assert latch.update(0.5) is False      # exactly at the timeout: still fresh
    assert latch.update(0.5001) is True
    assert latch.causes[0].startswith('heartbeat')


def test_heartbeats_keep_the_boat_armed():
    latch = armed_latch(0.0, heartbeat_timeout_s=0.5)
    for i in range(1, 50):
        t = 0.1 * i
        latch.on_heartbeat(t)
        assert latch.update(t + 0.05) is False


def test_heartbeat_resuming_does_not_rearm():
    latch = armed_latch(0.0, heartbeat_timeout_s=0.5)
    latch.update(1.0)
    assert latch.killed
    latch.on_heartbeat(1.1)
    assert latch.update(1.2) is True
    ok, reason = latch.rearm(1.2)
    assert ok, reason


def test_rearm_refused_with_stale_heartbeat():
    latch = armed_latch(0.0, heartbeat_timeout_s=0.5)
    ok, reason = latch.rearm(2.0)
    assert not ok
    assert 'heartbeat lost' in reason
    assert latch.killed


def test_trigger_kills_and_rearm_acknowledges_it():
    latch = armed_latch()
    latch.on_heartbeat(0.1)
    assert latch.on_trigger(0.1, 'operator pressed stop') is True
    assert latch.causes == ('trigger: operator pressed stop',)
    assert latch.update(0.2) is True       # a trigger stays latched
    ok, reason = latch.rearm(0.2)
    assert ok, reason
    assert latch.update(0.3) is False      # acknowledged: no lingering trigger


def test_trigger_while_killed_is_kept_in_causes():
    latch = armed_latch()
    latch.on_relay(0.1, False)
    latch.on_trigger(0.15, 'stop')
    assert [c.split(':')[0] for c in latch.causes] == ['relay', 'trigger']


def test_thrust_failure_ignored_unless_monitored():
    latch = armed_latch()
    assert latch.on_thrust_failed(0.1, True) is False


def test_thrust_failure_kills_when_monitored():
    latch = armed_latch(monitor_thrust=True)
    latch.on_heartbeat(0.1)
    assert latch.on_thrust_failed(0.1, True) is True
    ok, reason = latch.rearm(0.2)
    assert not ok and 'thrust controller failed' in reason
    latch.on_thrust_failed(0.25, False)
    ok, reason = latch.rearm(0.3)
    assert ok, reason


def test_monitored_thrust_unknown_blocks_start_up_rearm():
    latch = SafetyLatch(SafetyConfig(monitor_thrust=True))
    latch.on_heartbeat(0.0)
    latch.on_relay(0.0, True)
    ok, reason = latch.rearm(0.0)
    assert not ok and 'thrust controller state unknown' in reason


def test_relay_not_required_allows_rearm_without_reading_but_open_still_kills():
    latch = SafetyLatch(SafetyConfig(relay_required=False))
    latch.on_heartbeat(0.0)
    ok, reason = latch.rearm(0.0)
    assert ok, reason
    assert latch.on_relay(0.1, False) is True


def test_rearm_when_armed_is_a_no_op():
    latch = armed_latch()
    ok, reason = latch.rearm(0.1)
    assert ok and reason == 'already armed'
    assert latch.rearmed_at_s == 0.0


def test_refusal_lists_every_blocking_source():
    latch = armed_latch(monitor_thrust=True)
    latch.on_relay(0.1, False)
    latch.on_thrust_failed(0.1, True)
    ok, reason = latch.rearm(5.0)
    assert not ok
    assert reason.startswith('rearm refused: ')
    for word in ('relay', 'heartbeat', 'thrust'):
        assert word in reason


def test_kill_count_counts_transitions():
    latch = armed_latch()
    latch.on_trigger(0.1)
    latch.on_trigger(0.2)
    assert latch.kill_count == 1
    latch.on_heartbeat(0.2)
    latch.rearm(0.2)
    latch.on_relay(0.3, False)
    assert latch.kill_count == 2
    assert latch.killed_at_s == 0.3


def test_rearm_holdoff_after_a_kill_not_at_start_up():
    latch = SafetyLatch(SafetyConfig(rearm_holdoff_s=0.3))
    latch.on_heartbeat(0.0)
    latch.on_relay(0.0, True)
    assert latch.rearm(0.0)[0]                 # start-up: no hold-off
    latch.on_trigger(1.0, 'stop')
    latch.on_heartbeat(1.2)
    ok, reason = latch.rearm(1.2)
    assert not ok and 're-arm possible 0.30 s after a kill' in reason
    assert latch.killed
    ok, reason = latch.rearm(1.3)
    assert ok, reason


def test_bad_holdoff_refused():
    with pytest.raises(ValueError, match='rearm_holdoff_s'):
        SafetyConfig(rearm_holdoff_s=-0.1)


@pytest.mark.parametrize('timeout', [0.0, -1.0, float('nan'), float('inf')])
def test_bad_timeout_refused(timeout):
    with pytest.raises(ValueError):
        SafetyConfig(heartbeat_timeout_s=timeout)
