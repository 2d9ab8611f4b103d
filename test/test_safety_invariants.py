"""Safety invariants of SafetyLatch + ThrustController under random event sequences.

The model wires the two pure cores the way safety_node and thrust_node do: every change of
the latch is delivered to the thrust controller at once and the state is republished on
every step.  A ``silent`` safety node is a hung one: it neither handles its inputs
(heartbeat, relay, trigger, re-arm) nor publishes, which is what the thrust node's
kill_timeout_s is for.  A false -> true relay edge is a power restoration (positions must be
re-established).  Invariants checked after every step:

1. never thrust while killed (latch killed and its state delivered -> both detents 0);
2. never thrust after a kill without a successful re-arm followed by a fresh command;
3. never thrust while the kill state has not been heard for more than kill_timeout_s, nor
   after such a silence without a command newer than the kill state's return;
4. never thrust after a power restoration before positions are re-established and a
   command newer than that arrives;
5. neutral first: never thrust after any reason to stop (a kill, a re-arm, a silence, a
   power restoration, re-established positions, a command timeout, a refused command)
   unless a neutral command came after it.
"""

import math

from hypothesis import given
from hypothesis import HealthCheck
from hypothesis import settings
from hypothesis import strategies as st

from watercraft_control.core.safety import SafetyConfig
from watercraft_control.core.safety import SafetyLatch
from watercraft_control.core.thrust_logic import ThrustConfig
from watercraft_control.core.thrust_logic import ThrustController

HEARTBEAT_TIMEOUT_S = 0.5
THRUST_CONFIG = ThrustConfig(detent_interval_s=0.1, reverse_delay_s=0.3, cmd_timeout_s=0.5,
                             kill_timeout_s=1.0)

thrust_values = st.one_of(
    st.floats(min_value=-1.0, max_value=1.0),
    st.sampled_from([1.0, -1.0, 0.6, 0.0, 0.0, float('nan'), float('inf'), 1.5]))

heartbeat = st.just(('heartbeat',))
command = st.tuples(st.just('command'), thrust_values, thrust_values)
# Heartbeats and commands weighted up (a live boat), so that thrust actually happens and
# the invariants are tested against motion, not only against a boat that never moves.
events = st.one_of(
    heartbeat, heartbeat, heartbeat, command, command, command,
    st.tuples(st.just('relay'), st.booleans()),
    st.just(('trigger',)),
    st.just(('rearm',)), st.just(('rearm',)),
    st.just(('positions',)),
    st.tuples(st.just('silent'), st.sampled_from([False, False, True])),
    st.just(('tick',)),
    # Macro events: the shore commanding while it beats, the operator re-arming.
    st.tuples(st.just('drive'), thrust_values, thrust_values),
    st.just(('operator',)),
)

# Mostly short steps (a live boat), some long gaps (lost heartbeat, stale commands).
short = st.floats(min_value=0.0, max_value=0.15)
steps = st.tuples(st.one_of(short, short, short, st.floats(min_value=0.0, max_value=2.0)),
                  events)


class Boat:
    """SafetyLatch and ThrustController wired as the two nodes wire them, plus a referee."""

    def __init__(self):
        self.latch = SafetyLatch(SafetyConfig(heartbeat_timeout_s=HEARTBEAT_TIMEOUT_S))
        self.thrust = ThrustController(THRUST_CONFIG)
        self.now = 0.0
        self.silent = False
        self.relay = None
        self.kill_heard_s = None
        # Referee state: what has happened since the last reason to stop.
        self.rearmed_since_kill = False       # a successful re-arm after the last kill
        self.fresh_since_rearm = False        # a valid command after that re-arm
        self.fresh_since_heard = True         # a valid command after the kill state returned
        self.power_ok = True                  # positions re-established after power restored
        self.fresh_since_power = True
        self.neutral_since_stop = False       # a neutral command after the last stop reason
        self.last_command_s = None
        self.thrusted = False

    def deliver(self):
        if not self.silent:
            if self.kill_heard_s is not None and (
                    self.now - self.kill_heard_s > THRUST_CONFIG.kill_timeout_s):
                self.fresh_since_heard = False     # the controller saw a silence
                self.neutral_since_stop = False
            self.thrust.on_kill_state(self.now, self.latch.killed)
            self.kill_heard_s = self.now

    def step(self, dt, event):
        kind = event[0]
        if kind == 'drive':
            self.step(dt, ('heartbeat',))
            return self.step(0.0, ('command',) + tuple(event[1:]))
        if kind == 'operator':
            self.step(dt, ('heartbeat',))
            return self.step(0.0, ('rearm',))
        self.now += dt
        if kind == 'silent':
            self.silent = event[1]
        if self.silent and kind in ('heartbeat', 'relay', 'trigger', 'rearm'):
            kind = 'tick'                         # a hung safety node handles nothing
        if not self.silent:
            # The latch runs on its watchdog first, as safety_node's timer does.
            self.latch.update(self.now)
        if kind == 'heartbeat':
            self.latch.on_heartbeat(self.now)
        elif kind == 'relay':
            closed = event[1]
            self.latch.on_relay(self.now, closed)
            if closed and self.relay is False:
                self.deliver()
                self.thrust.on_power_restored(self.now)
                self.power_ok = False
                self.fresh_since_power = False
                self.neutral_since_stop = False
            self.relay = closed
        elif kind == 'trigger':
            self.latch.on_trigger(self.now, 'test')
        elif kind == 'rearm':
            before = self.latch.killed
            ok, reason = self.latch.rearm(self.now)
            assert ok == (not self.latch.killed), reason
            if ok and before:
                self.rearmed_since_kill = True
                self.fresh_since_rearm = False
                self.neutral_since_stop = False
        elif kind == 'command':
            accepted = self.thrust.on_command(self.now, event[1], event[2])
            finite_in_range = all(math.isfinite(v) and -1.0 <= v <= 1.0 for v in event[1:])
            assert accepted == finite_in_range
            if (self.last_command_s is not None
                    and self.now - self.last_command_s > THRUST_CONFIG.cmd_timeout_s):
                self.neutral_since_stop = False   # the command had timed out
            self.last_command_s = self.now if accepted else None
            if not accepted:
                self.neutral_since_stop = False   # a refused command stops
            elif event[1] == 0.0 and event[2] == 0.0 and not self.latch.killed:
                self.neutral_since_stop = True
            if accepted:
                if self.rearmed_since_kill:
                    self.fresh_since_rearm = True
                self.fresh_since_heard = True
                if self.power_ok:
                    self.fresh_since_power = True
        elif kind == 'positions':
            if not self.thrust.positions_known:
                self.thrust.on_positions_established(self.now)
                self.power_ok = True
                self.fresh_since_power = False
                self.neutral_since_stop = False
        if self.latch.killed:
            # Any moment killed voids the previous re-arm and command.
            self.rearmed_since_kill = False
            self.fresh_since_rearm = False
            self.neutral_since_stop = False
        self.deliver()
        detents = self.thrust.update(self.now)
        self.check(detents)
        return detents

    def check(self, detents):
        moving = detents != (0, 0)
        self.thrusted |= moving
        if not moving:
            return
        heard_age = (math.inf if self.kill_heard_s is None else self.now - self.kill_heard_s)
        assert not self.latch.killed, f'thrust {detents} while killed: {self.latch.causes}'
        assert self.rearmed_since_kill and self.fresh_since_rearm, (
            f'thrust {detents} after a kill without a re-arm and a fresh command')
        assert heard_age <= THRUST_CONFIG.kill_timeout_s, (
            f'thrust {detents} with the kill state unheard for {heard_age:.2f} s')
        assert self.fresh_since_heard, f'thrust {detents} after a silence, no fresh command'
        assert self.power_ok and self.fresh_since_power, (
            f'thrust {detents} after a power restoration without positions and a command')
        assert self.neutral_since_stop, (
            f'thrust {detents} after a stop without a neutral command since')


def armed_sequence():
    """A hand-made sequence that must produce thrust: the invariants are not vacuous."""
    return [
        (0.0, ('heartbeat',)), (0.0, ('relay', True)), (0.05, ('rearm',)),
        (0.05, ('heartbeat',)), (0.01, ('command', 0.0, 0.0)), (0.1, ('heartbeat',)),
        (0.01, ('command', 0.0, 0.0)), (0.1, ('heartbeat',)), (0.01, ('command', 0.0, 0.0)),
        (0.05, ('heartbeat',)), (0.01, ('command', 0.8, 0.8)), (0.05, ('tick',)),
        (0.05, ('heartbeat',)), (0.01, ('command', 0.8, 0.8)), (0.1, ('tick',)),
    ]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.booleans(), st.lists(steps, min_size=1, max_size=80))
def test_invariants_hold_for_random_sequences(start_armed, sequence):
    boat = Boat()
    prefix = armed_sequence() if start_armed else []
    for dt, event in prefix + sequence:
        boat.step(dt, event)


RECOVERY = [(0.02, ('silent', False)), (0.02, ('heartbeat',)), (0.02, ('relay', True)),
            (0.02, ('positions',)), (0.02, ('operator',))]
# The operator centres the stick for longer than the neutral hold, then fresh commands for
# longer than a reversal (reverse_delay_s + a detent interval) takes.
RECOVERY += [(0.1, ('drive', 0.0, 0.0))] * 4
RECOVERY += [(0.1, ('drive', 0.8, 0.8))] * 6 + [(0.1, ('drive', -0.5, 0.9))]

# Episodes: a few random events (disturbances: kills, gaps, re-arms, commands in any order),
# each optionally followed by an operator's recovery, so kills followed by motion are common.
episodes = st.lists(st.tuples(st.lists(steps, min_size=1, max_size=5), st.booleans()),
                    min_size=1, max_size=12)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(episodes)
def test_invariants_hold_across_kill_and_recovery_episodes(episode_list):
    boat = Boat()
    for disturbance, recover in episode_list:
        for dt, event in disturbance:
            boat.step(dt, event)
        if recover:
            for dt, event in RECOVERY:
                boat.step(dt, event)
            # Liveness: after a re-arm and fresh commands the boat does move again (so the
            # safety invariants above were checked against real motion, not a dead boat).
            assert not boat.latch.killed
            assert boat.thrust.detents != (0, 0), boat.thrust.stopped_reason


def test_model_can_thrust_when_armed_and_commanded():
    boat = Boat()
    for dt, event in armed_sequence():
        boat.step(dt, event)
    assert boat.thrusted
    assert boat.thrust.detents != (0, 0)


def test_kill_stops_at_once_and_rearm_alone_does_not_restart():
    boat = Boat()
    for dt, event in armed_sequence():
        boat.step(dt, event)
    assert boat.step(0.01, ('trigger',)) == (0, 0)
    boat.step(0.01, ('heartbeat',))
    assert boat.step(0.01, ('rearm',)) == (0, 0)
    assert not boat.latch.killed
    for _ in range(5):
        boat.step(0.05, ('heartbeat',))
        assert boat.thrust.detents == (0, 0)    # no fresh command yet
    for _ in range(20):                         # the command held through the kill
        boat.step(0.05, ('drive', 0.8, 0.8))
        assert boat.thrust.detents == (0, 0)
    for _ in range(4):
        boat.step(0.08, ('drive', 0.0, 0.0))
    boat.step(0.01, ('command', 0.8, 0.8))
    boat.step(0.1, ('heartbeat',))
    assert boat.thrust.detents != (0, 0)


def test_lost_heartbeat_stops_within_timeout():
    boat = Boat()
    for dt, event in armed_sequence():
        boat.step(dt, event)
    last_heartbeat = boat.latch.last_heartbeat_s
    while boat.now + 0.1 - last_heartbeat <= HEARTBEAT_TIMEOUT_S:
        boat.step(0.1, ('command', 0.8, 0.8))   # fresh commands, no heartbeat
        assert boat.thrust.detents != (0, 0)
    boat.step(0.1, ('command', 0.8, 0.8))
    assert boat.now - last_heartbeat > HEARTBEAT_TIMEOUT_S
    assert boat.latch.killed and boat.thrust.detents == (0, 0)


def test_silent_safety_node_stops_thrust_after_kill_timeout():
    boat = Boat()
    for dt, event in armed_sequence():
        boat.step(dt, event)
    boat.step(0.0, ('silent', True))
    t = 0.0
    while t <= THRUST_CONFIG.kill_timeout_s - 0.1:
        boat.step(0.1, ('heartbeat',))
        boat.step(0.0, ('command', 0.8, 0.8))
        t += 0.1
    boat.step(0.2, ('heartbeat',))
    assert boat.thrust.detents == (0, 0)
