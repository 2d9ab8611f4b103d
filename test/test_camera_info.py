"""CameraInfo fields in and out, without ROS types and with them."""

from types import SimpleNamespace

import pytest
from sensor_msgs.msg import CameraInfo

from watercraft_msgs_py.camera_info import fill_camera_info
from watercraft_msgs_py.camera_info import read_camera_info

K = (500.0, 0.0, 319.5, 0.0, 510.0, 239.5, 0.0, 0.0, 1.0)


def test_fill_then_read_round_trips_and_sets_r_and_p():
    msg = fill_camera_info(CameraInfo(), 640, 480, K, [-0.1, 0.01, 0.0, 0.0, 0.0])
    assert list(msg.r) == [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    assert list(msg.p) == [500.0, 0.0, 319.5, 0.0, 0.0, 510.0, 239.5, 0.0, 0.0, 0.0, 1.0, 0.0]
    info = read_camera_info(msg)
    assert (info.width, info.height, info.k) == (640, 480, K)
    assert info.d == (-0.1, 0.01, 0.0, 0.0, 0.0) and info.distortion_model == 'plumb_bob'


def test_no_distortion_is_written_as_five_zeros_of_plumb_bob():
    msg = fill_camera_info(SimpleNamespace(), 64, 48, K, [], '')
    assert msg.d == [0.0] * 5 and msg.distortion_model == 'plumb_bob'


@pytest.mark.parametrize('fields', [
    {'width': 0, 'height': 480, 'k': K},
    {'width': 640, 'height': 480, 'k': [0.0] * 9},
    {'width': 640, 'height': 480, 'k': (float('nan'),) + K[1:]},
    {'width': 640, 'height': 480, 'k': K[:6]},
])
def test_unusable_camera_info_is_refused(fields):
    with pytest.raises(ValueError):
        read_camera_info(SimpleNamespace(d=[], distortion_model='', **fields))
