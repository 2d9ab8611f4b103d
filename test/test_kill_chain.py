"""The kill chain through the real node processes: a safety node that dies or hangs.

safety_node and thrust_node run as processes, the stepper controller is the simulator on a
pty and the shore station is ShoreSimulator (watercraft_control.tools.kill_bench.KillChain).  The
thrust node must stop both switches on its own when the kill state stops arriving: a hung
safety node (frozen with SIGSTOP, so it neither republishes nor says goodbye) and a safety
node process that exits (SIGTERM; its last words cannot be relied on: rclpy's signal
handler shuts the context down before the node's shutdown hook runs).  Times are
printed, not asserted (the benchmark has the targets); what is asserted is that both
switches were commanded off, and that nothing moved again by itself.
"""

import signal
import time

import pytest

from watercraft_control.tools.kill_bench import format_table
from watercraft_control.tools.kill_bench import KillChain
from watercraft_control.tools.kill_bench import run_kill_bench

pytestmark = [pytest.mark.graph, pytest.mark.slow]

KILL_TIMEOUT_S = 0.5


@pytest.fixture
def chain():
    with KillChain(heartbeat_timeout_s=0.5, kill_timeout_s=KILL_TIMEOUT_S) as harness:
        yield harness


def test_hung_safety_node_thrust_stops_on_its_own(chain):
    moving_at = chain.arm_and_drive(timeout_s=30.0)
    assert moving_at is not None
    frozen_at = time.monotonic()
    chain.procs['safety_node'][0].send_signal(signal.SIGSTOP)
    try:
        # Commands keep flowing (fresh): only the silence of the safety node can stop it.
        off_at = chain.wait(lambda: chain.off_since(frozen_at), 10.0 * KILL_TIMEOUT_S,
                            'both switches off after the safety node froze')
        print(f'hung safety node: both off {1e3 * (off_at - frozen_at):.0f} ms after the '
              f'freeze (kill_timeout_s {KILL_TIMEOUT_S} s, republish period 0.1 s)')
        # The last kill state was heard at most one republish period before the freeze.
        assert off_at - frozen_at > KILL_TIMEOUT_S - 0.1 - 0.05
        # Still frozen and commands still fresh: nothing moves again by itself.
        settle = time.monotonic()
        chain.wait(lambda: time.monotonic() - settle > 2 * KILL_TIMEOUT_S, 5.0, 'a while')
        assert chain.motion_since(off_at) is None
    finally:
        chain.procs['safety_node'][0].send_signal(signal.SIGCONT)
    # Back from the freeze: its heartbeat watchdog saw the gap, so the boat stays killed
    # until a re-arm, and moves again only after it (fresh commands flow).
    assert chain.shore.wait_for_kill_state(True, 5.0)
    rearmed = chain.arm_and_drive(timeout_s=10.0)
    assert rearmed > off_at


def test_safety_node_exit_thrust_stops_on_its_own(chain):
    chain.arm_and_drive(timeout_s=30.0)
    t0 = time.monotonic()
    assert chain.end_process('safety_node', signal.SIGTERM) == 0
    off_at = chain.wait(lambda: chain.off_since(t0), 10.0 * KILL_TIMEOUT_S,
                        'both switches off after the safety node exited')
    print(f'safety node exited: both off {1e3 * (off_at - t0):.0f} ms after SIGTERM')
    settle = time.monotonic()
    chain.wait(lambda: time.monotonic() - settle > 2 * KILL_TIMEOUT_S, 5.0, 'a while')
    assert chain.motion_since(off_at) is None


def test_kill_bench_few_trials_every_cause():
    result = run_kill_bench(trials=2)
    print(format_table(result))
    figures = result['kill_latency']
    assert set(figures) == {'trigger', 'relay', 'heartbeat'}
    for cause, summary in figures.items():
        assert summary['failures'] == 0, summary['failure_messages']
        assert summary['trials'] == 2
        assert summary['median_ms'] > 0.0
    # A lost heartbeat cannot kill before its timeout has run out.
    assert figures['heartbeat']['median_ms'] >= 1e3 * result['heartbeat_timeout_s']


def test_relay_closing_again_reestablishes_positions_before_motion():
    # The relay cuts the controller's power too: closing it again must make the thrust node
    # define the positions again (POSN on the wire) before any move away from off.
    with KillChain(power_cycle=True) as harness:
        result = harness.trial('relay', timeout_s=10.0)
        print(f'relay opening: both off after {result["latency_ms"]:.1f} ms')
        harness.wait(lambda: harness.shore.relay_state is False, 5.0, 'safety/relay false')
        closing = time.monotonic()
        moving_at = harness.arm_and_drive(timeout_s=30.0)
        harness.wait(lambda: harness.shore.relay_state is True, 5.0, 'safety/relay true')
        posn_at = harness.first_line_time(lambda line: ' POSN ' in line, closing)
        assert posn_at is not None and posn_at < moving_at
