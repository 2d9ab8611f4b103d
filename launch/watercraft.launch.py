"""Launch the watercraft graph on a ROS 2 Jazzy install.

    ros2 launch watercraft watercraft.launch.py
    ros2 launch watercraft watercraft.launch.py namespace:=/boat1 params_file:=/path/my.yaml \
        vision:=true control:=false

On a machine without ``launch`` (the PyPI wheels), ``watercraft run`` does the same.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from watercraft_vision.tools.node_table import CONTROL_NODES
from watercraft_vision.tools.node_table import VISION_NODES


def generate_launch_description():
    share = get_package_share_directory('watercraft')
    params = LaunchConfiguration('params_file')
    namespace = LaunchConfiguration('namespace')
    actions = [
        DeclareLaunchArgument('namespace', default_value='/watercraft'),
        DeclareLaunchArgument(
            'params_file', default_value=os.path.join(share, 'config', 'watercraft.yaml')),
        DeclareLaunchArgument('vision', default_value='true'),
        DeclareLaunchArgument('control', default_value='true'),
    ]
    for group, names in (('vision', VISION_NODES), ('control', CONTROL_NODES)):
        for name in names:
            actions.append(Node(
                package='watercraft', executable=name, name=name, namespace=namespace,
                parameters=[params], output='screen', emulate_tty=True,
                condition=IfCondition(LaunchConfiguration(group))))
    return LaunchDescription(actions)
