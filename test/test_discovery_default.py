"""DDS stays on this host unless the user chose otherwise (the nodes' own default)."""

from watercraft_msgs_py.ros_env import apply_discovery_default


def test_unset_range_becomes_localhost():
    env = {}
    assert apply_discovery_default(env) == 'LOCALHOST'
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


def test_an_explicit_range_is_kept():
    env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}
    assert apply_discovery_default(env) == 'SUBNET'
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'


def test_lan_opt_in_leaves_ros_default():
    env = {'WATERCRAFT_DDS_LAN': '1'}
    assert apply_discovery_default(env) == 'SUBNET'
    assert 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in env
