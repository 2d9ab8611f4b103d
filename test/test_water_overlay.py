"""The free water in pictures: translucent mask, edge line and legend."""

import numpy as np

from watercraft_vision.core.horizon import horizon_from_points
from watercraft_vision.drawing import inputs as overlay_inputs
from watercraft_vision.drawing import overlay

W, H = 400, 240


def frame():
    bgr = np.zeros((H, W, 3), np.uint8)
    bgr[:] = (90, 90, 90)
    return bgr


def water_analysis(edge_row=150):
    mask = np.zeros((H, W), np.uint8)
    mask[edge_row:] = 255
    edge = [[x, float(edge_row)] for x in range(0, W, 8)] + [[W - 1, float(edge_row)]]
    return overlay_inputs.build_analysis(W, H, [[0, 40.0], [W - 1, 40.0]], None, None, edge,
                                         mask)


def test_water_is_translucent_and_the_edge_a_line_with_a_legend():
    image = frame()
    out = overlay.draw_overlay(image, water_analysis())
    # Tinted toward blue below the edge, the scene still showing; untouched above.
    water_px = out[200, 20].astype(int)
    assert water_px[0] > 90 and water_px[2] < 90 and water_px[2] > 30
    assert np.array_equal(out[120, 20], image[120, 20])
    # The edge is drawn as a line at row 150.
    column = out[146:155, 100].astype(int)
    assert any(px[1] > 150 and px[0] < 100 for px in column)
    # The legend in the top right corner names what is drawn.
    corner = out[:40, W - 120:]
    assert (corner != image[:40, W - 120:]).any()
    assert np.array_equal(out[50:100, :60], image[50:100, :60])


def test_analysis_without_water_draws_no_tint():
    image = frame()
    analysis = overlay_inputs.build_analysis(W, H, [[0, 40.0], [W - 1, 40.0]])
    assert analysis.water_mask is None
    # the thesis edge (the horizon, no obstacles) when no water edge is given
    assert all(r == 40.0 for _, r in analysis.water_edge)
    out = overlay.draw_overlay(image, analysis)
    assert np.array_equal(out[200, 20], image[200, 20])


def test_the_water_result_of_a_pipeline_frame_is_drawn():
    from types import SimpleNamespace

    mask = np.zeros((H, W), np.uint8)
    mask[160:] = 255
    analysis = SimpleNamespace(horizon=horizon_from_points([[0, 40.0], [W - 1, 40.0]], W, H),
                               water_edge=[], obstacles=None,
                               water=SimpleNamespace(mask=mask))
    out = overlay.draw_overlay(frame(), analysis)
    assert out[200, 20, 0] > 90 and out[120, 20, 0] == 90

