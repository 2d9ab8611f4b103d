"""ThrustController: starts stopped, stops at once, never restarts by itself after a kill."""

import math

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import pytest

from watercraft_control.core.thrust_logic import ThrustConfig
from watercraft_control.core.thrust_logic import ThrustController

CONFIG = ThrustConfig(detent_interval_s=0.1, reverse_delay_s=0.5, cmd_timeout_s=0.5,
                      kill_timeout_s=1.0, hysteresis=0.2)


def armed(now=0.0):
    c = ThrustController(CONFIG)
    c.on_kill_state(now, False)
    return c


def run(c, t0, t1, port, starboard, step=0.05, kill_every=0.2):
    """Command steadily from t0 to t1, kill state clear refreshed; return the last detents."""
    t = t0
    out = None
    while t <= t1 + 1e-9:
        if round(t / kill_every, 6) % 1 == 0:
            c.on_kill_state(t, False)
        c.on_command(t, port, starboard)
        out = c.update(t)
        t += step
    return out


def test_starts_stopped_and_killed():
    c = ThrustController(CONFIG)
    assert c.killed
    assert c.update(0.0) == (0, 0)
    c.on_command(0.1, 1.0, 1.0)
    assert c.update(0.1) == (0, 0)
    assert 'kill' in c.stopped_reason


def test_moves_with_slew_after_clear_and_fresh_command():
    c = armed()
    assert run(c, 0.1, 0.1, 1.0, 0.4) == (1, 1)
    assert run(c, 0.15, 1.0, 1.0, 0.4) == (5, 2)
    assert c.stopped_reason == ''


def test_kill_stops_both_at_once_overriding_slew():
    c = armed()
    run(c, 0.1, 1.0, 1.0, 1.0)
    assert c.detents == (5, 5)
    c.on_kill_state(1.01, True)
    assert c.update(1.01) == (0, 0)
    assert c.stopped_reason == 'killed'


def test_after_kill_only_a_command_newer_than_the_clear_moves():
    c = armed()
    run(c, 0.1, 0.5, 1.0, 1.0)
    c.on_kill_state(0.6, True)
    c.on_command(0.7, 1.0, 1.0)          # commanded while killed
    c.on_kill_state(0.8, False)          # re-armed
    assert c.update(0.8) == (0, 0)
    assert c.update(0.9) == (0, 0)       # the old command must not restart anything
    assert 'newer than the re-arm' in c.stopped_reason
    c.on_command(0.95, 1.0, 1.0)
    assert c.update(0.95) == (1, 1)


def test_stale_kill_state_stops_and_needs_a_fresh_clear_and_command():
    c = armed()
    run(c, 0.1, 0.5, 0.6, 0.6, kill_every=0.2)
    t = 0.55
    while t < 1.7:                       # commands go on, the safety node has gone quiet
        c.on_command(t, 0.6, 0.6)
        c.update(t)
        t += 0.05
    assert c.detents == (0, 0)
    assert c.killed and 'not heard' in c.stopped_reason
    c.on_kill_state(1.8, False)
    assert c.update(1.8) == (0, 0)
    c.on_command(1.85, 0.6, 0.6)
    assert c.update(1.85) == (1, 1)


def test_stale_command_stops_and_a_fresh_one_resumes():
    c = armed()
    run(c, 0.1, 0.5, 1.0, 1.0)
    assert c.update(0.95) == (c.detents)
    c.on_kill_state(1.05, False)
    assert c.update(1.05) == (0, 0)      # last command at 0.5, older than 0.5 s
    assert 'older than' in c.stopped_reason
    c.on_command(1.1, 0.2, 0.2)
    assert c.update(1.1) == (0, 0)       # the stop counts as a step: the slew waits
    c.on_command(1.16, 0.2, 0.2)
    assert c.update(1.16) == (1, 1)


@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf, 1.01, -1.5, 'x', None])
def test_bad_commands_refused_and_counted(value):
    c = armed()
    assert c.on_command(0.1, value, 0.0) is False
    assert c.on_command(0.1, 0.0, value) is False
    assert c.rejected == 2
    assert c.update(0.1) == (0, 0)


def test_power_restored_stops_until_positions_established_and_a_newer_command():
    c = armed()
    run(c, 0.1, 0.6, 1.0, 1.0)
    c.on_power_restored(0.65)
    assert c.update(0.65) == (0, 0)
    c.on_command(0.7, 1.0, 1.0)
    assert c.update(0.7) == (0, 0)
    assert 'positions' in c.stopped_reason
    c.on_positions_established(0.75)
    c.on_command(0.74, 1.0, 1.0)         # (stamped before: still refused)
    assert c.update(0.76) == (0, 0)
    c.on_command(0.8, 1.0, 1.0)
    assert c.update(0.8) == (1, 1)


def test_reversal_goes_through_off_and_waits():
    c = armed()
    run(c, 0.1, 0.5, 0.4, 0.4)
    assert c.detents == (2, 2)
    trace = []
    t = 0.55
    while t < 1.6:
        c.on_kill_state(t, False)
        c.on_command(t, -1.0, -1.0)
        trace.append(c.update(t)[0])
        t += 0.05
    first_off = trace.index(0)
    first_astern = next(i for i, d in enumerate(trace) if d < 0)
    assert trace[first_off - 1] == 1
    assert (first_astern - first_off) * 0.05 == pytest.approx(0.5, abs=0.051)
    assert trace[-1] == -2


events = st.lists(st.tuples(
    st.sampled_from(['kill', 'clear', 'cmd', 'bad', 'power', 'established', 'tick']),
    st.floats(0.0, 0.4), st.floats(-1.0, 1.0)), max_size=60)


@settings(max_examples=300, deadline=None)
@given(events)
def test_invariants_under_random_sequences(sequence):
    c = ThrustController(CONFIG)
    now = 0.0
    killed = True
    last_clear = None
    power_ok = True
    established_at = -math.inf
    last_cmd = None
    for kind, dt, value in sequence:
        now += dt
        if kind == 'kill':
            c.on_kill_state(now, True)
            killed = True
        elif kind == 'clear':
            if killed:
                last_clear = now
            c.on_kill_state(now, False)
            killed = False
        elif kind == 'cmd':
            c.on_command(now, value, -value)
            last_cmd = now
        elif kind == 'bad':
            assert not c.on_command(now, math.nan, value)
        elif kind == 'power':
            c.on_power_restored(now)
            power_ok = False
        elif kind == 'established':
            c.on_positions_established(now)
            power_ok, established_at = True, now
        detents = c.update(now)
        assert all(-2 <= d <= 5 for d in detents)
        if detents != (0, 0):
            assert not killed and c.killed is False
            assert power_ok
            assert last_cmd is not None and now - last_cmd <= CONFIG.cmd_timeout_s
            assert last_clear is not None and last_cmd > last_clear
            assert last_cmd > established_at
