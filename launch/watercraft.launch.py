"""Launch the watercraft graph on a ROS 2 Jazzy install.

    ros2 launch watercraft watercraft.launch.py extra_params_file:=$HOME/boat.yaml
    ros2 launch watercraft watercraft.launch.py namespace:=/boat1 \
        extra_params_file:=$HOME/boat.yaml vision:=true control:=false

Every node gets ``params_file`` (default: the installed config/watercraft.yaml), then
``extra_params_file`` when given (the boat's own settings: serial ports, camera height,
calibration), so a value in the second wins.  Each node runs in a process of its own.
On a machine without ``launch`` (the PyPI wheels), ``watercraft run`` does the same.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.actions import OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from watercraft_vision.tools.node_table import CONTROL_NODES
from watercraft_vision.tools.node_table import VISION_NODES

LAUNCH_ARGUMENTS = ('namespace', 'params_file', 'extra_params_file', 'vision', 'control')


def node_actions(context):
    """The nodes, with the params files that were given (an empty extra one is left out)."""
    params = [LaunchConfiguration('params_file').perform(context)]
    extra = LaunchConfiguration('extra_params_file').perform(context)
    if extra:
        params.append(extra)
    actions = []
    for group, names in (('vision', VISION_NODES), ('control', CONTROL_NODES)):
        for name in names:
            actions.append(Node(
                package='watercraft', executable=name, name=name,
                namespace=LaunchConfiguration('namespace'), parameters=params,
                output='screen', emulate_tty=True,
                condition=IfCondition(LaunchConfiguration(group))))
    return actions


def generate_launch_description():
    share = get_package_share_directory('watercraft')
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value='/watercraft'),
        DeclareLaunchArgument(
            'params_file', default_value=os.path.join(share, 'config', 'watercraft.yaml'),
            description='the shipped parameters'),
        DeclareLaunchArgument(
            'extra_params_file', default_value='',
            description="the boat's own parameters, given after params_file (they win)"),
        DeclareLaunchArgument('vision', default_value='true'),
        DeclareLaunchArgument('control', default_value='true'),
        OpaqueFunction(function=node_actions),
    ])
