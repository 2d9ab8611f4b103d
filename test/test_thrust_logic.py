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


def neutral(c, t, duration=None):
    """Command zero thrust from ``t`` for the neutral hold (10 Hz); return the end time."""
    duration = CONFIG.neutral_hold_s if duration is None else duration
    end = t + duration
    while t < end + 1e-9:
        c.on_command(t, 0.0, 0.0)
        assert c.update(t) == (0, 0)
        t = round(t + 0.1, 9) if t + 0.1 <= end else end + 1e-6
    c.on_command(t, 0.0, 0.0)
    c.update(t)
    return t


def armed(now=-0.3):
    """Cleared at ``now`` and neutral for the hold: ready to move on a command after 0."""
    c = ThrustController(CONFIG)
    c.on_kill_state(now, False)
    neutral(c, now + 0.01)
    assert not c.needs_neutral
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
    t = neutral(c, 0.95)
    c.on_command(t + 0.05, 1.0, 1.0)
    assert c.update(t + 0.05) == (1, 1)


def test_a_command_held_through_a_kill_and_a_re_arm_never_restarts():
    c = armed()
    run(c, 0.0, 0.5, 0.6, 0.6, kill_every=0.1)
    assert c.detents != (0, 0)
    c.on_kill_state(0.55, True)
    assert c.update(0.55) == (0, 0)
    run(c, 0.6, 1.0, 0.6, 0.6, kill_every=10.0)      # killed, the command held at 10 Hz
    c.on_kill_state(1.05, False)                      # re-armed, no key pressed
    # however long the same command keeps coming, it never moves the switches
    assert run(c, 1.1, 4.0, 0.6, 0.6, kill_every=0.1) == (0, 0)
    assert c.needs_neutral and 'neutral' in c.stopped_reason
    t = neutral(c, 4.05)                              # the operator centres the stick
    assert c.detents == (0, 0) and not c.needs_neutral and c.stopped_reason == ''
    c.on_kill_state(t, False)
    assert run(c, t + 0.05, t + 0.3, 0.6, 0.6, kill_every=0.1) != (0, 0)


def test_a_neutral_blip_shorter_than_the_hold_does_not_arm_motion():
    c = ThrustController(CONFIG)
    c.on_kill_state(0.0, False)
    c.on_command(0.1, 0.0, 0.0)
    c.update(0.1)
    c.on_command(0.1 + CONFIG.neutral_hold_s / 2, 0.5, 0.5)   # too soon: the run is broken
    assert c.update(0.2) == (0, 0) and c.needs_neutral
    assert run(c, 0.25, 0.6, 0.5, 0.5) == (0, 0)


def test_neutral_while_killed_does_not_count_after_the_re_arm():
    c = armed()
    c.on_kill_state(0.0, True)
    neutral(c, 0.05, duration=1.0)                   # zero held while killed
    c.on_kill_state(1.2, False)
    assert run(c, 1.25, 1.6, 0.5, 0.5, kill_every=0.05) == (0, 0)
    assert c.needs_neutral


def test_neutral_band_and_differential_zero_count_as_neutral():
    c = ThrustController(CONFIG)
    c.on_kill_state(0.0, False)
    for i in range(4):
        c.on_command(0.1 + 0.1 * i, CONFIG.neutral_band / 2, -CONFIG.neutral_band / 2)
        c.update(0.1 + 0.1 * i)
    assert not c.needs_neutral
    c.on_command(0.45, 0.5, 0.5)
    assert c.update(0.45) == (1, 1)


def test_a_refused_command_stops_and_needs_neutral_again():
    c = armed()
    assert run(c, 0.0, 0.5, 0.6, 0.6) != (0, 0)
    assert c.refuse(0.52, 'beyond the maximum') is False
    assert c.update(0.52) == (0, 0)
    assert c.rejected_reasons == {'beyond the maximum': 1}
    assert run(c, 0.55, 1.0, 0.6, 0.6) == (0, 0) and c.needs_neutral
    t = neutral(c, 1.05)
    assert run(c, t + 0.05, t + 0.2, 0.6, 0.6) != (0, 0)


def test_neutral_hold_must_fit_in_the_command_timeout():
    with pytest.raises(ValueError, match='neutral_hold_s'):
        ThrustConfig(cmd_timeout_s=0.5, neutral_hold_s=0.5)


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
    assert c.update(1.85) == (0, 0)      # still the operator's old command: neutral first
    t = neutral(c, 1.9)
    c.on_kill_state(t, False)
    c.on_command(t + 0.05, 0.6, 0.6)
    assert c.update(t + 0.05) == (1, 1)


def test_stale_command_stops_and_resumes_only_after_neutral():
    c = armed()
    run(c, 0.1, 0.5, 1.0, 1.0)
    assert c.update(0.95) == (c.detents)
    c.on_kill_state(1.05, False)
    assert c.update(1.05) == (0, 0)      # last command at 0.5, older than 0.5 s
    assert 'older than' in c.stopped_reason
    c.on_command(1.1, 0.2, 0.2)
    assert c.update(1.1) == (0, 0)       # the stream resumes mid-command: neutral first
    assert 'neutral' in c.stopped_reason
    t = neutral(c, 1.15)
    c.on_command(t + 0.05, 0.2, 0.2)
    assert c.update(t + 0.05) == (1, 1)


def test_a_gap_in_the_commands_closes_the_gate_even_between_updates():
    c = armed()
    run(c, 0.0, 0.3, 0.6, 0.6, kill_every=0.1)
    c.on_command(0.95, 0.6, 0.6)          # 0.65 s after the previous: it had timed out
    c.on_kill_state(0.95, False)
    assert c.update(0.95) == (0, 0) and c.needs_neutral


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
    assert c.update(0.8) == (0, 0)       # newer, but not after a neutral one
    c.on_kill_state(0.8, False)
    t = neutral(c, 0.85)
    c.on_command(t + 0.01, 1.0, 1.0)
    assert c.update(t + 0.01) == (1, 1)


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
    neutral_at = None                    # a neutral command after the last reason to stop
    for kind, dt, value in sequence:
        now += dt
        if kind == 'kill':
            c.on_kill_state(now, True)
            killed = True
            neutral_at = None
        elif kind == 'clear':
            if killed:
                last_clear = now
                neutral_at = None
            c.on_kill_state(now, False)
            killed = False
        elif kind == 'cmd':
            if last_cmd is not None and now - last_cmd > CONFIG.cmd_timeout_s:
                neutral_at = None
            c.on_command(now, value, -value)
            last_cmd = now
            if abs(value) <= CONFIG.neutral_band and neutral_at is None and not killed:
                neutral_at = now
        elif kind == 'bad':
            assert not c.on_command(now, math.nan, value)
            neutral_at, last_cmd = None, None
        elif kind == 'power':
            c.on_power_restored(now)
            power_ok = False
            neutral_at = None
        elif kind == 'established':
            c.on_positions_established(now)
            power_ok, established_at = True, now
            neutral_at = None
        detents = c.update(now)
        assert all(-2 <= d <= 5 for d in detents)
        if detents != (0, 0):
            assert not killed and c.killed is False
            assert power_ok
            assert last_cmd is not None and now - last_cmd <= CONFIG.cmd_timeout_s
            assert last_clear is not None and last_cmd > last_clear
            assert last_cmd > established_at
            assert neutral_at is not None and neutral_at > max(last_clear, established_at)
