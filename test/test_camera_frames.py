"""Camera geometry (bearing, range) and REP 103 frame conversions."""

import math
from types import SimpleNamespace

from hypothesis import given
from hypothesis import strategies as st
import numpy as np
import pytest

from watercraft_msgs_py import frames
from watercraft_vision.core.camera import CameraModel
from watercraft_vision.core.camera import horizon_distance_m
from watercraft_vision.core.camera import range_on_flat_sea


def test_bearing_is_positive_left_of_the_optical_axis():
    cam = CameraModel.from_fov(640, 480, 60.0)
    assert cam.bearing_of_column(cam.cx) == pytest.approx(0.0, abs=1e-12)
    assert cam.bearing_of_column(0.0) == pytest.approx(math.radians(30.0), abs=2e-3)
    assert cam.bearing_of_column(639.0) == pytest.approx(-math.radians(30.0), abs=2e-3)


def test_column_of_bearing_inverts_bearing_of_column():
    cam = CameraModel.from_fov(1280, 720, 75.0)
    cols = np.array([0.0, 100.5, 639.5, 1279.0])
    assert np.allclose(cam.column_of_bearing(cam.bearing_of_column(cols)), cols)


def test_distortion_is_undone_before_the_bearing():
    k = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]
    info = SimpleNamespace(width=640, height=480, k=k, d=[-0.3, 0.1, 0.0, 0.0, 0.0],
                           distortion_model='plumb_bob')
    cam = CameraModel.from_camera_info(info)
    # distort an ideal point with OpenCV, then the model must recover its bearing
    import cv2
    ideal_bearing = math.radians(25.0)
    x = -math.tan(ideal_bearing)  # normalised coordinate (left positive bearing)
    pts, _ = cv2.projectPoints(np.array([[x, 0.0, 1.0]]), np.zeros(3), np.zeros(3),
                               cam.K, cam.D)
    u, v = pts.reshape(2)
    assert cam.bearing_of_column(u, v) == pytest.approx(ideal_bearing, abs=1e-4)
    assert abs(-math.atan((u - cam.cx) / cam.fx) - ideal_bearing) > 1e-3  # distortion mattered


def test_camera_info_round_trip_and_bad_info():
    cam = CameraModel.from_fov(640, 480, 60.0)
    info = cam.fill_camera_info(SimpleNamespace())
    again = CameraModel.from_camera_info(info)
    assert np.allclose(again.K, cam.K) and again.width == 640
    with pytest.raises(ValueError, match='focal length'):
        CameraModel.from_camera_info(SimpleNamespace(width=640, height=480, k=[0.0] * 9,
                                                     d=[], distortion_model=''))
    with pytest.raises(ValueError, match='zero size'):
        CameraModel.from_camera_info(SimpleNamespace(width=0, height=480, k=info.k, d=[],
                                                     distortion_model=''))


def test_range_on_a_flat_sea_from_the_depression_angle():
    cam = CameraModel.from_fov(640, 480, 60.0)
    h = 1.5
    # a point 20 m away, seen from 1.5 m: depression atan(1.5 / 20)
    v = 200.0 + cam.fy * (h / 20.0)
    assert range_on_flat_sea(cam.depression_rad(v, 200.0), h) == pytest.approx(20.0)
    assert range_on_flat_sea(cam.depression_rad(190.0, 200.0), h) == math.inf
    cap = horizon_distance_m(h)
    assert cap == pytest.approx(3570.0 * math.sqrt(1.5), rel=0.01)
    assert range_on_flat_sea(1e-9, h, max_range_m=cap) == pytest.approx(cap)


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_heading_and_enu_yaw_are_inverse(heading):
    back = frames.enu_yaw_to_heading_deg(frames.heading_deg_to_enu_yaw(heading))
    assert 0.0 <= back < 360.0
    diff = (back - heading) % 360.0
    assert min(diff, 360.0 - diff) < 1e-6


def test_rep103_conventions_on_the_cardinal_points():
    assert frames.heading_deg_to_enu_yaw(0.0) == pytest.approx(math.pi / 2)   # north
    assert frames.heading_deg_to_enu_yaw(90.0) == pytest.approx(0.0)         # east
    assert frames.heading_deg_to_enu_yaw(270.0) == pytest.approx(math.pi)    # west
    # a target 10 degrees to port while heading 5 degrees: bearing 355 from north
    assert frames.bearing_from_north_deg(5.0, math.radians(10.0)) == pytest.approx(355.0)
    assert frames.wrap_deg_360(-0.0) == 0.0 and frames.wrap_deg_360(360.0) == 0.0


@given(st.floats(-10, 10, allow_nan=False))
def test_yaw_quaternion_round_trip(yaw):
    q = frames.yaw_to_quaternion(yaw)
    assert frames.quaternion_to_yaw(*q) == pytest.approx(frames.wrap_pi(yaw), abs=1e-9) or \
        abs(abs(frames.wrap_pi(yaw)) - math.pi) < 1e-9
