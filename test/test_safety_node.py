"""safety_node in process: start-up killed, each kill source, latch, re-arm, relay, diagnostics."""

import time

import pytest
from rclpy.parameter import Parameter

from watercraft_msgs_py import topics
from watercraft_msgs_py.qos import LATCHED_QOS
from watercraft_msgs_py.testing import spin_until

pytestmark = pytest.mark.graph


class Probe:
    """A node that records safety/kill, safety/relay and /diagnostics and calls services."""

    def __init__(self, executor, context):
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from std_msgs.msg import Bool
        from std_srvs.srv import Trigger

        self.executor = executor
        self.node = rclpy.create_node('safety_probe', context=context)
        self.kill = []
        self.relay = []
        self.diagnostics = []
        self.node.create_subscription(Bool, topics.SAFETY_KILL,
                                      lambda m: self.kill.append(m.data), LATCHED_QOS)
        self.node.create_subscription(Bool, topics.SAFETY_RELAY,
                                      lambda m: self.relay.append(m.data), LATCHED_QOS)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                      self._diag, 10)
        self.relay_pub = self.node.create_publisher(Bool, topics.SAFETY_RELAY_INPUT,
                                                    LATCHED_QOS)
        self.diag_pub = self.node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.Bool = Bool
        self.Trigger = Trigger
        self.clients = {name: self.node.create_client(Trigger, name)
                        for name in (topics.SAFETY_TRIGGER_KILL, topics.SAFETY_REARM)}
        executor.add_node(self.node)

    def _diag(self, msg):
        for status in msg.status:
            if 'safety_node' in status.name:
                self.diagnostics.append(status)

    def set_relay(self, closed):
        self.relay_pub.publish(self.Bool(data=closed))

    def call(self, name, timeout_s=5.0):
        client = self.clients[name]
        spin_until(self.executor, client.service_is_ready, timeout_s, f'{name} ready')
        future = client.call_async(self.Trigger.Request())
        spin_until(self.executor, future.done, timeout_s, f'{name} answer')
        result = future.result()
        return result.success, result.message

    def spin_until_killed(self, value, timeout_s=5.0):
        spin_until(self.executor, lambda: self.kill and self.kill[-1] is value, timeout_s,
                   f'safety/kill == {value}')

    def last_values(self):
        return {kv.key: kv.value for kv in self.diagnostics[-1].values}


def make_safety_node(executor, context, **params):
    from watercraft_control.nodes.safety_node import SafetyNode

    overrides = [Parameter(name, value=value) for name, value in params.items()]
    node = SafetyNode(context=context, parameter_overrides=overrides)
    executor.add_node(node)
    return node


@pytest.fixture
def shore(ros_context):
    from watercraft_control.sim.shore_sim import ShoreSimulator

    sims = []

    def start(**kwargs):
        sim = ShoreSimulator(context=ros_context, **kwargs).start()
        sims.append(sim)
        return sim

    yield start
    for sim in sims:
        sim.stop()


def arm(probe, shore_sim):
    """Heartbeat on, relay closed, rearm accepted."""
    probe.spin_until_killed(True)
    spin_until(probe.executor, lambda: probe.relay and probe.relay[-1] is True, 5.0,
               'relay closed')

    def rearm_ok():
        ok, _ = probe.call(topics.SAFETY_REARM)
        return ok

    spin_until(probe.executor, rearm_ok, 5.0, 'rearm accepted')
    probe.spin_until_killed(False)


def rearm_when_allowed(probe, timeout_s=5.0):
    """Re-arm, retrying while refused only by the hold-off after a kill."""
    deadline = time.monotonic() + timeout_s
    while True:
        ok, message = probe.call(topics.SAFETY_REARM)
        if ok:
            return message
        assert 're-arm possible' in message and message.count(';') == 0, message
        assert time.monotonic() < deadline, message


def test_rearm_refused_within_holdoff_then_accepted(executor, ros_context, shore):
    node = make_safety_node(executor, ros_context, rearm_holdoff_s=2.0)
    sim = shore()
    probe = Probe(executor, ros_context)
    arm(probe, sim)
    probe.call(topics.SAFETY_TRIGGER_KILL)
    ok, message = probe.call(topics.SAFETY_REARM)
    assert not ok and 're-arm possible 2.00 s after a kill' in message
    with node._lock:                        # as if the kill were 2 s old
        node.latch._killed_at_s -= 2.0
    rearm_when_allowed(probe)
    probe.spin_until_killed(False)


def test_starts_killed_and_late_subscriber_learns_it(executor, ros_context):
    make_safety_node(executor, ros_context)
    # The probe is created after the node: transient local delivers the latched state.
    probe = Probe(executor, ros_context)
    probe.spin_until_killed(True)


def test_rearm_refused_without_heartbeat_names_the_reason(executor, ros_context):
    make_safety_node(executor, ros_context)
    probe = Probe(executor, ros_context)
    probe.set_relay(True)
    ok, message = probe.call(topics.SAFETY_REARM)
    assert not ok
    assert 'heartbeat' in message
    probe.spin_until_killed(True)


def test_rearm_refused_with_unknown_relay(executor, ros_context, shore):
    node = make_safety_node(executor, ros_context)
    shore(relay_closed=None)
    probe = Probe(executor, ros_context)
    spin_until(executor, lambda: node.heartbeats > 0, 5.0, 'heartbeat received')
    ok, message = probe.call(topics.SAFETY_REARM)
    assert not ok and 'relay state unknown' in message


def test_rearm_accepted_then_relay_opening_kills_and_latches(executor, ros_context, shore):
    make_safety_node(executor, ros_context)
    sim = shore()
    probe = Probe(executor, ros_context)
    arm(probe, sim)
    sim.open_relay()
    probe.spin_until_killed(True)
    spin_until(executor, lambda: probe.relay[-1] is False, 5.0, 'safety/relay false')
    ok, message = probe.call(topics.SAFETY_REARM)
    assert not ok and 'relay open' in message
    sim.close_relay()
    spin_until(executor, lambda: probe.relay[-1] is True, 5.0, 'safety/relay true again')
    assert probe.kill[-1] is True          # closing the relay does not re-arm
    rearm_when_allowed(probe)
    probe.spin_until_killed(False)


def test_lost_heartbeat_kills(executor, ros_context, shore, capfd):
    node = make_safety_node(executor, ros_context, heartbeat_timeout_s=0.3,
                            heartbeat_qos_deadline=True)
    sim = shore(rate_hz=20.0)
    probe = Probe(executor, ros_context)
    arm(probe, sim)
    capfd.readouterr()
    sim.stop_heartbeat()
    probe.spin_until_killed(True)
    assert any(c.startswith('heartbeat') for c in node.latch.causes)
    # the operator is told why, whichever path (watchdog or DDS deadline) latched the kill
    assert 'killed: heartbeat' in capfd.readouterr().err
    # The requested DDS deadline (an option) is in force: its event fires as well.
    spin_until(executor, lambda: node.deadline_misses > 0, 5.0, 'deadline missed event')
    ok, message = probe.call(topics.SAFETY_REARM)
    assert not ok and 'heartbeat lost' in message
    sim.start_heartbeat()
    rearm_when_allowed(probe)
    probe.spin_until_killed(False)


def test_trigger_kill_service_latches(executor, ros_context, shore, capfd):
    node = make_safety_node(executor, ros_context)
    sim = shore()
    probe = Probe(executor, ros_context)
    arm(probe, sim)
    capfd.readouterr()
    ok, message = probe.call(topics.SAFETY_TRIGGER_KILL)
    assert ok and message == 'killed'
    probe.spin_until_killed(True)
    assert node.latch.causes[0].startswith('trigger')
    assert capfd.readouterr().err.count('killed: trigger') == 1  # logged once
    count = len(probe.kill)
    spin_until(executor, lambda: len(probe.kill) >= count + 3, 5.0, 'republished')
    assert all(probe.kill[count:])          # still killed while republished
    rearm_when_allowed(probe)
    probe.spin_until_killed(False)


def test_kill_state_republished_periodically(executor, ros_context):
    make_safety_node(executor, ros_context, kill_publish_period_s=0.05)
    probe = Probe(executor, ros_context)
    spin_until(executor, lambda: len(probe.kill) >= 5, 5.0, 'five kill messages')
    assert all(probe.kill)


def test_relay_on_serial_pin_loop_url(executor, ros_context, shore):
    # loop:// wires RTS to CTS: dropping RTS on the node's own port is the relay opening.
    node = make_safety_node(executor, ros_context, relay_port='loop://', relay_pin='cts',
                            relay_poll_period_s=0.005)
    sim = shore(relay_closed=None)
    probe = Probe(executor, ros_context)
    arm(probe, sim)
    probe.set_relay(False)                  # ignored: the pin is the relay source
    spin_until(executor, lambda: node.relay_input_ignored > 0, 5.0, 'relay_input ignored')
    assert probe.kill[-1] is False
    node.relay_monitor._port.rts = False
    probe.spin_until_killed(True)
    assert node.latch.causes[0].startswith('relay')
    spin_until(executor, lambda: probe.relay[-1] is False, 5.0, 'safety/relay false')


def test_missing_relay_port_reads_open_and_is_an_error(executor, ros_context, shore):
    make_safety_node(executor, ros_context, relay_port='/nonexistent/ttyRELAY',
                     diagnostics_period_s=0.1)
    shore(relay_closed=None)
    probe = Probe(executor, ros_context)
    spin_until(executor, lambda: probe.relay and probe.relay[-1] is False, 5.0, 'relay open')
    ok, message = probe.call(topics.SAFETY_REARM)
    assert not ok and 'relay open' in message
    spin_until(executor, lambda: probe.diagnostics, 5.0, 'diagnostics')
    assert probe.diagnostics[-1].level == bytes([2])
    assert 'relay sense port not open' in probe.diagnostics[-1].message


def test_diagnostics_report_kill_cause_heartbeat_and_relay(executor, ros_context, shore):
    make_safety_node(executor, ros_context, diagnostics_period_s=0.1)
    sim = shore()
    probe = Probe(executor, ros_context)
    arm(probe, sim)
    sim.open_relay()
    probe.spin_until_killed(True)
    spin_until(executor, lambda: probe.diagnostics
               and probe.last_values().get('relay') == 'open', 5.0, 'diagnostics with relay')
    values = probe.last_values()
    assert values['killed'] == 'True'
    assert values['causes'].startswith('relay')
    assert values['last_heartbeat_time_s'] != 'never'
    assert float(values['heartbeat_age_s']) < 1.0
    assert probe.diagnostics[-1].level == bytes([1])
    assert probe.diagnostics[-1].message.startswith('killed')


def test_thrust_failure_kills_when_enabled(executor, ros_context, shore):
    from diagnostic_msgs.msg import DiagnosticArray
    from diagnostic_msgs.msg import DiagnosticStatus

    node = make_safety_node(executor, ros_context, kill_on_thrust_failure=True)
    sim = shore()
    probe = Probe(executor, ros_context)

    def thrust_status(level):
        array = DiagnosticArray()
        array.status = [DiagnosticStatus(level=bytes([level]), name='watercraft: thrust_node',
                                         message='controller lost' if level else 'ok')]
        probe.diag_pub.publish(array)

    probe.spin_until_killed(True)
    ok, message = probe.call(topics.SAFETY_REARM)
    assert not ok and 'thrust controller state unknown' in message
    thrust_status(0)
    spin_until(executor, lambda: node.latch.blockers(node._now()).get('thrust') is None,
               5.0, 'thrust healthy')
    arm(probe, sim)
    thrust_status(2)
    probe.spin_until_killed(True)
    assert any(c.startswith('thrust') for c in node.latch.causes)


def test_heartbeat_without_deadline_is_not_matched_when_the_deadline_is_asked(
        executor, ros_context, shore, capfd):
    # A shore publisher that offers no deadline cannot satisfy a requested one: the boat
    # says so, with the fix.
    node = make_safety_node(executor, ros_context, heartbeat_qos_deadline=True)
    shore(deadline_s=0)
    spin_until(executor, lambda: node.errors.counts.get('incompatible_qos'), 5.0,
               'incompatible QoS reported')
    assert node.heartbeats == 0
    err = capfd.readouterr().err
    assert 'DEADLINE' in err and 'heartbeat_qos_deadline false' in err, err


def test_a_plain_heartbeat_publisher_can_arm_the_boat_by_default(executor, ros_context):
    # As `ros2 topic pub safety/heartbeat std_msgs/msg/Header` does: reliable, volatile,
    # depth 10, no deadline offered.
    from std_msgs.msg import Header

    node = make_safety_node(executor, ros_context)
    probe = Probe(executor, ros_context)
    plain = probe.node.create_publisher(Header, topics.SAFETY_HEARTBEAT, 10)
    probe.node.create_timer(0.1, lambda: plain.publish(Header()))
    probe.set_relay(True)
    spin_until(executor, lambda: node.heartbeats > 2, 5.0, 'plain heartbeats heard')

    def rearm_ok():
        return probe.call(topics.SAFETY_REARM)[0]
    spin_until(executor, rearm_ok, 5.0, 'rearm accepted')
    probe.spin_until_killed(False)
    assert not node.errors.counts.get('incompatible_qos')


def test_a_best_effort_heartbeat_is_reported_with_the_fix(executor, ros_context, capfd):
    from rclpy.qos import QoSProfile
    from rclpy.qos import ReliabilityPolicy
    from std_msgs.msg import Header

    node = make_safety_node(executor, ros_context)
    probe = Probe(executor, ros_context)
    probe.node.create_publisher(Header, topics.SAFETY_HEARTBEAT, QoSProfile(
        depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    spin_until(executor, lambda: node.errors.counts.get('incompatible_qos'), 5.0,
               'incompatible QoS reported')
    err = capfd.readouterr().err
    assert 'RELIABILITY' in err and 'reliable' in err, err
    assert node.health().level == 2


def test_stalled_node_kills_before_publishing_again(executor, ros_context, shore):
    node = make_safety_node(executor, ros_context, stall_kill_s=0.3)
    sim = shore()
    probe = Probe(executor, ros_context)
    arm(probe, sim)
    # As if the process had been frozen for a second: the watchdog last ran long ago.
    with node._lock:
        node._alive_s = node._now() - 1.0
    probe.spin_until_killed(True)
    assert node.stalls == 1
    assert any('stalled' in cause for cause in node.latch.causes)
    rearm_when_allowed(probe)
    probe.spin_until_killed(False)


def test_bad_parameters_refuse_the_node(executor, ros_context):
    from watercraft_control.nodes.safety_node import SafetyNode
    from watercraft_msgs_py.params import ParameterError

    for name, value in (('heartbeat_timeout_s', -1.0), ('relay_pin', 'ri'),
                        ('relay_required', 'yes')):
        with pytest.raises(ParameterError, match=name):
            SafetyNode(context=ros_context, parameter_overrides=[Parameter(name, value=value)])


def test_integer_in_a_params_file_is_accepted_for_a_float(executor, ros_context):
    node = make_safety_node(executor, ros_context, heartbeat_timeout_s=1)
    assert node.latch.config.heartbeat_timeout_s == 1.0
    assert not node.errors.total
