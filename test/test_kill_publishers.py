"""safety/kill is the safety node's alone: a second publisher on it is a kill for thrust_node."""

import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Bool

from watercraft_control.nodes.safety_node import SafetyNode
from watercraft_control.tools.thrust_bench import ThrustRig
from watercraft_msgs_py import topics
from watercraft_msgs_py.qos import LATCHED_QOS

pytestmark = pytest.mark.graph

FAST = {'detent_interval_s': 0.02, 'reverse_delay_s': 0.1, 'kill_timeout_s': 0.6,
        'poll_period_s': 0.05, 'reply_timeout_s': 0.4}


@pytest.fixture
def rig(ros_context, executor):
    rig = ThrustRig(ros_context, executor, **FAST)
    yield rig
    rig.close()


def test_second_publisher_saying_not_killed_stops_the_boat(rig, ros_context, executor):
    import rclpy

    rig.spin_until(lambda: rig.node.drive.ready, 5.0, 'drive ready')
    rig.publish_kill(False)
    rig.spin_until(lambda: not rig.node.controller.killed, 3.0, 'kill cleared')
    rig.move_ahead()
    # a second "safety node" that says the boat is not killed
    visitor = rclpy.create_node('safety_node', context=ros_context)
    executor.add_node(visitor)
    pub = visitor.create_publisher(Bool, topics.SAFETY_KILL, LATCHED_QOS)

    def stopped():
        pub.publish(Bool(data=False))
        rig.publish_kill(False)
        rig.publish_thrust(0.6, 0.6)
        return rig.node.controller.detents == (0, 0) and rig.node.controller.killed

    rig.spin_until(stopped, 5.0, 'stopped by the second publisher')
    assert '2 publishers' in rig.node.kill_publisher_problem
    assert rig.node.health().level == 2
    # and it stays stopped while both keep saying "not killed" and commands keep coming
    for _ in range(20):
        stopped()
        executor.spin_once(timeout_sec=0.02)
        assert rig.node.controller.detents == (0, 0)


def test_two_safety_nodes_are_a_latched_kill(rig, ros_context, executor):
    rig.peer.destroy_publisher(rig.kill_pub)     # the rig's stand-in steps aside
    nodes = [SafetyNode(context=ros_context, parameter_overrides=[
        Parameter('relay_required', value=False)]) for _ in range(2)]
    for node in nodes:
        executor.add_node(node)
    rig.spin_until(lambda: '2 publishers' in rig.node.kill_publisher_problem, 10.0,
                   'two publishers seen')
    assert rig.node.controller.killed
    # the kill is latched where kills are latched: safety/trigger_kill was called
    rig.spin_until(lambda: sum(node.triggers for node in nodes) >= 1, 10.0,
                   'safety/trigger_kill called')
