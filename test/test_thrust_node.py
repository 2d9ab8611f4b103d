"""thrust_node in process against the simulated controller on a pty."""

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_msgs.msg import Float32MultiArray
from std_msgs.msg import Int8MultiArray
from thrust_operator import NeutralFirst

from watercraft_control.core.switch_drive import DEFAULT_COUNT_OFFSET_STEPS
from watercraft_control.core.switch_drive import to_wire
from watercraft_control.tools.thrust_bench import measure_kill_latency
from watercraft_control.tools.thrust_bench import ThrustRig
from watercraft_msgs_py import topics
from watercraft_msgs_py.qos import COMMAND_QOS
from watercraft_msgs_py.qos import LATCHED_QOS
from watercraft_msgs_py.qos import RELIABLE_SENSOR_QOS

FAST = {'detent_interval_s': 0.02, 'reverse_delay_s': 0.1, 'cmd_timeout_s': 0.5,
        'kill_timeout_s': 0.6, 'poll_period_s': 0.05, 'reply_timeout_s': 0.4, 'retries': 2,
        'diagnostics_period_s': 0.2}
# An operator's stick sends at 50 Hz.  A loop that publishes on every spin floods the node in
# the process that also runs the simulated controller's threads (a fresh-clone run counted
# the controller lost mid-test: no reply within 3 x 0.4 s).
OPERATOR_PERIOD_S = 0.02


def wire(steps):
    """The count on the wire for calibrated ``steps`` (thrust_node's default offset added)."""
    return to_wire(steps, DEFAULT_COUNT_OFFSET_STEPS)


class Rig(ThrustRig):
    def __init__(self, context, executor, **params):
        super().__init__(context, executor, **{**FAST, **params})
        self._operated_s = -math.inf
        self.detents, self.joints, self.diags = [], [], []
        self.peer.create_subscription(Int8MultiArray, topics.THRUST_DETENTS,
                                      lambda m: self.detents.append(list(m.data)), COMMAND_QOS)
        self.peer.create_subscription(JointState, topics.THRUST_JOINT_STATES,
                                      self.joints.append, RELIABLE_SENSOR_QOS)
        self.peer.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                      self._diag, 10)
        self.twist_pub = self.peer.create_publisher(Twist, topics.CMD_VEL, COMMAND_QOS)
        self.relay_pub = self.peer.create_publisher(Bool, topics.SAFETY_RELAY, LATCHED_QOS)

    def _diag(self, msg):
        for status in msg.status:
            if 'thrust_node' in status.name:
                self.diags.append(status)

    def engaged(self):
        return (self.sim.engaged_detent('port'), self.sim.engaged_detent('starboard'))

    def arm(self):
        self.spin_until(lambda: self.node.drive.ready, 5.0, 'drive ready')
        self.publish_kill(False)
        self.spin_until(lambda: not self.node.controller.killed, 3.0, 'kill cleared')

    def at_operator_rate(self):
        """True at most once per OPERATOR_PERIOD_S (for loops that stand for an operator)."""
        now = time.monotonic()
        if now - self._operated_s < OPERATOR_PERIOD_S:
            return False
        self._operated_s = now
        return True

    def drive_to(self, port, starboard, expected, timeout_s=5.0):
        def reached():
            if self.at_operator_rate():
                self.publish_kill(False)
                # an operator centres the stick while the node asks for neutral first
                if self.node.controller.needs_neutral:
                    self.publish_thrust(0.0, 0.0)
                else:
                    self.publish_thrust(port, starboard)
            return (self.node.controller.detents == expected and not self.sim.moving()
                    and self.engaged() == expected)
        try:
            self.spin_until(reached, timeout_s, f'switches at {expected}')
        except TimeoutError as exc:
            raise TimeoutError(
                f'{exc}: commanded {self.node.controller.detents} '
                f'({self.node.controller.stopped_reason!r}), engaged {self.engaged()}, '
                f'shafts {self.sim.shaft("port")}/{self.sim.shaft("starboard")}, drive '
                f'{self.node.drive.state}; last lines {self.sim.received_lines()[-8:]}') from None

    def last_diag_level(self):
        return self.diags[-1].level[0] if self.diags else None


@pytest.fixture
def rig(ros_context, executor):
    made = []

    def make(**params):
        made.append(Rig(ros_context, executor, **params))
        return made[-1]
    yield make
    for r in made:
        r.close()


def test_starts_stopped_and_killed_and_only_goes_to_off(rig):
    r = rig()
    r.spin_until(lambda: r.node.drive.ready and r.detents, 5.0, 'ready, detents published')
    r.publish_thrust(1.0, 1.0)               # no kill state heard yet: killed
    r.spin_until(lambda: r.diags, 3.0, 'diagnostics')
    assert r.node.controller.detents == (0, 0)
    assert all(d == [0, 0] for d in r.detents)
    moves = [line for line in r.sim.received_lines() if 'AMOV' in line]
    assert set(moves) == {f'@{a} AMOV {t}' for a, t in r.off_targets.items()}
    assert r.engaged() == (0, 0)


def test_differential_command_moves_both_and_joint_states_follow(rig):
    r = rig()
    r.arm()
    r.drive_to(1.0, -0.5, (5, -1))
    assert [5, -1] in r.detents
    cal = r.sim.truth
    port_rad = cal.steps_to_rad(cal.port.target(5))
    starboard_rad = 2 * math.pi * cal.starboard.target(-1) / 400
    # both shafts are polled (PSTT) while they move: wait until both have arrived
    r.spin_until(lambda: r.joints and r.joints[-1].position[0] == pytest.approx(port_rad)
                 and r.joints[-1].position[1] == pytest.approx(starboard_rad), 5.0,
                 'joint states at both targets')
    msg = r.joints[-1]
    assert list(msg.name) == ['port_rotary_switch', 'starboard_rotary_switch']
    assert msg.position[1] == pytest.approx(starboard_rad)


def test_cmd_vel_left_turn_speeds_up_starboard(rig):
    r = rig(max_surge_speed=2.0, max_yaw_rate=0.5)
    r.arm()
    # throttle 1.0 / 2.0 = 0.5, steering 0.25 / 0.5 = 0.5 to the left: port 0.5 - 0.5 = 0
    # (off), starboard 0.5 + 0.5 = 1.0 (detent 5); no saturation with asymmetry 2.5

    def turning():
        if r.at_operator_rate():
            r.publish_kill(False)
            if r.node.controller.needs_neutral:
                r.twist_pub.publish(Twist())     # neutral first after the re-arm
            else:
                r.twist_pub.publish(Twist(linear=dict_to_vector(1.0),
                                          angular=dict_to_vector(z=0.25)))
        d = r.node.controller.detents
        return d == (0, 5) and not r.sim.moving() and r.engaged() == d
    r.spin_until(turning, 5.0, 'left turn detents')


def dict_to_vector(x=0.0, z=0.0):
    from geometry_msgs.msg import Vector3
    return Vector3(x=float(x), y=0.0, z=float(z))


def test_kill_stops_at_once_and_needs_a_fresh_command_after_the_clear(rig):
    r = rig(cmd_timeout_s=2.0)
    r.arm()
    r.drive_to(0.8, 0.8, (4, 4))
    r.publish_kill(True)
    r.spin_until(lambda: r.node.controller.detents == (0, 0) and r.engaged() == (0, 0)
                 and not r.sim.moving(), 3.0, 'stopped by the kill')
    assert r.off_on_wire_after(0.0) is not None
    # the clear alone (with the last command still young) must not restart anything
    r.publish_kill(False)
    r.spin_until(lambda: not r.node.controller.killed, 3.0, 'cleared')
    deadline_spins = 20
    for _ in range(deadline_spins):
        r.executor.spin_once(timeout_sec=0.02)
        assert r.node.controller.detents == (0, 0)
    assert 'newer than the re-arm' in r.node.controller.stopped_reason
    r.drive_to(0.2, 0.2, (1, 1))


def test_stale_command_and_silent_safety_node_stop(rig):
    r = rig()
    r.arm()
    r.drive_to(0.4, 0.4, (2, 2))

    def stale_stop():                        # the kill state goes on; the commands stop
        if r.at_operator_rate():             # (both fell silent at once: either timeout
            r.publish_kill(False)            # could fire first)
        return r.node.controller.detents == (0, 0)
    r.spin_until(stale_stop, 2.0, 'command timeout stop')
    assert 'older than' in r.node.controller.stopped_reason
    r.drive_to(0.4, 0.4, (2, 2))

    def silent_stop():                       # commands go on; the kill state goes quiet
        if r.at_operator_rate():
            r.publish_thrust(0.4, 0.4)
        return r.node.controller.detents == (0, 0)
    r.spin_until(silent_stop, 3.0, 'kill timeout stop')
    assert 'not heard' in r.node.controller.stopped_reason and r.node.controller.killed


def test_bad_commands_are_refused_and_counted(rig):
    r = rig(command_min_interval_s=0.0)
    r.arm()
    bad = [Float32MultiArray(data=[math.nan, 0.0]), Float32MultiArray(data=[1.5, 0.0]),
           Float32MultiArray(data=[0.1]), Twist(linear=dict_to_vector(math.inf)),
           Twist(linear=dict_to_vector(1e308))]
    for i, msg in enumerate(bad):            # one at a time: the subscriptions keep 1
        (r.cmd_pub if isinstance(msg, Float32MultiArray) else r.twist_pub).publish(msg)
        r.spin_until(lambda: r.node.controller.rejected > i, 3.0, f'refusal {i + 1}')
    assert r.node.controller.detents == (0, 0)

    def reported():
        if not r.diags:
            return False
        values = {kv.key: kv.value for kv in r.diags[-1].values}
        return values['rejected_commands'] == '5'
    r.spin_until(reported, 3.0, 'five refusals reported')
    assert r.diags[-1].level[0] == 1               # WARN


def test_a_cmd_vel_of_1e308_stops_a_moving_boat_instead_of_full_ahead(rig):
    r = rig(cmd_timeout_s=2.0)
    r.arm()
    r.drive_to(0.4, 0.4, (2, 2))

    def stopped():
        if r.at_operator_rate():
            r.publish_kill(False)
            r.twist_pub.publish(Twist(linear=dict_to_vector(1e308)))
        return r.node.controller.detents == (0, 0)
    r.spin_until(stopped, 3.0, 'stopped by the refused command')
    assert r.node.controller.rejected_reasons.get('bad cmd_vel', 0) >= 1
    assert max(max(d) for d in r.detents) <= 2    # never towards full ahead


def test_a_command_held_through_a_kill_and_a_re_arm_does_not_move_until_neutral(rig):
    r = rig(cmd_timeout_s=2.0)
    r.arm()
    r.drive_to(0.6, 0.6, (3, 3))
    held = (0.6, 0.6)

    def hold(killed):                        # the operator's stick, held
        if r.at_operator_rate():
            r.publish_kill(killed)
            r.publish_thrust(*held)
    r.spin_until(lambda: hold(True) or (r.node.controller.detents == (0, 0)
                                        and r.engaged() == (0, 0) and not r.sim.moving()),
                 3.0, 'stopped by the kill')
    r.spin_until(lambda: hold(False) or not r.node.controller.killed, 3.0, 're-armed')
    lines_at_rearm = len(r.sim.received_lines())
    published = len(r.detents)
    # the same command keeps coming after the re-arm: several detent reports, no motion
    r.spin_until(lambda: hold(False) or (len(r.detents) >= published + 5
                                         and 'neutral' in r.node.controller.stopped_reason),
                 5.0, 'detents reported while the held command comes in')
    assert r.node.controller.detents == (0, 0) and r.engaged() == (0, 0)
    assert all(d == [0, 0] for d in r.detents[published:])
    moves = [line for line in r.sim.received_lines()[lines_at_rearm:] if 'AMOV' in line]
    assert set(moves) <= {f'@{a} AMOV {t}' for a, t in r.off_targets.items()}, moves
    # neutral, then a new non-zero command: motion
    held = (0.0, 0.0)
    r.spin_until(lambda: hold(False) or not r.node.controller.needs_neutral, 3.0, 'neutral')
    assert r.node.controller.detents == (0, 0)
    held = (0.4, 0.4)
    r.spin_until(lambda: hold(False) or r.engaged() == (2, 2), 5.0, 'moving again')


def test_a_cmd_vel_flood_is_coalesced(rig):
    r = rig(cmd_timeout_s=2.0)
    r.arm()
    r.drive_to(0.4, 0.4, (2, 2))

    def flood():                             # far faster than command_min_interval_s
        surge = 0.0 if r.node.controller.needs_neutral else 0.6 * 1.5
        # Taken as they come (a depth-1 subscription keeps only the newest of a burst
        # published between two spins: the node would see one of them).
        for _ in range(50):
            r.twist_pub.publish(Twist(linear=dict_to_vector(surge)))
            r.executor.spin_once(timeout_sec=0.001)
        r.publish_kill(False)
        return r.node.controller.detents == (3, 3)
    before = r.node.commands_dropped
    r.spin_until(flood, 10.0, 'the newest command')
    assert r.node.commands_dropped > before


def test_lost_controller_is_reported_and_the_node_recovers(rig):
    r = rig()
    r.arm()
    r.drive_to(0.6, 0.6, (3, 3))
    r.sim.set_fault('no_reply')
    r.spin_until(lambda: r.last_diag_level() == 2, 5.0, 'ERROR diagnostic')
    assert 'lost' in r.diags[-1].message
    assert r.node.controller.detents == (0, 0)
    r.sim.set_fault(None)
    r.spin_until(lambda: r.node.drive.ready and r.last_diag_level() == 0, 5.0, 'recovered')
    r.spin_until(lambda: not r.sim.moving(), 3.0, 'settled')
    assert r.engaged() == (0, 0)             # safe state after the reconnection
    r.drive_to(0.6, 0.6, (3, 3))
    r.sim.unplug()
    r.spin_until(lambda: r.last_diag_level() == 2, 5.0, 'ERROR after unplug')
    r.sim.plug()
    r.drive_to(-1.0, 1.0, (-2, 5), timeout_s=8.0)


@pytest.mark.parametrize('count_seen_first', [False, True], ids=['relay_first', 'count_first'])
def test_power_restored_re_establishes_positions_before_motion(rig, count_seen_first):
    # count_first: the race of a relay cycle, power back (and the reset count answered)
    # before the relay's closing reaches the node; the relay's opening explains the count.
    r = rig(cmd_timeout_s=5.0)
    r.arm()
    r.relay_pub.publish(Bool(data=True))
    r.drive_to(0.6, 0.4, (3, 2))
    # the shore relay opens: the controller and motors lose power with the switches at 3/2
    r.relay_pub.publish(Bool(data=False))
    r.sim.power_off()
    r.spin_until(lambda: r.last_diag_level() == 2, 5.0, 'controller silent')
    r.sim.power_on()                         # counts reset to 0 at the shafts' positions
    if count_seen_first:
        r.spin_until(lambda: r.node.drive.state == 'untrusted', 10.0, 'reset count seen')
    r.relay_pub.publish(Bool(data=True))
    r.spin_until(lambda: r.node.drive.ready and not r.sim.moving(), 5.0, 're-established')
    assert r.engaged() == (0, 0)             # defined at the last known place, moved to off
    assert r.sim.counter('port') == wire(r.sim.truth.port.target(0))
    r.drive_to(-1.0, 1.0, (-2, 5))


def test_a_controller_reset_without_the_relay_stops_and_needs_the_switches_at_off(rig):
    from std_srvs.srv import Trigger

    r = rig(cmd_timeout_s=5.0)
    r.arm()
    r.drive_to(0.6, 0.4, (3, 2))
    r.sim.power_off()                        # the controller alone: the relay stays closed
    r.spin_until(lambda: r.node.drive.state == 'failed', 5.0, 'controller silent')
    since = r.sim.received_lines()
    r.sim.power_on()                         # its count restarts at 0 at 3 / 2

    def driving():                           # the operator keeps asking for motion
        if r.at_operator_rate():
            r.publish_kill(False)
            r.publish_thrust(*((0.0, 0.0) if r.node.controller.needs_neutral else (0.6, 0.4)))
    r.spin_until(lambda: driving() or (r.diags and r.diags[-1].level[0] == 2
                                       and 'controller count 0' in r.diags[-1].message), 5.0,
                 'ERROR: untrusted count')
    asked = time.monotonic() + 10 * OPERATOR_PERIOD_S    # ten more commands
    while time.monotonic() < asked:
        driving()
        r.executor.spin_once(timeout_sec=0.02)
    new_lines = r.sim.received_lines()[len(since):]
    assert not any('AMOV' in line or 'POSN' in line for line in new_lines), new_lines
    assert r.node.controller.detents == (0, 0) and r.engaged() == (3, 2)
    client = r.peer.create_client(Trigger, topics.THRUST_SWITCHES_AT_OFF)
    r.spin_until(client.service_is_ready, 3.0, 'service')

    def call():
        future = client.call_async(Trigger.Request())
        r.spin_until(future.done, 3.0, 'answer')
        return future.result()
    assert not call().success                # refused while armed
    r.publish_kill(True)
    r.spin_until(lambda: r.node.controller.killed, 3.0, 'killed')
    r.sim.power_off()                        # the documented procedure: relay open,
    r.sim.turn_by_hand('port', 0)            # both switches to off by hand,
    r.sim.turn_by_hand('starboard', 0)
    r.sim.power_on()
    assert call().success                    # then declared at off
    r.spin_until(lambda: r.node.drive.ready, 5.0, 'ready again')
    assert r.sim.counter('port') == wire(r.sim.truth.port.target(0))
    r.drive_to(0.4, 1.0, (2, 5))


def test_unusable_calibration_is_an_error_not_a_crash(ros_context, executor, tmp_path):
    from watercraft_control.nodes.thrust_node import ThrustNode

    bad = tmp_path / 'bad.yaml'
    bad.write_text('steps_per_rev: 400\nport: {axis: 1, detents: {}}\n')
    node = ThrustNode(context=ros_context, parameter_overrides=[
        Parameter('calibration_file', value=str(bad)), Parameter('port', value='/nonexistent'),
        Parameter('diagnostics_period_s', value=0.1)])
    executor.add_node(node)
    report = node.health()
    assert report.level == 2 and 'port: missing detent' in report.message
    node.controller.on_kill_state(0.0, False)
    assert node.drive is None


def test_a_count_offset_that_does_not_clear_the_calibration_is_an_error(ros_context, executor):
    from watercraft_control.nodes.thrust_node import ThrustNode

    node = ThrustNode(context=ros_context, parameter_overrides=[
        Parameter('count_offset_steps', value=100), Parameter('port', value='/nonexistent')])
    executor.add_node(node)
    report = node.health()
    assert report.level == 2 and 'count_offset_steps 100 is too small' in report.message
    assert node.drive is None


@pytest.mark.slow
def test_kill_latency_benchmark_function_runs(ros_context):
    result = measure_kill_latency(trials=3, context=ros_context)
    assert result['trials'] == 3
    assert all(latency > 0 for latency in result['latencies_ms'])
    print(f'kill -> off on the wire: median {result["median_ms"]:.1f} ms, '
          f'max {result["max_ms"]:.1f} ms')


def test_integer_in_a_params_file_is_accepted_for_a_float(ros_context, executor):
    from watercraft_control.nodes.thrust_node import ThrustNode

    node = ThrustNode(context=ros_context, parameter_overrides=[
        Parameter('max_surge_speed', value=2), Parameter('port', value='/nonexistent/tty'),
        Parameter('calibration_file', value='/nonexistent.yaml')])
    executor.add_node(node)
    assert node.params['max_surge_speed'] == 2.0
    assert node.health().level == 2


@pytest.mark.slow
@pytest.mark.graph
def test_console_script_moves_and_leaves_the_switches_off_on_sigint(executor, tmp_path):
    import os
    import shutil
    import signal
    import subprocess
    import sys
    import time

    import yaml

    from watercraft_control.core.calibration import dump_calibration
    from watercraft_control.sim.stepper_sim import StepperSimulator
    from watercraft_msgs_py.paths import find_share_file
    from watercraft_msgs_py.testing import spin_until

    exe = shutil.which('thrust_node', path=os.path.dirname(sys.executable))
    assert exe, 'the thrust_node console script is not installed in this environment'
    sim = StepperSimulator(link=str(tmp_path / 'steppers'), seed=2).start()
    calibration = tmp_path / 'rotary_switches.yaml'
    calibration.write_text(dump_calibration(sim.truth))
    boat = tmp_path / 'boat.yaml'
    boat.write_text(yaml.safe_dump({'/**/thrust_node': {'ros__parameters': {
        'port': sim.port, 'calibration_file': str(calibration), 'detent_interval_s': 0.05}}}))
    import rclpy
    peer = rclpy.create_node('thrust_probe', namespace=topics.DEFAULT_NAMESPACE,
                             context=executor.context)
    executor.add_node(peer)
    kill = peer.create_publisher(Bool, topics.SAFETY_KILL, LATCHED_QOS)
    cmd = peer.create_publisher(Float32MultiArray, topics.THRUST_DIFFERENTIAL, COMMAND_QOS)
    proc = subprocess.Popen([exe, '--ros-args', '--params-file',
                             str(find_share_file('config', 'watercraft.yaml')),
                             '--params-file', str(boat)], stderr=subprocess.PIPE, text=True)

    def engaged():
        return sim.engaged_detent('port'), sim.engaged_detent('starboard')

    operator = NeutralFirst(peer)
    try:
        def moving():
            kill.publish(Bool(data=False))
            cmd.publish(Float32MultiArray(data=list(operator.command((0.6, 0.6)))))
            return (engaged() == (3, 3) and not sim.moving()) or proc.poll() is not None
        spin_until(executor, moving, 30.0, 'switches at 3 from the process')
        assert proc.poll() is None, proc.stderr.read()
        t0 = time.monotonic()
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=15)
    try:
        assert proc.returncode == 0, err
        assert 'stepper controller ready' in err
        off = {sim.truth.switch(s).axis: wire(sim.truth.switch(s).target(0))
               for s in ('port', 'starboard')}
        assert sim.time_both_commanded(off, t0) is not None     # shutdown leaves them off
        spin_until(executor, lambda: engaged() == (0, 0) and not sim.moving(), 5.0, 'off')
    finally:
        sim.stop()
