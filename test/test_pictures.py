"""Pictures: a translucent mask, a legend of what is drawn, text sized to the image, nothing
shown that is not known, Otsu traces that say what they plot, full contact sheets."""

from types import SimpleNamespace

import numpy as np
import pytest

from watercraft_vision.core.horizon import HorizonResult
from watercraft_vision.core.obstacles import Obstacle
from watercraft_vision.core.obstacles import ObstacleResult
from watercraft_vision.drawing import palette
from watercraft_vision.drawing.legend import draw_legend
from watercraft_vision.drawing.legend import LegendEntry
from watercraft_vision.drawing.overlay import draw_overlay
from watercraft_vision.drawing.overlay import obstacle_label
from watercraft_vision.drawing.plots import contact_sheet
from watercraft_vision.drawing.plots import otsu_trace_title
from watercraft_vision.drawing.plots import plot_otsu_trace

GREY = (90, 110, 130)


def _analysis(width=320, height=240, obstacles=()):
    mask = np.zeros((height, width), np.uint8)
    for ob in obstacles:
        x, y, w, h = ob.bbox
        mask[y:y + h, x] = mask[y:y + h, x + w - 1] = 255
    return SimpleNamespace(horizon=HorizonResult.none(width, height), water_edge=[],
                           obstacles=ObstacleResult(obstacles=list(obstacles), mask=mask))


def _image(width=320, height=240):
    return np.full((height, width, 3), GREY, np.uint8)


def test_the_mask_is_translucent_so_the_object_stays_visible():
    analysis = _analysis()
    analysis.obstacles.mask[100:110, 200:210] = 255
    out = draw_overlay(_image(), analysis, legend=False)
    want = np.array(GREY) * (1 - palette.MASK_ALPHA) + np.array(palette.OBSTACLE_MASK) * \
        palette.MASK_ALPHA
    assert np.abs(out[100:110, 200:210].astype(float) - want).max() <= 1.0
    assert np.array_equal(out[120:130, 200:210], _image()[120:130, 200:210])


def test_without_a_compass_no_heading_and_no_bearing_from_north():
    ob = Obstacle((100, 120, 30, 20), 139.0, 0.2, 25.0, 100)
    bare = draw_overlay(_image(), _analysis(), legend=False)
    style = palette.text_style(bare.shape)
    top_left = (slice(0, 2 * style.line_height), slice(0, 80))
    assert np.array_equal(bare[top_left], _image()[top_left]), 'no HDG ---.- placeholder'
    with_heading = draw_overlay(_image(), _analysis(), heading_deg=47.0, legend=False)
    assert not np.array_equal(with_heading[top_left], _image()[top_left])
    assert obstacle_label(ob) == '+11.5 deg 25 m'
    assert obstacle_label(ob, heading_deg=47.0) == '+11.5 deg 25 m N036'
    unknown_range = Obstacle((100, 120, 30, 20), 139.0, 0.2, None, 100)
    assert obstacle_label(unknown_range) == '+11.5 deg'


def test_text_is_sized_to_the_image():
    def letter_height(shape):
        return palette.text_style(shape).size('H')[1]
    small, vga, uhd = (letter_height(s) for s in ((288, 384), (480, 640), (2160, 3840)))
    assert 8 <= small <= 12          # legible on a 384x288 thermal camera, not huge
    assert 35 <= uhd <= 70           # readable on 4K
    assert small <= vga < uhd


def test_the_legend_lists_what_it_is_given_and_nothing_when_empty():
    canvas = _image()
    assert draw_legend(canvas, []) == (0, 0, 0, 0)
    assert np.array_equal(canvas, _image())
    one = draw_legend(_image(), [LegendEntry('horizon', palette.HORIZON)])
    two = draw_legend(_image(), [LegendEntry('horizon', palette.HORIZON),
                                 LegendEntry('obstacle mask', palette.OBSTACLE_MASK, 'fill')])
    assert two[3] > one[3] and one[0] + one[2] <= 320   # grows per entry, inside the image
    with pytest.raises(ValueError):
        LegendEntry('x', palette.HORIZON, 'star')
    # draw_overlay's legend is in the top-right corner only
    ob = Obstacle((100, 120, 30, 20), 139.0, 0.2, 25.0, 100)
    plain = draw_overlay(_image(), _analysis(obstacles=[ob]), legend=False)
    keyed = draw_overlay(_image(), _analysis(obstacles=[ob]), legend=True)
    rows, cols = np.nonzero((plain != keyed).any(axis=2))
    assert rows.size and rows.max() < 240 // 2 and cols.min() > 320 // 3


def test_otsu_trace_names_its_frame_and_axes():
    result = ObstacleResult([], np.zeros((4, 4), np.uint8), 2.0, 5.5, np.array([1.0, 2.0, 3.0]),
                            np.array([5.0, 5.5, 4.0]))
    assert otsu_trace_title(result, frame=12).startswith('frame 12: ')
    assert 'frame' not in otsu_trace_title(result)
    a, b = plot_otsu_trace(result, frame=12), plot_otsu_trace(result, frame=13)
    assert not np.array_equal(a, b)     # the frame number is in the picture


def test_contact_sheet_has_no_black_tile_and_captions_every_frame():
    frames = [np.full((120, 160, 3), 40 + 10 * i, np.uint8) for i in range(10)]
    sheet = contact_sheet(frames, [f'frame {i}' for i in range(10)], tile_width=160)
    assert not (sheet == 0).all(axis=2).any(), 'no black padding tile'
    # 10 frames in balanced rows of 4, 3, 3: every tile's colour is on the sheet
    for i in range(10):
        assert (sheet == 40 + 10 * i).all(axis=2).sum() >= 160 * 100
    # captions: white text under the tiles
    assert (sheet == 255).all(axis=2).any()
    with pytest.raises(ValueError):
        contact_sheet(frames, ['one label'])
