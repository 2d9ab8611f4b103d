"""The one overlay drawer: what the pipeline saw, drawn on a copy of the camera image.

Horizon, its fitted edge points and moment ellipse, the free water (translucent) and its
edge, the obstacle mask
(translucent) and boxes with bearing, range and bearing from north, the heading, a line of
figures and a legend of what is drawn; text is sized to the image (``palette.text_style``).
Only what is known is shown: no heading without a compass, no bearing from north without a
heading, no range without one.  Used by ``watercraft detect --overlay``, the overlay node and
the replay's pictures.  Pure (numpy and OpenCV); canvases are BGR uint8, origin top-left.
"""

import math

import cv2
import numpy as np

from watercraft_msgs_py.frames import bearing_from_north_deg
from watercraft_vision.drawing import palette
from watercraft_vision.drawing.legend import draw_legend
from watercraft_vision.drawing.legend import LegendEntry


def _line_width(style):
    return max(1, style.thickness)


def tint_mask(canvas, mask, alpha=palette.MASK_ALPHA):
    """Mix the obstacle-mask colour into the mask's pixels (in place); True if any."""
    if mask is None or mask.shape != canvas.shape[:2] or not mask.any() or alpha <= 0:
        return False
    on = mask > 0
    tint = np.array(palette.OBSTACLE_MASK, np.float32)
    canvas[on] = (canvas[on] * (1.0 - alpha) + tint * alpha).astype(np.uint8)
    return True


def water_mask_of(analysis):
    """The water mask an analysis carries (``water_mask``, else ``water.mask``), or None."""
    mask = getattr(analysis, 'water_mask', None)
    if mask is None and getattr(analysis, 'water', None) is not None:
        mask = analysis.water.mask
    return None if mask is None else np.asarray(mask)


def tint_water(canvas, mask, alpha=palette.WATER_ALPHA):
    """Mix the free-water colour into the water pixels (in place); True if any."""
    if mask is None or mask.shape != canvas.shape[:2] or not mask.any() or alpha <= 0:
        return False
    on = mask > 0
    tint = np.array(palette.FREE_WATER, np.float32)
    canvas[on] = (canvas[on] * (1.0 - alpha) + tint * alpha).astype(np.uint8)
    return True


def obstacle_label(obstacle, heading_deg=None, bearing_from_north=None):
    """``+12.3 deg 45 m N047``: bearing (left positive), range if known, from north if known."""
    label = f'{math.degrees(obstacle.bearing_rad):+.1f} deg'
    if obstacle.range_m is not None:
        label += f' {obstacle.range_m:.0f} m'
    if bearing_from_north is None and heading_deg is not None:
        bearing_from_north = bearing_from_north_deg(heading_deg, obstacle.bearing_rad)
    if bearing_from_north is not None:
        label += f' N{bearing_from_north % 360.0:03.0f}'
    return label


def draw_obstacles(canvas, result, heading_deg=None, obstacles_enu=None,
                   mask_alpha=palette.MASK_ALPHA, style=None):
    """Draw an ObstacleResult on a BGR image, in place: the mask tinted, each obstacle boxed.

    Parameters
    ----------
    canvas : (H, W, 3) uint8 ndarray
        BGR image of the frame the result belongs to (its mask must have this size to be
        tinted; boxes are drawn anyway).
    result : ObstacleResult
    heading_deg : float, optional
        Compass heading (degrees): the labels then give the bearing from north (``N047``).
    obstacles_enu : list of dict, optional
        ``bearing_from_north_deg`` per obstacle (from the ENU topic), preferred to
        ``heading_deg``.
    mask_alpha : float
        Opacity of the mask tint (0 = none); below 1, so the object stays visible.
    style : palette.TextStyle, optional

    Returns
    -------
    ndarray
        ``canvas``.
    """
    if canvas.ndim != 3 or canvas.shape[2] != 3:
        raise ValueError(f'canvas must be (H, W, 3) BGR, got {canvas.shape}')
    style = style or palette.text_style(canvas.shape)
    tint_mask(canvas, getattr(result, 'mask', None), mask_alpha)
    enu = list(obstacles_enu or [])
    for i, ob in enumerate(result.obstacles):
        x, y, w, h = (int(v) for v in ob.bbox)
        # one pixel outside the object, so the box does not hide its edges (nor the mask)
        cv2.rectangle(canvas, (x - 1, y - 1), (x + w, y + h), palette.OBSTACLE_BOX,
                      _line_width(style) + 1)
        north = enu[i]['bearing_from_north_deg'] if i < len(enu) else None
        label = obstacle_label(ob, heading_deg, north)
        tw, th, base = style.size(label)
        ty = y - style.margin if y - th - base - style.margin >= 0 else y + h + th + style.margin
        tx = min(max(0, x), max(0, canvas.shape[1] - tw - 1))
        palette.put_text(canvas, label, (tx, ty), style)
    return canvas


def obstacle_summary(result):
    """The obstacle step in a few words (chosen scale and threshold where there is one)."""
    count = len(result.obstacles)
    text = {0: 'no obstacle', 1: '1 obstacle'}.get(count, f'{count} obstacles')
    if result.scale is not None and result.threshold is not None:
        text += f', t {result.scale:.2f} px^2, OT {result.threshold:.2f}'
    return text


def draw_overlay(image_bgr, analysis, heading_deg=None, obstacles_enu=None, frame=None,
                 legend=True):
    """Draw the analysis of a frame on a copy of its image.

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8 or (H, W) uint8 ndarray
        The camera image (BGR; grey is converted).
    analysis : FrameAnalysis or a namespace with ``horizon``, ``water_edge``,
        ``obstacles`` (ObstacleResult or None), optionally ``water_mask`` (mono8, 255 =
        water) or ``water`` (a WaterResult)
    heading_deg : float, optional
        Compass heading, degrees clockwise from north; shown (``HDG 047.0``) only when given.
    obstacles_enu : list of dict, optional
        Per obstacle ``bearing_from_north_deg`` (from the ENU topic) for the labels.
    frame : int or str, optional
        Frame number (or name), first in the line of figures at the bottom.
    legend : bool
        Draw the legend of what is shown (top right).

    Returns
    -------
    (H, W, 3) uint8 ndarray
        The picture (BGR), colours from ``palette``.
    """
    canvas = np.asarray(image_bgr)
    if canvas.ndim == 2:
        canvas = cv2.cvtColor(canvas, cv2.COLOR_GRAY2BGR)
    canvas = np.ascontiguousarray(canvas[:, :, :3], dtype=np.uint8).copy()
    style = palette.text_style(canvas.shape)
    line = _line_width(style)
    entries = []
    if tint_water(canvas, water_mask_of(analysis)):
        entries.append(LegendEntry('free water', palette.FREE_WATER, 'fill'))
    result = getattr(analysis, 'obstacles', None)
    if result is not None and tint_mask(canvas, getattr(result, 'mask', None)):
        entries.append(LegendEntry('obstacle mask', palette.OBSTACLE_MASK, 'fill'))
    edge = getattr(analysis, 'water_edge', None)
    if edge:
        pts = np.round(np.asarray(edge, float) * 16).astype(np.int32)
        cv2.polylines(canvas, [pts], False, palette.WATER_EDGE, line, cv2.LINE_AA, shift=4)
        entries.append(LegendEntry('water edge', palette.WATER_EDGE))
    horizon = analysis.horizon
    figures = []
    if horizon.found:
        edge_points = getattr(horizon, 'edge_points', None)
        edge_points = np.zeros(0) if edge_points is None else np.asarray(edge_points, float)
        if edge_points.size:
            for x, y in edge_points.reshape(-1, 2)[::2]:
                cv2.circle(canvas, (int(round(x)), int(round(y))), line, palette.EDGE_POINTS,
                           -1)
            entries.append(LegendEntry('horizon edge points', palette.EDGE_POINTS, 'dots'))
        ellipse = getattr(horizon, 'ellipse', None)
        if ellipse is not None and all(math.isfinite(v) for v in ellipse):
            cx, cy, a, b, theta = ellipse
            # b follows the line and a its thickness (the thesis's swapped moment axes).
            axes = (max(1, int(round(b))), max(1, int(round(a))))
            cv2.ellipse(canvas, (int(round(cx)), int(round(cy))), axes, math.degrees(theta),
                        0, 360, palette.ELLIPSE, line, cv2.LINE_AA)
            entries.append(LegendEntry('moment ellipse', palette.ELLIPSE, 'ring'))
        pts = np.round(np.asarray(horizon.points) * 16).astype(np.int32)
        cv2.polylines(canvas, [pts], False, palette.HORIZON, line + 1, cv2.LINE_AA, shift=4)
        entries.insert(0, LegendEntry('horizon', palette.HORIZON))
        text = f'roll {-math.degrees(horizon.angle_rad):+.2f} deg'
        if math.isfinite(horizon.confidence):   # not known of a horizon rebuilt from points
            text += f', conf {horizon.confidence:.2f}'
        figures.append(text)
    else:
        figures.append('no horizon')
    if result is not None:
        draw_obstacles(canvas, result, heading_deg=heading_deg, obstacles_enu=obstacles_enu,
                       mask_alpha=0.0, style=style)
        if result.obstacles:
            knows_north = heading_deg is not None or bool(obstacles_enu)
            entries.append(LegendEntry(
                'obstacle: bearing, range' + (', N from north' if knows_north else ''),
                palette.OBSTACLE_BOX, 'box'))
        figures.append(obstacle_summary(result))
    if frame is not None:
        figures.insert(0, f'frame {frame}')
    bottom = canvas.shape[0] - style.margin - style.size('g')[2]
    palette.put_text(canvas, ' | '.join(figures), (style.margin, bottom), style)
    if heading_deg is not None and math.isfinite(heading_deg):
        palette.put_text(canvas, f'HDG {heading_deg % 360.0:05.1f}',
                         (style.margin, style.margin + style.size('H')[1]), style)
    if legend:
        draw_legend(canvas, entries, corner='top-right', style=style)
    return canvas
