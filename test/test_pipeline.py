"""Pipeline: stages, the detect JSON record, the water edge."""

import json
import math
import types

import numpy as np
import pytest

from watercraft_vision.core.horizon import horizon_from_points
from watercraft_vision.core.horizon import HorizonResult
from watercraft_vision.core.pipeline import analysis_to_record
from watercraft_vision.core.pipeline import FrameAnalysis
from watercraft_vision.core.pipeline import Pipeline
from watercraft_vision.core.pipeline import water_edge
from watercraft_vision.core.pipeline import water_edge_columns
from watercraft_vision.scenes import make_scene
from watercraft_vision.scenes import ObstacleSpec

RECORD_KEYS = {'image', 'width', 'height', 'horizon', 'water_edge', 'obstacles', 'scale',
               'threshold', 'ms'}


def sky_sea_rgb(width=320, height=240, row=100):
    rgb = np.zeros((height, width, 3), np.uint8)
    rgb[:row] = (120, 170, 230)
    rgb[row:] = (30, 60, 90)
    noise = np.random.default_rng(0).integers(0, 3, rgb.shape, dtype=np.uint8)
    return rgb + noise


def test_water_edge_columns():
    assert water_edge_columns(17) == [0, 8, 16]
    assert water_edge_columns(20) == [0, 8, 16, 19]


def test_water_edge_is_lowered_to_obstacle_feet():
    horizon = horizon_from_points([[0, 50.0], [99, 50.0]], 100, 80)
    ob = types.SimpleNamespace(bbox=(20, 40, 10, 20), foot_row=60.0)
    above = types.SimpleNamespace(bbox=(60, 30, 10, 10), foot_row=40.0)  # foot above horizon
    edge = water_edge(horizon, [ob, above], 100)
    rows = dict((c, r) for c, r in edge)
    assert rows[16] == 50.0 and rows[24] == 60.0 and rows[32] == 50.0
    assert rows[64] == 50.0          # max(horizon, foot): an obstacle never raises it
    assert [c for c, _ in edge][-1] == 99
    assert water_edge(HorizonResult.none(100, 80), [ob], 100) == []


@pytest.mark.parametrize('encoding', ['rgb8', 'bgr8', 'mono8'])
def test_pipeline_on_a_synthetic_frame(encoding):
    rgb = sky_sea_rgb()
    image = {'rgb8': rgb, 'bgr8': rgb[:, :, ::-1], 'mono8': rgb[:, :, 2]}[encoding]
    pipeline = Pipeline({'detect_obstacles': False})
    analysis = pipeline.process(image, encoding)
    assert isinstance(analysis, FrameAnalysis)
    assert (analysis.width, analysis.height) == (320, 240)
    assert analysis.grey.dtype == np.uint8 and analysis.grey.shape == (240, 320)
    assert analysis.horizon.found
    assert abs(analysis.horizon.row_at(160.0) - 100.0) < 1.0
    assert set(analysis.ms) == {'psi', 'horizon', 'water'}
    assert analysis.water_edge[0][0] == 0 and analysis.water_edge[-1][0] == 319
    # The water edge is the water model's, never above the sea horizon.  On this shoreless
    # colour sea the model's shore part takes a thin band of the far water (a known
    # limitation: grey frames fit two regions, colour ones always three).
    assert analysis.water is not None and analysis.water.mask.shape == (240, 320)
    rows = np.array([r for _, r in analysis.water_edge])
    assert rows.min() >= 100.0 - 0.02 * 240 - 1
    assert np.median(rows) <= 100.0 + 0.1 * 240
    if encoding == 'mono8':
        assert np.median(np.abs(rows - 100.0)) <= 3.0
    record = analysis_to_record('frame.png', analysis)
    assert set(record) == RECORD_KEYS
    json.dumps(record)      # serialisable as is
    assert record['obstacles'] == [] and record['scale'] is None
    assert record['horizon'][0][0] == 0.0 and record['horizon'][-1][0] == 319.0


def test_pipeline_with_the_obstacle_stage_reports_the_scene_obstacles():
    # A boat and a buoy on a calm synthetic sea (a seed on which the first frame already
    # shows both): every reported obstacle is one of them, in the record's schema.
    scene = make_scene(2, 320, 240, k1=0.0, sun_glint=0.0, camera_height_m=1.5, obstacles=[
        ObstacleSpec('boat', math.radians(8.0), 35.0),
        ObstacleSpec('buoy', math.radians(-10.0), 20.0)])
    analysis = Pipeline({'camera_height_m': 1.5}).process(scene.image_rgb, 'rgb8',
                                                          scene.camera)
    assert set(analysis.ms) == {'psi', 'horizon', 'water', 'obstacles'}
    record = analysis_to_record('x', analysis)
    assert set(record) == RECORD_KEYS
    json.dumps(record)
    truth = scene.truth['obstacles']
    assert len(record['obstacles']) == len(truth) == 2
    assert record['scale'] > 0 and record['threshold'] > 0
    for ob in record['obstacles']:
        assert set(ob) == {'bbox', 'bearing_rad', 'range_m', 'danger'} and len(ob['bbox']) == 4
        x, y, w, h = ob['bbox']
        assert 0 <= x and x + w <= 320 and 0 <= y and y + h <= 240 and w > 0 and h > 0
        match = min(truth, key=lambda t: abs(t['bearing_rad'] - ob['bearing_rad']))
        assert abs(match['bearing_rad'] - ob['bearing_rad']) < math.radians(0.5)
        tx, _, tw, _ = match['bbox']
        assert x < tx + tw and tx < x + w                 # the columns overlap the truth's
        assert ob['range_m'] == pytest.approx(match['range_m'], rel=0.2)
        assert ob['danger'] == (ob['range_m'] <= 30.0)      # the default danger range
        # The water edge drops to the obstacle's foot inside its box.
        edge = dict((c, r) for c, r in record['water_edge'])
        inside = [c for c in edge if x <= c < x + w]
        assert inside and all(edge[c] >= analysis.horizon.row_at(float(c)) - 1e-3
                              for c in inside)
        assert max(edge[c] for c in inside) > analysis.horizon.row_at(float(x)) + 1.0


def test_pipeline_keeps_temporal_state_and_resets():
    pipeline = Pipeline({'detect_obstacles': False})
    pipeline.process(sky_sea_rgb(), 'rgb8')
    assert pipeline.horizon_detector._last is not None
    pipeline.reset()
    assert pipeline.horizon_detector._last is None


def test_record_without_horizon():
    grey = np.full((48, 64), 128, np.uint8)
    analysis = Pipeline({'detect_obstacles': False,
                         'water': {'variant': 'thesis'}}).process(grey, 'mono8')
    record = analysis_to_record('flat.png', analysis)
    assert record['horizon'] == [] and record['water_edge'] == []
    assert analysis.water is None and 'water' not in analysis.ms


def test_water_variants_and_bad_water_options():
    faithful = Pipeline({'detect_obstacles': False, 'water': {'variant': 'faithful'}})
    assert faithful.water_model.params.variant == 'faithful'
    tuned = Pipeline({'detect_obstacles': False, 'water': {'grid_cols': 32}})
    assert tuned.water_model.params.grid_cols == 32
    with pytest.raises(ValueError, match='water variant'):
        Pipeline({'water': {'variant': 'best'}})
    with pytest.raises(ValueError, match='water option'):
        Pipeline({'water': {'variant': 'improved', 'grid': 3}})


def test_reset_forgets_the_water_warm_start():
    pipeline = Pipeline({'detect_obstacles': False})
    pipeline.process(sky_sea_rgb(), 'rgb8')
    assert pipeline.process(sky_sea_rgb(), 'rgb8').water.warm
    pipeline.reset()
    assert not pipeline.process(sky_sea_rgb(), 'rgb8').water.warm


def test_bad_input_raises():
    with pytest.raises(ValueError):
        Pipeline({'detect_obstacles': False}).process(np.zeros((10, 10, 3), np.uint8), 'yuv')
