"""Horizon: moment convention, Horizon Measure, both variants on synthetic horizons."""

import math

import cv2
import numpy as np
import pytest

from watercraft_vision.core import horizon as hz
from watercraft_vision.core.camera import CameraModel
from watercraft_vision.core.psi import grey_for_vision
from watercraft_vision.evaluation.baselines import hough_horizon
from watercraft_vision.scenes import make_scene


def line_pixels(length, angle_deg, thickness=1):
    """Pixels of a thin straight line of ``length`` px at ``angle_deg`` (image coordinates)."""
    t = np.arange(length, dtype=float)
    a = math.radians(angle_deg)
    xs = np.concatenate([t * math.cos(a) - k * math.sin(a) for k in range(thickness)])
    ys = np.concatenate([t * math.sin(a) + k * math.cos(a) for k in range(thickness)])
    return xs, ys


def scene(rows_fn, width=320, height=240, sky=170.0, sea=90.0, noise=2.0, seed=0,
          antialias=True):
    """Sky above the rows given per column by ``rows_fn(x)``, sea below (uint8)."""
    rng = np.random.default_rng(seed)
    yy = np.arange(height)[:, None].astype(float)
    boundary = np.asarray(rows_fn(np.arange(width, dtype=float)), float)[None, :]
    # Area coverage of each pixel [y - 0.5, y + 0.5] by the sea (below the boundary).
    cover = np.clip(yy + 0.5 - boundary, 0, 1) if antialias else (yy >= boundary) * 1.0
    img = sky * (1 - cover) + sea * cover + rng.normal(0, noise, (height, width))
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


# --- moment convention ----------------------------------------------------------------


def test_moment_axes_on_a_horizontal_line():
    xs, ys = line_pixels(100, 0.0)
    m = hz.moment_ellipse(xs, ys)
    assert m.m00 == 100
    assert m.theta == pytest.approx(0.0, abs=1e-12)
    assert m.inertia == pytest.approx(m.dxx)
    # b follows the length (the thesis's swapped axes): b = 2 sqrt(var) = L / sqrt(3).
    assert m.b == pytest.approx(2 * math.sqrt((100 ** 2 - 1) / 12.0), rel=1e-9)
    assert m.a == pytest.approx(m.m00 / (math.pi * m.b))
    assert m.horizon_measure == pytest.approx(math.pi * m.b ** 2)
    assert m.horizon_measure == pytest.approx(m.b / m.a * m.m00)


@pytest.mark.parametrize('angle', [5.0, 20.0, -30.0])
def test_moment_theta_is_the_line_angle(angle):
    xs, ys = line_pixels(200, angle)
    m = hz.moment_ellipse(xs, ys)
    assert math.degrees(m.theta) == pytest.approx(angle, abs=1e-6)
    principal = hz.moment_ellipse(xs, ys, 'principal')
    # As written (4.19) the moment is that along -theta: d cos^2(2 theta) for a thin line.
    d = m.dxx + m.dyy
    assert m.inertia == pytest.approx(d * math.cos(2 * math.radians(angle)) ** 2, rel=1e-6)
    assert principal.inertia == pytest.approx(d, rel=1e-9)


def test_thesis_measure_of_a_45_degree_line_collapses():
    xs, ys = line_pixels(150, 45.0)
    assert hz.moment_ellipse(xs, ys).horizon_measure == pytest.approx(0.0, abs=1e-6)
    assert hz.moment_ellipse(xs, ys, 'principal').horizon_measure > 1e4


def test_horizon_measure_prefers_long_straight_components():
    long_x, long_y = line_pixels(200, 2.0, thickness=2)
    short_x, short_y = line_pixels(80, 2.0, thickness=5)         # more pixels per length
    t = np.arange(200.0)
    curly_x, curly_y = 40 * np.cos(t / 32.0), 40 * np.sin(t / 32.0)  # an arc, same count
    hm_long = hz.moment_ellipse(long_x, long_y).horizon_measure
    assert hm_long > hz.moment_ellipse(short_x, short_y).horizon_measure
    assert hm_long > hz.moment_ellipse(curly_x, curly_y).horizon_measure


def test_opencv_moments_match_the_direct_sums():
    img = np.zeros((60, 90), np.uint8)
    cv2.line(img, (5, 20), (85, 34), 1, 3)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(img, connectivity=8)
    (m,) = hz.component_moments(labels, stats, [1])
    ys, xs = np.nonzero(labels == 1)
    direct = hz.moment_ellipse(xs, ys)
    for name in ('m00', 'cx', 'cy', 'dxx', 'dyy', 'dxy', 'theta', 'horizon_measure'):
        assert getattr(m, name) == pytest.approx(getattr(direct, name), rel=1e-6, abs=1e-6)


# --- the detectors on synthetic horizons ---------------------------------------------


@pytest.mark.parametrize('variant', ['faithful', 'improved'])
def test_straight_horizon(variant):
    img = scene(lambda x: 100.0 + 0 * x)
    r = hz.detect_horizon(img, hz.HorizonParams.preset(variant))
    assert r.found and r.variant == variant
    assert r.points[0, 0] == 0 and r.points[-1, 0] == img.shape[1] - 1
    assert np.all(np.diff(r.points[:, 0]) > 0)
    np.testing.assert_allclose(r.row_at([0, 160, 319]), 99.5, atol=1.0)
    assert abs(r.angle_rad) < math.radians(0.3)
    assert 0 < r.confidence <= 1


@pytest.mark.parametrize('variant', ['faithful', 'improved'])
@pytest.mark.parametrize('angle_deg', [-8.0, 4.0])
def test_tilted_horizon(variant, angle_deg):
    slope = math.tan(math.radians(angle_deg))
    img = scene(lambda x: 120.0 + slope * (x - 160))
    r = hz.detect_horizon(img, hz.HorizonParams.preset(variant))
    assert r.found
    assert math.degrees(r.angle_rad) == pytest.approx(angle_deg, abs=0.3)
    assert abs(r.row_at(160.0) - 119.5) < 1.0


@pytest.mark.parametrize('angle_deg', [-23.0, 23.0])
def test_improved_finds_a_horizon_rolled_beyond_20_degrees(angle_deg):
    # A bow camera in a swell rolls its horizon past 20 degrees: within the search.
    slope = math.tan(math.radians(angle_deg))
    img = scene(lambda x: 120.0 + slope * (x - 160))
    r = hz.detect_horizon(img, hz.HorizonParams.improved())
    assert r.found
    assert math.degrees(r.angle_rad) == pytest.approx(angle_deg, abs=0.3)
    assert abs(r.row_at(160.0) - 119.5) < 1.0


def test_improved_is_sub_pixel():
    errors = []
    for k, row in enumerate((80.25, 101.5, 140.75)):
        img = scene(lambda x: row + 0 * x, noise=1.0, seed=k)
        r = hz.detect_improved(img)
        errors.append(abs(r.row_at(160.0) - row))
    assert max(errors) < 0.25


def test_two_phase_break_finds_where_a_haze_ramp_ends():
    # Sky brightening linearly towards the horizon (haze) over 30 rows, the sea flat from
    # row 100 on: the steepest gradient is anywhere up the ramp, the break at its end.
    height, width = 200, 160
    y = np.arange(height, dtype=float)[:, None]
    profile = np.where(y < 70, 100.0, np.where(y < 100, 100.0 + 1.5 * (y - 70), 150.0))
    img = np.repeat(profile, width, axis=1) + np.random.default_rng(0).normal(
        0, 1.0, (height, width))
    xs, ys, gains = hz.refine_two_phase(img, 94.0, 0.0, 8.0)     # a band centred up the ramp
    assert len(xs) > 30 and np.median(gains) > 0.7
    assert abs(np.median(ys) - 99.5) < 0.5       # the ramp's end: the sea begins at row 100
    grey = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    result = hz.detect_improved(grey)
    assert abs(result.row_at(80.0) - 99.5) < 1.0


def test_curved_horizon_is_followed_within_a_few_pixels():
    sag = 6.0
    img = scene(lambda x: 110.0 + sag * ((x - 160) / 160.0) ** 2)
    for variant in ('faithful', 'improved'):
        r = hz.detect_horizon(img, hz.HorizonParams.preset(variant))
        assert r.found
        x = np.arange(0, 320, 8.0)
        truth = 110.0 + sag * ((x - 160) / 160.0) ** 2
        assert np.abs(r.row_at(x) - truth).max() < sag


def test_broken_horizon():
    # The line is fractured: over three short stretches the sea is as bright as the sky for
    # a few rows below the line, so the edge there is missing.
    img = scene(lambda x: 90.0 + 0 * x, noise=1.0).astype(float)
    for start in (70, 160, 250):
        img[90:97, start:start + 4] = 170.0
    img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    for variant in ('faithful', 'improved'):
        r = hz.detect_horizon(img, hz.HorizonParams.preset(variant))
        assert r.found
        assert abs(r.row_at(160.0) - 90.0) < 1.0
        assert abs(math.degrees(r.angle_rad)) < 0.5


def test_faithful_prefers_a_long_wave_crest_improved_the_interface():
    # A faint sea/sky step at row 80 and a long, strong bright streak inside the sea: the
    # literal Horizon Measure takes the streak; the interface criterion the horizon.
    img = scene(lambda x: 80.0 + 0 * x, sky=120.0, sea=105.0, noise=1.0).astype(float)
    img[150:153, 10:310] = 200.0
    img = np.clip(img, 0, 255).astype(np.uint8)
    faithful = hz.detect_horizon(img, hz.HorizonParams.faithful())
    improved = hz.detect_horizon(img, hz.HorizonParams.improved())
    assert abs(faithful.row_at(160.0) - 151.0) < 4.0
    assert abs(improved.row_at(160.0) - 79.5) < 1.0


@pytest.mark.parametrize('variant', ['faithful', 'improved'])
def test_flat_image_has_no_horizon(variant):
    r = hz.detect_horizon(np.full((120, 160), 128, np.uint8), hz.HorizonParams.preset(variant))
    assert not r.found
    assert r.points.shape == (0, 2) and r.confidence == 0.0
    with pytest.raises(ValueError):
        r.row_at(3.0)


@pytest.mark.parametrize('bad', [np.zeros((10, 10, 3), np.uint8), np.zeros((4, 50), np.uint8),
                                 np.zeros((50, 50), np.float32)])
def test_bad_images_raise(bad):
    with pytest.raises(ValueError):
        hz.detect_horizon(bad)


def test_unknown_variant_and_parameters_raise():
    with pytest.raises(ValueError):
        hz.HorizonParams(variant='magic')
    with pytest.raises(ValueError):
        hz.HorizonParams.preset('magic')
    with pytest.raises(ValueError):
        hz.HorizonParams.improved(candidates=0)
    with pytest.raises(ValueError):
        hz.HorizonParams.faithful(blur_sigma=-1.0)
    with pytest.raises(TypeError):
        hz.HorizonParams.improved(no_such_option=1)
    with pytest.raises(TypeError):
        hz.HorizonParams('faithful')           # options are keyword-only


# --- temporal state -------------------------------------------------------------------


def test_prior_breaks_a_tie_towards_the_last_horizon():
    # Two equal interfaces (rows 70 and 170): without a prior the first found wins; with a
    # confident prior near 170 the detector stays there.
    img = np.full((240, 320), 60.0)
    img[70:] = 120.0
    img[170:] = 180.0
    img = (img + np.random.default_rng(0).normal(0, 1, img.shape)).astype(np.uint8)
    near_low = hz.detect_improved(img, prior=(169.5, 1.0))
    near_high = hz.detect_improved(img, prior=(69.5, 1.0))
    assert abs(near_low.row_at(160.0) - 169.5) < 1.0
    assert abs(near_high.row_at(160.0) - 69.5) < 1.0


def test_detector_keeps_and_resets_state():
    det = hz.HorizonDetector()
    img = scene(lambda x: 100.0 + 0 * x)
    first = det.detect(img)
    assert first.found and det._last is not None
    det.reset()
    assert det._last is None
    # Losing the horizon fades the prior instead of holding it.
    det.detect(img)
    conf = det._last[1]
    det.detect(np.full_like(img, 128))
    assert det._last is None or det._last[1] < conf
    faithful = hz.HorizonDetector(hz.HorizonParams.faithful())
    faithful.detect(img)
    assert faithful._last is None


# --- results, geometry, baseline -------------------------------------------------------


def test_result_helpers():
    pts = [[319, 52.0], [0, 20.0], [160, 36.0]]
    r = hz.horizon_from_points(pts, 320, 240)
    assert r.found
    np.testing.assert_array_equal(r.points[:, 0], [0, 160, 319])
    assert r.row_at(80.0) == pytest.approx(28.0)
    assert r.row_at(-10.0) == pytest.approx(19.0)      # extrapolated on the end segment
    assert r.angle_rad == pytest.approx(math.atan(0.1), abs=1e-3)
    empty = hz.horizon_from_points([], 320, 240)
    assert not empty.found and empty.width == 320
    none = hz.HorizonResult.none(64, 48)
    assert not none.found and none.height == 48


def test_camera_attitude_roll_and_pitch():
    camera = CameraModel.from_fov(640, 480, 60.0)
    level = hz.horizon_from_points([[0, camera.cy], [639, camera.cy]], 640, 480)
    roll, pitch = hz.camera_attitude(level, camera)
    assert roll == pytest.approx(0.0, abs=1e-12) and pitch == pytest.approx(0.0, abs=1e-12)
    # The horizon rising to the right: the camera rolled left side up (positive roll).
    tilted = hz.horizon_from_points([[0, 260.0], [639, 220.0]], 640, 480)
    roll, _ = hz.camera_attitude(tilted, camera)
    assert roll > 0 and roll == pytest.approx(math.atan(40 / 639.0), rel=1e-6)
    # The horizon 50 rows above the centre: nose down by atan(50 / fy).
    up = hz.horizon_from_points([[0, camera.cy - 50], [639, camera.cy - 50]], 640, 480)
    _, pitch = hz.camera_attitude(up, camera)
    assert pitch == pytest.approx(math.atan(50 / camera.fy), rel=1e-9)
    assert hz.camera_attitude(up)[1] is None
    with pytest.raises(ValueError):
        hz.camera_attitude(hz.HorizonResult.none(640, 480))


def test_hough_baseline_finds_a_clean_line():
    img = scene(lambda x: 130.0 + 0.05 * x, noise=1.0)
    r = hough_horizon(img)
    assert r.found
    assert abs(r.row_at(160.0) - (130.0 + 8.0 - 0.5)) < 1.5
    assert not hough_horizon(np.full((100, 100), 7, np.uint8)).found


def test_synthetic_scenes_improved_within_half_a_pixel():
    worst = []
    for seed in range(4):
        sc = make_scene(seed, width=320, height=240, roll_deg=2.0 * (seed - 1.5),
                               water='sea' if seed % 2 else 'lake')
        r = hz.HorizonDetector().detect(grey_for_vision(sc.image_rgb, 'rgb8'))
        truth = np.asarray(sc.truth['horizon'], float)
        worst.append(np.abs(r.row_at(truth[:, 0]) - truth[:, 1]).max())
    assert max(worst) < 0.5
