"""ament_python package 'watercraft': vision and control of a small robotic boat."""

from glob import glob
import os
import runpy

from setuptools import find_packages
from setuptools import setup

PACKAGE = 'watercraft'

# The one table of nodes (pure data; read without importing the package).
NODES = runpy.run_path(os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                   'watercraft_vision', 'tools', 'node_table.py'))['NODES']


def share(*parts):
    return os.path.join('share', PACKAGE, *parts)


def sample_bags():
    """(share/watercraft/bags/<name>, files) per bundled bag folder (a bag with metadata)."""
    entries = []
    for folder in sorted(glob('bags/*/metadata.yaml')):
        name = os.path.basename(os.path.dirname(folder))
        if name.endswith('_replay'):
            continue  # a replay's output in a working tree, not a sample
        files = sorted(glob(f'bags/{name}/*.mcap') + [folder])
        entries.append((share('bags', name), files))
    return entries


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    package_data={
        'watercraft_vision': ['data/*'],
        'watercraft_control': ['shore/console/static/*'],
    },
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        (share(), ['package.xml']),
        (share('config'), glob('config/*.yaml') + glob('config/*.xml')),
        (share('launch'), glob('launch/*.launch.py')),
        (share('bags'), glob('bags/*.json')),
    ] + sample_bags(),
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
        'pymavlink',
        'aiohttp',
    ],
    zip_safe=True,
    maintainer='watercraft maintainers',
    maintainer_email='watercraft@example.org',
    description='Vision and control for a small robotic watercraft (ROS 2 Jazzy).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            f"{name} = {target.split(':')[0]}:main" for name, target in NODES.items()
        ] + ['watercraft = watercraft_vision.tools.cli:main'],
    },
)
