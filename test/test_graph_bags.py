"""Graph tests: each bundled bag through the real vision node processes.

The nodes run as their console scripts in this run's isolated domain; `watercraft replay`'s
own machinery plays the bag, records every output and compares it with the bag's
ground-truth sidecar (bags/<name>.truth.json, exact by construction).
"""

from pathlib import Path

import pytest

from watercraft_vision.tools.replay import params_from_truth
from watercraft_vision.tools.replay import run_replay
from watercraft_vision.tools.replay import truth_sidecar
from watercraft_vision.tools.replay_summary import summarise

BAGS = Path(__file__).resolve().parent.parent / 'bags'
NAMES = sorted(p.name for p in BAGS.iterdir() if (p / 'metadata.yaml').is_file())
# obstacle_node keeps an obstacle seen in k of the last n frames (persistence_k = 2): the
# first frame of a bag cannot confirm one yet.
WARM_UP_FRAMES = 1


def test_the_sample_bags_are_there():
    assert {'calm_clear', 'calm_obstacles', 'rough_clear', 'rough_obstacles',
            'turn_crossing'} <= set(NAMES)


@pytest.fixture(scope='module', params=NAMES)
def replayed(request, tmp_path_factory):
    bag = BAGS / request.param
    truth = truth_sidecar(bag)
    out = tmp_path_factory.mktemp('replay') / request.param
    result = run_replay(bag, out, namespace=truth['namespace'], timeout_s=60.0,
                        extra_params=params_from_truth(truth), log=lambda *a: None)
    summary = summarise(out, truth['namespace'], truth)
    return request.param, truth, result, summary


@pytest.mark.graph
def test_every_frame_goes_through_every_node(replayed):
    name, truth, result, summary = replayed
    assert summary['frames_in'] == len(truth['frames'])
    assert summary['problems'] == [], summary['problems']
    assert all(code == 0 for code in result['exit_codes'].values()), result


@pytest.mark.graph
def test_horizon_within_one_percent_of_height_and_half_a_degree(replayed):
    name, truth, _, summary = replayed
    figures = summary['truth']
    assert figures['horizon_found'] == figures['frames']
    assert figures['horizon_row_error_pct_max'] <= 1.0, figures
    assert figures['horizon_angle_error_deg_max'] <= 0.5, figures


@pytest.mark.graph
def test_obstacles_found_with_bearing_within_two_degrees_and_none_on_clear_water(replayed):
    name, truth, _, summary = replayed
    figures = summary['truth']
    if truth['has_obstacles']:
        late_misses = [i for i in figures['missed_frames'] if i >= WARM_UP_FRAMES]
        assert late_misses == [], figures
        assert figures['obstacles_matched'] > 0
        assert figures['bearing_error_deg_max'] <= 2.0, figures
    else:
        assert figures['false_obstacles'] == 0, figures


@pytest.mark.graph
def test_bearing_from_north_combines_compass_and_camera(replayed):
    name, truth, _, summary = replayed
    figures = summary['truth']
    if not truth['has_obstacles']:
        assert figures['enu_bearing_error_deg_max'] is None  # nothing published to compare
        return
    assert figures['enu_bearing_error_deg_max'] is not None, 'no vision/obstacles_enu poses'
    # compass/heading_deg (Float64) has no stamp, so the node pairs each frame with the
    # latest heading received: up to two compass samples from the frame's own time under
    # replay (sampling plus processing). The bound is what the bag's turn allows plus the
    # camera bearing's own error (a box centre is not the object's reference point); a
    # wrong sign or convention would be off by twice the bearing or by 90 degrees.
    compass = truth['compass']
    largest_step = max(abs((b['heading_deg'] - a['heading_deg'] + 180.0) % 360.0 - 180.0)
                       for a, b in zip(compass, compass[1:]))
    bound = 2.0 * largest_step + figures['bearing_error_deg_max'] + 0.1
    assert figures['enu_bearing_error_deg_max'] <= bound, figures
