"""ament_python package 'watercraft': vision and control of a small robotic boat."""

from glob import glob
import os

from setuptools import find_packages
from setuptools import setup

PACKAGE = 'watercraft'

NODES = {
    'psi_node': 'watercraft_vision.nodes.psi_node',
    'horizon_node': 'watercraft_vision.nodes.horizon_node',
    'obstacle_node': 'watercraft_vision.nodes.obstacle_node',
    'overlay_node': 'watercraft_vision.nodes.overlay_node',
    'heading_node': 'watercraft_control.nodes.heading_node',
    'thrust_node': 'watercraft_control.nodes.thrust_node',
    'safety_node': 'watercraft_control.nodes.safety_node',
}


def share(*parts):
    return os.path.join('share', PACKAGE, *parts)


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    package_data={
        'watercraft_vision': ['data/*'],
    },
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        (share(), ['package.xml']),
        (share('config'), glob('config/*.yaml') + glob('config/*.xml')),
        (share('launch'), glob('launch/*.launch.py')),
        (share('bags'), glob('bags/*.json')),
    ],
    # The ROS wheels (rclpy, message packages) are deliberately not listed: on a ROS
    # install they come from apt and pip must not pull PyPI wheels over them.  See
    # requirements-ros-wheels.txt for a plain machine.
    install_requires=[
        'numpy',
        'opencv-python-headless',
        'pyserial',
        'pyyaml',
        'rosbags',
        'mcap',
        'tqdm',
    ],
    zip_safe=True,
    maintainer='watercraft maintainers',
    maintainer_email='watercraft@example.org',
    description='Vision and control for a small robotic watercraft (ROS 2 Jazzy).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [f'{name} = {module}:main' for name, module in NODES.items()]
        + ['watercraft = watercraft_msgs_py.cli:main'],
    },
)
