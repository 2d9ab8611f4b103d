"""The sky/shore/water model on scenes drawn here: sky, a textured shore band, water, a boat."""

import dataclasses

import cv2
import numpy as np
import pytest

from watercraft_vision.core.water import edge as edge_ops
from watercraft_vision.core.water import WaterModel
from watercraft_vision.core.water import WaterParams
from watercraft_vision.core.water import WaterResult
from watercraft_vision.core.water.em import band_priors
from watercraft_vision.core.water.em import fit
from watercraft_vision.core.water.features import area_resize
from watercraft_vision.core.water.features import exact_area_mean
from watercraft_vision.core.water.features import grid_features

WIDTH, HEIGHT = 320, 240


def shore_line(width=WIDTH):
    """The true water edge of the drawn scene: a gently uneven shoreline, rows 110 to 126."""
    x = np.arange(width)
    return (118 + 8 * np.sin(x / 37.0)).astype(int)


def draw_scene(seed=0, boat=True, grey=False):
    """An RGB frame: bright sky, textured green-brown shore, blue-grey water with waves."""
    rng = np.random.default_rng(seed)
    img = np.zeros((HEIGHT, WIDTH, 3), np.float64)
    rows = np.arange(HEIGHT)[:, None] + np.zeros((1, WIDTH))
    edge = shore_line()[None, :]
    sky = rows < 70
    shore = (rows >= 70) & (rows < edge)
    water = rows >= edge
    sky_colour = np.array([170, 200, 235]) + rows[:, :, None] * np.array([0.3, 0.2, 0.0])
    img = np.where(sky[:, :, None], sky_colour, img)
    leaves = rng.normal(0, 28, (HEIGHT, WIDTH, 1)) + np.array([60, 95, 45])
    img = np.where(shore[:, :, None], leaves, img)
    waves = 6 * np.sin(rows / 3.0 + rng.uniform(0, 6)) + rng.normal(0, 4, (HEIGHT, WIDTH))
    water_colour = np.array([70, 95, 120]) + waves[:, :, None] - 0.1 * (rows[:, :, None] - 120)
    img = np.where(water[:, :, None], water_colour, img)
    if boat:
        img[160:178, 150:200] = [235, 235, 230]     # hull
        img[150:160, 165:185] = [40, 40, 45]        # cabin
    img = np.clip(img, 0, 255).astype(np.uint8)
    if grey:
        return img.mean(axis=2).astype(np.uint8)
    return img


def edge_errors(result):
    return np.abs(result.edge_rows - shore_line())


def test_colour_scene_edge_mask_and_boat():
    result = WaterModel().segment(draw_scene())
    assert isinstance(result, WaterResult)
    assert result.mask.shape == (HEIGHT, WIDTH) and result.mask.dtype == np.uint8
    assert set(np.unique(result.mask)) <= {0, 255}
    errors = edge_errors(result)
    assert np.median(errors) <= 3.0, np.median(errors)
    assert np.percentile(errors, 90) <= 8.0
    # The mask is water below the edge and not above it.
    assert result.mask[HEIGHT - 1].all() and not result.mask[40].any()
    # The boat is a non-water blob inside the water, and the mask leaves it out.
    boxes = [b.bbox for b in result.blobs]
    assert any(x <= 160 and x + w >= 190 and y <= 165 and y + h >= 172
               for x, y, w, h in boxes), boxes
    assert result.mask[168, 175] == 0
    assert 0.0 < result.confidence <= 1.0


def test_refined_edge_is_not_the_grid_staircase():
    image = draw_scene(boat=False)
    faithful = WaterModel(WaterParams.faithful()).segment(image)
    improved = WaterModel(WaterParams.improved()).segment(image)
    cell = HEIGHT / WaterParams.faithful().grid_rows
    # The faithful edge is the grid's: whole cells only.
    assert np.allclose(faithful.edge_rows / cell, np.round(faithful.edge_rows / cell))
    assert np.median(edge_errors(improved)) < np.median(edge_errors(faithful))


def test_grey_input_degrades_gracefully():
    result = WaterModel().segment(draw_scene(grey=True, boat=False))
    assert result.mask.shape == (HEIGHT, WIDTH)
    assert np.median(edge_errors(result)) <= 4.0


def test_posteriors_hold_no_denormal_numbers():
    # Far from two of the parts, a cell's share of them falls below float32's smallest
    # normal number; such denormals make every later product and blur many times slower,
    # so the shares are held at a tiny normal floor instead.
    params = WaterParams.improved()
    features = grid_features(draw_scene(), params, 'rgb8')
    rows, cols = features.grid_shape
    bands = np.stack([np.full(cols, 0.3 * rows), np.full(cols, 0.5 * rows)])
    state = fit(features, band_priors(features.grid_shape, bands), params)
    tiny = np.finfo(np.float32).tiny
    assert np.all((state.posteriors == 0) | (state.posteriors >= tiny))
    # And the parts still take their regions: sky on top, water at the bottom.
    winner = np.argmax(state.posteriors, axis=2)
    assert (winner[:int(0.25 * rows)] == 0).mean() > 0.9
    assert (winner[int(0.75 * rows):] == 2).mean() > 0.9


def test_bgr_encoding_matches_rgb():
    rgb = draw_scene(boat=False)
    a = WaterModel().segment(rgb, encoding='rgb8')
    b = WaterModel().segment(np.ascontiguousarray(rgb[:, :, ::-1]), encoding='bgr8')
    assert np.array_equal(a.edge_rows, b.edge_rows)


def test_warm_start_and_reset():
    model = WaterModel()
    first = model.segment(draw_scene(seed=1))
    second = model.segment(draw_scene(seed=2))
    assert not first.warm and second.warm
    assert second.iterations <= model.params.warm_iterations
    assert np.median(edge_errors(second)) <= 3.0
    model.reset()
    assert not model.segment(draw_scene(seed=3)).warm
    # A frame of another size starts cold.
    small = draw_scene(seed=4)[::2, ::2]
    assert not model.segment(np.ascontiguousarray(small)).warm


class Line:
    """A horizon stand-in (the duck type the model reads)."""

    found = True
    confidence = 1.0

    def __init__(self, row):
        self.row = row

    def row_at(self, x):
        return np.full(np.shape(x), float(self.row))


def test_horizon_prior_rules_out_water_above_it():
    # A sky-coloured lake: without a prior the bright band at rows 90 to 118 reads as water.
    image = draw_scene(boat=False)
    image[70:118] = [80, 100, 125]
    result = WaterModel().segment(image, horizon=Line(118))
    top = WaterParams.improved().horizon_margin * HEIGHT
    assert (result.edge_rows >= 118 - top - HEIGHT / 48 - 1).all()


@pytest.mark.parametrize('image, message', [
    (np.zeros((240, 320, 3), np.float32), 'uint8'),
    (np.zeros((240, 320, 2), np.uint8), 'image'),
    (np.zeros((10, 320, 3), np.uint8), 'too small'),
    (np.zeros((240, 320, 5), np.uint8), 'image'),
])
def test_bad_images_are_refused_clearly(image, message):
    with pytest.raises(ValueError, match=message):
        WaterModel().segment(image)


def test_bad_input_keeps_the_warm_start():
    model = WaterModel()
    model.segment(draw_scene(seed=1))
    with pytest.raises(ValueError):
        model.segment(draw_scene(seed=2), encoding='yuv422')
    assert model.segment(draw_scene(seed=3)).warm


def test_bad_psi_is_refused():
    with pytest.raises(ValueError, match='PSI'):
        WaterModel(WaterParams.improved(use_psi=True)).segment(
            draw_scene(), psi=np.zeros((10, 10), np.uint8))


def test_params_presets_and_validation():
    faithful, improved = WaterParams.faithful(), WaterParams.improved()
    assert faithful.variant == 'faithful' and not faithful.refine_edge
    assert improved.variant == 'improved' and improved.refine_edge
    assert WaterParams.preset('faithful', grid_cols=32).grid_cols == 32
    with pytest.raises(dataclasses.FrozenInstanceError):
        improved.grid_cols = 10
    with pytest.raises(TypeError):
        WaterParams(64)      # keyword-only
    for bad in ({'grid_cols': 4}, {'edge_median_px': 4}, {'warm_blend': 2.0},
                {'outlier_density': 0.0}, {'water_start': 1.0}):
        with pytest.raises(ValueError):
            WaterParams.improved(**bad)
    with pytest.raises(ValueError, match='preset'):
        WaterParams.preset('best')
    with pytest.raises(TypeError):
        WaterModel({'grid_cols': 64})


def test_edge_points_sample_the_columns():
    result = WaterModel().segment(draw_scene())
    points = result.edge_points(step=8)
    assert points[0][0] == 0 and points[-1][0] == WIDTH - 1
    assert all(b[0] - a[0] <= 8 for a, b in zip(points, points[1:]))
    assert points[3][1] == pytest.approx(result.edge_rows[24])


def test_log_sum_exp_matches_logaddexp_far_and_near():
    rng = np.random.default_rng(5)
    a, b = rng.normal(0, 30, 1000), rng.normal(0, 30, 1000)
    c = np.full(1000, -3.0)
    expected = np.logaddexp(np.logaddexp(a, b), c)
    np.testing.assert_allclose(edge_ops.log_sum_exp(a, b, c), expected, rtol=1e-12, atol=1e-12)
    assert edge_ops.log_sum_exp(np.array([-1e4]), np.array([0.0]))[0] == pytest.approx(0.0)


def test_colour_in_band_is_the_pixels_converted():
    image = draw_scene()
    features = grid_features(image, WaterParams.improved(), 'rgb8')
    rng = np.random.default_rng(6)
    columns = np.sort(rng.choice(WIDTH, 40, replace=False))
    rows = rng.integers(0, HEIGHT, (7, 40))
    got = features.colour_in_band(rows, columns)
    expected = cv2.cvtColor(image, cv2.COLOR_RGB2YCrCb)[rows, columns[None, :]]
    assert np.array_equal(got, expected)


@pytest.mark.parametrize('shape', [(480, 640), (480, 640, 3), (720, 1280, 4), (384, 512, 3),
                                   (96, 128, 3), (144, 128), (320, 640, 3), (1080, 1920)])
def test_area_means_are_opencvs_to_the_bit(shape):
    # Whole blocks of 3 x 2 px and more by block sums, the others (a 2 x 2 block, a
    # fractional factor) by OpenCV itself: either way OpenCV's numbers.
    rng = np.random.default_rng(7)
    for image in (rng.integers(0, 256, shape, dtype=np.uint8),
                  np.where(rng.random(shape) < 0.5, 0, 255).astype(np.uint8)):
        expected = cv2.resize(image, (64, 48), interpolation=cv2.INTER_AREA)
        got = area_resize(image, (64, 48))
        assert got.dtype == np.uint8 and np.array_equal(got, expected)
        if image.ndim == 2:
            grey = image.astype(np.float32)
            mean = exact_area_mean(grey, (64, 48), 255)
            if mean is not None:
                assert np.array_equal(mean, cv2.resize(grey, (64, 48),
                                                       interpolation=cv2.INTER_AREA))
                squares = image.astype(np.uint16) ** 2
                mean_sq = exact_area_mean(grey, (64, 48), 255 ** 2, squares=True)
                assert np.array_equal(np.rint(mean_sq), cv2.resize(
                    squares, (64, 48), interpolation=cv2.INTER_AREA))
    assert (exact_area_mean(image, (64, 48), 255) is None) == \
        (shape[0] % 48 != 0 or shape[1] % 64 != 0 or shape[:2] == (96, 128))


@pytest.mark.parametrize('height, width', [(480, 640), (720, 1280), (384, 512), (96, 128),
                                           (320, 640)])
def test_full_mask_holes_are_the_whole_frames_upsampling(height, width):
    # The holes upsampled over their own box (whole blocks per cell) or the whole frame
    # (other sizes) leave the mask as the whole frame's bilinear upsampling does.
    rng = np.random.default_rng(8)
    for trial in range(200):
        holes = np.zeros((48, 64), bool)
        for _ in range(rng.integers(1, 5)):
            r, c = rng.integers(0, 48), rng.integers(0, 64)
            holes[r:r + rng.integers(1, 5), c:c + rng.integers(1, 6)] = True
        edge = rng.random(width) * height * 0.5
        up = cv2.resize(holes.astype(np.uint8) * np.uint8(255), (width, height),
                        interpolation=cv2.INTER_LINEAR)
        expected = (np.arange(height)[:, None] >= np.ceil(edge - 1e-6)[None, :]) & (up < 128)
        got = edge_ops.full_mask(edge, holes, height, width)
        assert np.array_equal(got, expected.astype(np.uint8) * 255)
