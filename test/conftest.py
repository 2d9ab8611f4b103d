"""Test-suite set-up: DDS stays on this machine, in a domain of this run's own."""

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from watercraft_msgs_py.ros_env import apply_isolated_ros_env  # noqa: E402

# Before anything imports rclpy: localhost discovery, own domain, temp log dir, profile.
apply_isolated_ros_env()


@pytest.fixture
def ros_context():
    """A private, initialised rclpy Context, shut down after the test."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture
def executor(ros_context):
    """A SingleThreadedExecutor on the private context; its nodes are destroyed after."""
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ros_context)
    yield ex
    for node in list(ex.get_nodes()):
        ex.remove_node(node)
        node.destroy_node()
    ex.shutdown()


def shared_data_or_skip(*parts):
    """Path to ../shared/data/<parts>, or skip the test with a clear message."""
    from watercraft_msgs_py.paths import shared_data_dir

    base = shared_data_dir()
    path = base.joinpath(*parts) if base else None
    if path is None or not path.exists():
        pytest.skip(f'shared data {"/".join(parts) or "folder"} not found (../shared/data is '
                    'absent on this machine; the real-data tests need it)')
    return path
