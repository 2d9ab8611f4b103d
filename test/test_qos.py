"""QoS names mean what ROS means, and every profile lives in qos.py."""

from pathlib import Path

from rclpy.qos import qos_profile_sensor_data
from rclpy.qos import ReliabilityPolicy

from watercraft_msgs_py import qos

ROOT = Path(__file__).resolve().parent.parent


def test_sensor_qos_is_best_effort_as_ros_sensor_data():
    for policy in ('reliability', 'durability', 'history', 'depth'):
        assert getattr(qos.SENSOR_QOS, policy) == getattr(qos_profile_sensor_data, policy)
    assert qos.RELIABLE_SENSOR_QOS.reliability == ReliabilityPolicy.RELIABLE


def test_every_profile_of_the_nodes_and_tools_is_defined_in_qos_py():
    sources = [p for folder in ('watercraft_msgs_py', 'watercraft_vision', 'watercraft_control',
                                'tools')
               for p in (ROOT / folder).rglob('*.py')]
    assert len(sources) > 20
    elsewhere = [str(p.relative_to(ROOT)) for p in sources
                 if p != ROOT / 'watercraft_msgs_py' / 'qos.py'
                 and 'QoSProfile(' in p.read_text()]
    assert elsewhere == []


def test_heartbeat_qos_offers_the_deadline_it_is_given():
    assert qos.heartbeat_qos(0.25).deadline.nanoseconds == 250_000_000
    assert qos.heartbeat_qos(None).reliability == ReliabilityPolicy.RELIABLE
