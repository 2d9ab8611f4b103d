"""`watercraft run --sim`: the boat on one machine (shore station over the signed link)."""

import time

import pytest
from thrust_operator import NeutralFirst

from watercraft_control.tools.teleop import parse_script
from watercraft_control.tools.teleop import TeleopState
from watercraft_msgs_py.procs import NodeProcess
from watercraft_msgs_py.procs import wait_for_node
from watercraft_msgs_py.testing import spin_until

NS = '/watercraft'


def child_scripts(pid):
    """Names of the console scripts running as direct children of ``pid`` (Linux /proc)."""
    import os

    names = []
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            with open(f'/proc/{entry}/stat', encoding='ascii', errors='replace') as stream:
                ppid = int(stream.read().rsplit(')', 1)[1].split()[1])
            with open(f'/proc/{entry}/cmdline', 'rb') as stream:
                argv = stream.read().split(b'\0')
        except (OSError, ValueError, IndexError):
            continue
        if ppid == pid:
            names += [os.path.basename(a.decode()) for a in argv[:2]
                      if a.decode().endswith('_node')]
    return names


def test_teleop_state_steps_clamps_and_stops():
    state = TeleopState(max_surge_speed=0.5, max_yaw_rate=0.2, surge_step=0.2, yaw_step=0.15)
    for _ in range(5):
        state.apply('faster')
    assert state.surge == pytest.approx(0.5)
    state.apply('left').apply('left')
    assert state.yaw_rate == pytest.approx(0.2)  # REP 103: left is positive
    state.apply('right').apply('right').apply('right')
    assert state.yaw_rate == pytest.approx(-0.2)
    state.apply('stop')
    assert (state.surge, state.yaw_rate) == (0.0, 0.0)
    with pytest.raises(ValueError):
        state.apply('warp')


def test_teleop_drops_its_command_on_a_kill_and_shows_the_state():
    state = TeleopState()
    state.apply('faster').apply('faster').apply('left')
    assert state.on_kill_state(False) and 'armed' in state.describe()
    assert state.surge > 0 and state.yaw_rate > 0
    assert state.on_kill_state(True)
    assert (state.surge, state.yaw_rate) == (0.0, 0.0) and 'KILLED' in state.describe()
    assert not state.on_kill_state(True)        # republished: no change to show


def test_teleop_says_when_the_boat_waits_for_a_neutral_command():
    state = TeleopState()
    state.on_kill_state(False)
    waiting = 'waiting for a neutral command (zero thrust for 0.2 s) before moving again'
    assert state.on_thrust_reason(waiting)
    assert 'press space' in state.describe()
    assert not state.on_thrust_reason(waiting)          # republished: nothing new to show
    assert state.on_thrust_reason('moving allowed')
    assert 'press space' not in state.describe()
    state.on_thrust_reason(waiting)
    state.on_kill_state(True)                           # killed: the kill is what to show
    assert state.hint() == '' and 'KILLED' in state.describe()


@pytest.mark.graph
def test_teleop_publishes_zero_at_once_on_a_kill(ros_context, executor):
    from geometry_msgs.msg import Twist
    import rclpy
    from std_msgs.msg import Bool

    from watercraft_control.tools.teleop import TeleopPublisher
    from watercraft_msgs_py.qos import LATCHED_QOS

    state = TeleopState()
    shown = []
    teleop = TeleopPublisher(state, namespace=NS, context=ros_context,
                             on_kill_change=lambda s: shown.append(s.describe()))
    try:
        probe = rclpy.create_node('teleop_probe', namespace=NS, context=ros_context)
        executor.add_node(probe)
        received = []
        probe.create_subscription(Twist, 'cmd_vel', lambda m: received.append(m.linear.x), 10)
        kill = probe.create_publisher(Bool, 'safety/kill', LATCHED_QOS)
        kill.publish(Bool(data=False))
        teleop.apply('faster')
        spin_until(executor, lambda: received and received[-1] > 0, 5.0, 'teleop driving')
        kill.publish(Bool(data=True))
        spin_until(executor, lambda: shown and 'KILLED' in shown[-1], 5.0, 'kill shown')
        spin_until(executor, lambda: received[-1] == 0.0, 5.0, 'zero sent')
        assert state.surge == 0.0
    finally:
        teleop.close()


def test_teleop_script_parsing():
    assert parse_script('2 left; 0 faster\n4 stop') == [(0.0, 'faster'), (2.0, 'left'),
                                                        (4.0, 'stop')]
    with pytest.raises(ValueError, match='bad script step'):
        parse_script('soon faster')
    with pytest.raises(ValueError, match='unknown action'):
        parse_script('1 jump')


@pytest.mark.graph
def test_run_sim_drives_kills_and_rearms_the_boat(ros_context, executor, tmp_path):
    from geometry_msgs.msg import Twist
    import rclpy
    from std_msgs.msg import Bool
    from std_msgs.msg import Float64
    from std_msgs.msg import Int8MultiArray
    from std_srvs.srv import Trigger

    from watercraft_msgs_py.qos import LATCHED_QOS

    proc = NodeProcess(['watercraft', 'run', '--sim', 'heading_node', 'thrust_node',
                        'safety_node', 'link_node'], name='run_sim', log_dir=tmp_path).start()
    try:
        node = rclpy.create_node('sim_probe', namespace=NS, context=ros_context)
        executor.add_node(node)
        seen = {'detents': [], 'heading': [], 'kill': []}
        node.create_subscription(Int8MultiArray, 'thrust/detents',
                                 lambda m: seen['detents'].append(list(m.data)), 10)
        node.create_subscription(Float64, 'compass/heading_deg',
                                 lambda m: seen['heading'].append(m.data), 10)
        node.create_subscription(Bool, 'safety/kill',
                                 lambda m: seen['kill'].append(m.data), LATCHED_QOS)
        cmd = node.create_publisher(Twist, 'cmd_vel', 10)
        operator = NeutralFirst(node)
        rearm = node.create_client(Trigger, 'safety/rearm')
        trigger = node.create_client(Trigger, 'safety/trigger_kill')
        for name in ('heading_node', 'thrust_node', 'safety_node'):
            wait_for_node(node, name, namespace=NS, timeout_s=30, processes=[proc])
        # the safety and thrust nodes run in processes of their own, heading_node here
        assert sorted(child_scripts(proc.pid)) == sorted(
            n for n in ('safety_node', 'thrust_node', 'link_node') if n in proc.command)

        # starts killed, the simulated compass is read
        spin_until(executor, lambda: seen['kill'] and seen['heading'], 20,
                   'kill state and heading')
        assert seen['kill'][-1] is True
        assert 0.0 <= seen['heading'][-1] < 360.0

        def call(client):
            assert client.wait_for_service(timeout_sec=10)
            future = client.call_async(Trigger.Request())
            spin_until(executor, future.done, 10, 'service answer')
            return future.result()

        def drive_until(predicate, what, timeout_s=10.0, surge=lambda: 0.8):
            deadline = time.monotonic() + timeout_s
            while not predicate():
                assert time.monotonic() < deadline, f'{what}: last detents {seen["detents"][-3:]}'
                msg = Twist()
                msg.linear.x = surge()
                cmd.publish(msg)
                executor.spin_once(timeout_sec=0.05)

        # commands while killed do nothing
        seen['detents'].clear()
        drive_until(lambda: len(seen['detents']) >= 5, 'detents published while killed')
        assert all(d == [0, 0] for d in seen['detents'])

        assert call(rearm).success
        # the command held through the re-arm (no key pressed) does not move the boat
        seen['detents'].clear()
        drive_until(lambda: len(seen['detents']) >= 3 and 'neutral' in (operator.reason or ''),
                    'thrust_node waiting for neutral', timeout_s=20.0)
        assert all(d == [0, 0] for d in seen['detents'])
        # zero, then a new non-zero command: motion
        drive_until(lambda: seen['detents'] and min(seen['detents'][-1]) > 0, 'moving ahead',
                    timeout_s=20.0, surge=lambda: operator.command(0.8, 0.0))

        assert call(trigger).success
        spin_until(executor, lambda: seen['detents'][-1] == [0, 0], 2.0, 'stopped by the kill')
        # and it stays stopped although commands keep coming
        seen['detents'].clear()
        drive_until(lambda: len(seen['detents']) >= 5, 'detents after the kill')
        assert all(d == [0, 0] for d in seen['detents'])
    finally:
        code = proc.stop()
    assert code == 0, proc.tail()


def test_sim_world_shore_keys_act_and_q_quits():
    import io
    import threading

    from watercraft_control.sim.world import SimWorld

    quit_called = threading.Event()
    with SimWorld(camera=False) as world:
        assert world.shore is not None and world.shore._heartbeat_on
        thread = world.start_keys(stream=io.StringIO('h\nq\n'), on_quit=quit_called.set)
        thread.join(10.0)
        assert quit_called.is_set()
        assert not world.shore._heartbeat_on  # h stopped the heartbeat
    with SimWorld(camera=False, shore=False) as world:
        assert world.shore is None and world.start_keys() is None
        assert 'none (run your own)' in world.describe()
        # no shore keys in this terminal: the banner must not offer them
        assert 'key r here' not in world.describe()
        assert 'from your shore station' in world.describe()


@pytest.mark.graph
@pytest.mark.slow
def test_run_sim_soak_has_no_kill_nobody_asked_for(tmp_path):
    # A short version of `python -m watercraft_control.tools.sim_soak --minutes 10`: the
    # whole default graph, an operator re-arming, driving and killing in cycles.
    from watercraft_control.tools.sim_soak import format_result
    from watercraft_control.tools.sim_soak import run_soak

    result = run_soak(20.0, log_dir=tmp_path)
    print(format_result(result))
    assert result['cycles'] >= 1 and result['rearms'] >= 1
    assert result['moving_s'] > 0, 'the operator never got the boat moving'
    assert result['unrequested_kills'] == 0, format_result(result)
    assert result['exit_code'] == 0
