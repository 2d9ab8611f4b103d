"""Synthetic scenes: deterministic, and their ground truth agrees with the camera geometry."""

import json
import math

import numpy as np
import pytest

from watercraft_vision.core.camera import range_on_flat_sea
from watercraft_vision.scenes import crossing_turn_sequence
from watercraft_vision.scenes import horizon_dip_rad
from watercraft_vision.scenes import LABEL_FIRST_OBSTACLE
from watercraft_vision.scenes import LABEL_WATER
from watercraft_vision.scenes import make_scene
from watercraft_vision.scenes import make_sequence
from watercraft_vision.scenes import ObstacleSpec
from watercraft_vision.scenes import random_obstacles
from watercraft_vision.scenes import turn_profile

W, H = 320, 240


def test_same_seed_same_scene_and_other_seed_differs():
    a = make_scene(11, W, H, obstacles=2)
    b = make_scene(11, W, H, obstacles=2)
    c = make_scene(12, W, H, obstacles=2)
    assert a.image_rgb.dtype == np.uint8 and a.image_rgb.shape == (H, W, 3)
    assert np.array_equal(a.image_rgb, b.image_rgb)
    assert json.dumps(a.truth, sort_keys=True) == json.dumps(b.truth, sort_keys=True)
    assert np.mean(np.abs(a.image_rgb.astype(int) - c.image_rgb.astype(int))) > 3.0


def test_truth_is_json_and_in_detect_conventions():
    scene = make_scene(3, W, H, obstacles=[ObstacleSpec('buoy', 0.1, 20.0)])
    truth = json.loads(json.dumps(scene.truth))
    assert truth['width'] == W and truth['height'] == H
    xs = [p[0] for p in truth['horizon']]
    assert xs[0] == 0 and xs[-1] == W - 1 and xs == sorted(xs)
    (ob,) = truth['obstacles']
    x, y, w, h = ob['bbox']
    assert all(isinstance(v, int) for v in ob['bbox']) and w > 0 and h > 0
    assert ob['kind'] == 'buoy' and ob['range_m'] == pytest.approx(20.0)
    assert ob['bearing_rad'] == pytest.approx(0.1)


@pytest.mark.parametrize('roll_deg, pitch_deg, k1', [(0.0, 0.0, 0.0), (4.0, -2.0, -0.04),
                                                      (-3.0, 3.0, -0.12)])
def test_horizon_truth_matches_rendered_sky_water_boundary(roll_deg, pitch_deg, k1):
    scene = make_scene(5, W, H, roll_deg=roll_deg, pitch_deg=pitch_deg, k1=k1)
    rows = scene.horizon_rows()
    first_water = np.argmax(scene.labels == LABEL_WATER, axis=0)
    # the label says water where the pixel centre lies below the horizon cone
    assert np.array_equal(first_water, np.ceil(rows).astype(int))
    # and the picture agrees: sky above is brighter in blue than the water below
    blue = scene.image_rgb[:, :, 2].astype(float)
    cols = np.arange(W)
    above = blue[np.clip(np.floor(rows).astype(int) - 3, 0, H - 1), cols]
    below = blue[np.clip(np.ceil(rows).astype(int) + 3, 0, H - 1), cols]
    assert np.median(above - below) > 20


def test_horizon_angle_is_minus_roll_and_row_follows_pitch():
    h = 2.0
    for roll_deg, pitch_deg in ((5.0, 0.0), (-2.5, 2.0), (0.0, -3.0)):
        scene = make_scene(1, W, H, roll_deg=roll_deg, pitch_deg=pitch_deg, k1=0.0,
                           camera_height_m=h, clouds=0.0)
        cam = scene.camera
        truth = scene.truth
        assert truth['horizon_angle_rad'] == pytest.approx(-math.radians(roll_deg), abs=1e-4)
        dip = horizon_dip_rad(h)
        # rolling turns the image about the principal point, so the centre row is that of
        # the unrolled camera: the horizon is (pitch - dip) above the optical axis
        expected = cam.cy - cam.fy * math.tan(math.radians(pitch_deg) - dip) / math.cos(
            math.radians(roll_deg))
        assert truth['horizon_row_center'] == pytest.approx(expected, abs=0.05)


def test_distortion_bends_the_horizon_gently():
    straight = make_scene(2, W, H, pitch_deg=4.0, k1=0.0, clouds=0.0)
    bent = make_scene(2, W, H, pitch_deg=4.0, k1=-0.1, clouds=0.0)
    r0 = np.array(straight.truth['horizon'])[:, 1]
    r1 = np.array(bent.truth['horizon'])[:, 1]
    assert np.ptp(r0) < 0.05
    # barrel distortion pulls the ends of an off-centre line toward the centre row
    assert 0.5 < r1[0] - r1[len(r1) // 2] < 0.02 * H


def test_obstacle_truth_agrees_with_camera_geometry():
    h = 1.5
    specs = [ObstacleSpec('buoy', math.radians(12.0), 25.0, style=0),
             ObstacleSpec('boat', math.radians(-15.0), 60.0, style=0),
             ObstacleSpec('swimmer', math.radians(2.0), 14.0, style=1)]
    scene = make_scene(8, 640, 480, obstacles=specs, k1=0.0, camera_height_m=h)
    cam = scene.camera
    obs = scene.truth['obstacles']
    assert [o['kind'] for o in obs] == ['buoy', 'swimmer', 'boat']   # left to right
    horizon_row = scene.truth['horizon_row_center']
    for ob in obs:
        x, y, w, hgt = ob['bbox']
        # bearing of the foot column (-atan((u - cx) / fx)) is the camera-frame bearing,
        # which at zero roll and pitch is the level bearing
        assert cam.bearing_of_column(ob['foot_col']) == pytest.approx(ob['bearing_rad'],
                                                                      abs=1e-9)
        assert x <= ob['foot_col'] <= x + w - 1
        assert y + hgt - 1 == pytest.approx(ob['foot_row'], abs=1.0)
        # centre of the box: what a detector reports, within a small fraction of a degree
        centre_bearing = cam.bearing_of_column(x + (w - 1) / 2.0)
        assert abs(centre_bearing - ob['bearing_rad']) < math.radians(0.3)
        # range from the depression of the foot below the horizon, on a flat sea
        dep = cam.depression_rad(ob['foot_row'], horizon_row)
        assert range_on_flat_sea(dep, h) == pytest.approx(ob['range_m'], rel=0.03)
        label = scene.labels == (LABEL_FIRST_OBSTACLE + obs.index(ob))
        ys, xs = np.nonzero(label)
        assert label.sum() == ob['area_px'] > 0
        assert xs.min() == x and xs.max() == x + w - 1 and ys.min() == y
        assert ob['visible_fraction'] == pytest.approx(1.0, abs=1e-6)


def test_obstacles_differ_from_water_in_colour():
    scene = make_scene(4, 640, 480, obstacles=[ObstacleSpec('buoy', 0.0, 20.0, style=0)],
                       sun_glint=0.0)
    ob = scene.truth['obstacles'][0]
    inside = scene.labels == LABEL_FIRST_OBSTACLE
    water = scene.labels == LABEL_WATER
    diff = np.abs(scene.image_rgb[inside].mean(0) - scene.image_rgb[water].mean(0))
    assert diff.max() > 60, (ob, diff)


def test_occluded_obstacle_reports_visible_fraction():
    specs = [ObstacleSpec('boat', 0.0, 60.0, style=2), ObstacleSpec('buoy', 0.0, 20.0, style=0)]
    scene = make_scene(6, W, H, obstacles=specs)
    by_kind = {o['kind']: o for o in scene.truth['obstacles']}
    assert by_kind['buoy']['visible_fraction'] == pytest.approx(1.0, abs=1e-6)
    assert 0.0 < by_kind['boat']['visible_fraction'] < 0.95


def test_obstacle_outside_the_view_is_not_in_truth():
    scene = make_scene(7, W, H, obstacles=[ObstacleSpec('buoy', math.radians(120), 20.0)])
    assert scene.truth['obstacles'] == []
    assert not np.any(scene.labels >= LABEL_FIRST_OBSTACLE)


def test_water_edge_is_lowered_to_obstacle_feet():
    scene = make_scene(9, W, H, obstacles=[ObstacleSpec('buoy', 0.0, 15.0, style=0)])
    (ob,) = scene.truth['obstacles']
    x, _, w, _ = ob['bbox']
    for col, row in scene.truth['water_edge']:
        horizon = scene.horizon_rows([col])[0]
        if x <= col < x + w:
            assert row == pytest.approx(max(horizon, ob['foot_row']))
        else:
            assert row == pytest.approx(horizon)


def test_rough_water_has_more_texture_than_calm():
    def texture(scene):
        grey = scene.image_rgb[:, :, 2].astype(float)
        gy = np.abs(np.diff(grey, axis=0))
        water = (scene.labels[1:] == LABEL_WATER) & (scene.labels[:-1] == LABEL_WATER)
        return gy[water].mean()

    calm = make_scene(10, W, H, sea_state='calm', sun_glint=0.0, noise_sigma=0.0)
    rough = make_scene(10, W, H, sea_state='rough', sun_glint=0.0, noise_sigma=0.0)
    assert texture(calm) > 0.3          # not a flat colour
    assert texture(rough) > 1.3 * texture(calm)


def test_lake_and_sea_look_different():
    sea = make_scene(13, W, H, water='sea')
    lake = make_scene(13, W, H, water='lake')
    ws, wl = sea.labels == LABEL_WATER, lake.labels == LABEL_WATER
    # a lake's body colour is greener than the sea's
    g_minus_b = lambda s, m: float(s.image_rgb[m][:, 1].mean() - s.image_rgb[m][:, 2].mean())  # noqa
    assert g_minus_b(lake, wl) > g_minus_b(sea, ws) + 5


def test_sun_glint_brightens_the_water():
    plain = make_scene(14, W, H, sun_glint=0.0, sun_azimuth_deg=0.0, sun_elevation_deg=20.0)
    glint = make_scene(14, W, H, sun_glint=1.0, sun_azimuth_deg=0.0, sun_elevation_deg=20.0)
    water = plain.labels == LABEL_WATER
    assert (glint.image_rgb[water] >= 250).all(axis=1).sum() > \
        (plain.image_rgb[water] >= 250).all(axis=1).sum() + 20


@pytest.mark.parametrize('kwargs', [{'water': 'pond'}, {'sea_state': 'storm'},
                                    {'clouds': 1.5}, {'camera_height_m': 0.0},
                                    {'obstacles': [ObstacleSpec('whale', 0.0, 20.0)]},
                                    {'obstacles': [ObstacleSpec('buoy', 0.0, -3.0)]}])
def test_bad_arguments_raise_value_error(kwargs):
    with pytest.raises(ValueError):
        make_scene(0, 64, 48, **kwargs)


def test_random_obstacles_are_separated_and_in_view():
    specs = random_obstacles(3, 4, camera_hfov_deg=60.0)
    bearings = sorted(s.bearing_rad for s in specs)
    assert len(specs) == 4
    assert min(np.diff(bearings)) > math.radians(8) - 1e-9
    assert max(abs(b) for b in bearings) < math.radians(30)
    assert specs == random_obstacles(3, 4, camera_hfov_deg=60.0)


def test_turn_profile_is_smooth_and_takes_the_short_way():
    prof = turn_profile(350.0, 20.0, 1.0, 3.0)
    assert prof(0.0) == pytest.approx(350.0)
    assert prof(2.0) == pytest.approx(5.0)
    assert prof(5.0) == pytest.approx(20.0)
    eps = 1e-3
    assert abs(prof(1.0 + eps) - prof(1.0)) < 1e-4   # zero yaw rate at the ends


def test_sequence_frames_follow_heading_and_move_the_waves():
    scenes = make_sequence(2, n_frames=3, fps=5.0, width=160, height=120,
                           heading_profile=lambda t: 10.0 + 20.0 * t)
    assert [s.truth['time_s'] for s in scenes] == pytest.approx([0.0, 0.2, 0.4])
    assert [s.heading_deg for s in scenes] == pytest.approx([10.0, 14.0, 18.0])
    assert not np.array_equal(scenes[0].image_rgb, scenes[1].image_rgb)


def test_crossing_turn_sequence_obstacle_crosses_the_bow():
    scenes, profile = crossing_turn_sequence(4, n_frames=5, fps=5.0, width=320, height=240)
    bearings = [s.truth['obstacles'][0]['bearing_rad'] for s in scenes]
    assert bearings[0] < 0 < bearings[-1]
    assert all(b1 > b0 for b0, b1 in zip(bearings, bearings[1:]))
    for s in scenes:
        ob = s.truth['obstacles'][0]
        assert s.heading_deg == pytest.approx(profile(s.time_s))
        # bearing from north = heading minus the relative bearing (REP 103, left positive)
        expected = (s.heading_deg - math.degrees(ob['bearing_rad'])) % 360.0
        assert ob['bearing_from_north_deg'] == pytest.approx(expected)
