"""Drawing the obstacle step: boxes, mask tint, OT trace plot."""

import numpy as np
import pytest

from watercraft_vision.core.obstacles import Obstacle
from watercraft_vision.core.obstacles import ObstacleResult
from watercraft_vision.drawing.overlay import draw_obstacles
from watercraft_vision.drawing.plots import plot_otsu_trace


def result_with_one():
    mask = np.zeros((120, 160), np.uint8)
    mask[60:70, 40:60] = 255
    ob = Obstacle((40, 60, 20, 10), 69.0, 0.1, 12.0, 200)
    return ObstacleResult([ob], mask, 2.0, 5.5, np.array([1.0, 2.0, 3.0]),
                          np.array([5.0, 5.5, 4.0]))


def test_draw_obstacles_boxes_and_tints():
    canvas = np.zeros((120, 160, 3), np.uint8)
    out = draw_obstacles(canvas, result_with_one())
    assert out is canvas
    assert (canvas[65, 50] > 0).any()                 # mask tinted
    assert tuple(canvas[60, 40]) != (0, 0, 0)         # box corner drawn
    assert not canvas[5:40, :100].any()               # nothing far from the box and text
    with pytest.raises(ValueError):
        draw_obstacles(np.zeros((10, 10), np.uint8), result_with_one())


def test_plot_otsu_trace_marks_the_choice():
    img = plot_otsu_trace(result_with_one(), 300, 200)
    assert img.shape == (200, 300, 3) and img.dtype == np.uint8
    red = (img[:, :, 2] > 200) & (img[:, :, 1] < 80) & (img[:, :, 0] < 80)
    assert red.any()                                  # the chosen point's circle
    flat = plot_otsu_trace(ObstacleResult.empty(10, 10))
    assert flat.shape == (420, 640, 3)
    none = ObstacleResult([], np.zeros((5, 5), np.uint8), None, None, np.array([1.0, 2.0]),
                          np.array([3.0, 2.0]))
    img = plot_otsu_trace(none)
    red = (img[:, :, 2] > 200) & (img[:, :, 1] < 80) & (img[:, :, 0] < 80)
    assert not red.any()
