"""Pictures of what the pipeline saw: horizon, chosen edge and ellipse, water, obstacles.

Pure OpenCV drawing on a copy of the camera image (bgr8); used by ``watercraft detect
--overlay`` and the overlay node.
"""

import math

import cv2
import numpy as np

from watercraft_vision.drawing.plots import draw_obstacles

HORIZON_BGR = (0, 255, 255)      # yellow
EDGE_BGR = (255, 0, 255)         # magenta: the edge points the line was fitted to
ELLIPSE_BGR = (255, 255, 0)      # cyan
WATER_EDGE_BGR = (0, 200, 0)     # green
WATER_BGR = (255, 120, 0)        # blue, blended over the free water
WATER_ALPHA = 0.35
BOX_BGR = (0, 0, 255)            # red
TEXT_BGR = (255, 255, 255)


def draw_overlay(image_bgr, analysis, heading_deg=None, obstacles_enu=None):
    """Draw the analysis of a frame on a copy of its image.

    Parameters
    ----------
    image_bgr : (H, W, 3) uint8 or (H, W) uint8 ndarray
        The camera image (BGR; grey is converted).
    analysis : FrameAnalysis or a namespace with ``horizon``, ``water_edge``,
        ``obstacles`` (ObstacleResult or None), optionally ``water_mask`` (mono8, 255 =
        water) or ``water`` (a WaterResult)
    heading_deg : float, optional
        Compass heading, degrees clockwise from north (printed; obstacle bearings from north
        are then shown as N###).
    obstacles_enu : list of dict, optional
        Per obstacle ``bearing_from_north_deg`` (from the ENU topic) for the labels.

    Returns
    -------
    (H, W, 3) uint8 ndarray
        The picture (BGR).  The free water translucent blue, its edge a green line,
        horizon yellow, its fitted edge points magenta and the moment ellipse cyan,
        obstacle boxes red with bearing (degrees, left positive) and range; a legend of
        what is drawn in the top right corner.
    """
    canvas = np.asarray(image_bgr)
    if canvas.ndim == 2:
        canvas = cv2.cvtColor(canvas, cv2.COLOR_GRAY2BGR)
    canvas = np.ascontiguousarray(canvas[:, :, :3], dtype=np.uint8).copy()
    legend = []
    water = water_mask_of(analysis)
    if water is not None and water.shape == canvas.shape[:2] and water.any():
        blend_water(canvas, water)
        legend.append(('free water', WATER_BGR, 'fill'))
    result = getattr(analysis, 'obstacles', None)
    mask = getattr(result, 'mask', None) if result is not None else None
    if mask is not None and mask.shape == canvas.shape[:2] and mask.any():
        canvas[mask > 0] = (0, 128, 255)
    edge = getattr(analysis, 'water_edge', None)
    if edge:
        pts = np.round(np.asarray(edge, float) * 16).astype(np.int32)
        cv2.polylines(canvas, [pts], False, WATER_EDGE_BGR, 2, cv2.LINE_AA, shift=4)
        legend.append(('water edge', WATER_EDGE_BGR, 'line'))
    horizon = analysis.horizon
    if horizon.found:
        legend.append(('horizon', HORIZON_BGR, 'line'))
        for x, y in np.asarray(horizon.edge_points)[::2]:
            cv2.circle(canvas, (int(round(x)), int(round(y))), 1, EDGE_BGR, -1)
        if horizon.ellipse is not None:
            cx, cy, a, b, theta = horizon.ellipse
            if all(math.isfinite(v) for v in (cx, cy, a, b, theta)):
                # b follows the line and a its thickness (the thesis's swapped moment axes).
                axes = (max(1, int(round(b))), max(1, int(round(a))))
                cv2.ellipse(canvas, (int(round(cx)), int(round(cy))), axes,
                            math.degrees(theta), 0, 360, ELLIPSE_BGR, 1, cv2.LINE_AA)
        pts = np.round(np.asarray(horizon.points) * 16).astype(np.int32)
        cv2.polylines(canvas, [pts], False, HORIZON_BGR, 2, cv2.LINE_AA, shift=4)
        cv2.putText(canvas, f'roll {-math.degrees(horizon.angle_rad):+.2f} deg  conf '
                    f'{horizon.confidence:.2f}', (8, canvas.shape[0] - 10),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, TEXT_BGR, 1, cv2.LINE_AA)
    else:
        cv2.putText(canvas, 'no horizon', (8, canvas.shape[0] - 10),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, TEXT_BGR, 1, cv2.LINE_AA)
    if result is not None:
        canvas = draw_obstacles(canvas, result, heading_deg=heading_deg)
        if getattr(result, 'obstacles', None):
            legend.append(('obstacle', BOX_BGR, 'box'))
    draw_legend(canvas, legend)
    label = 'HDG ---.-' if heading_deg is None else f'HDG {heading_deg:05.1f}'
    cv2.putText(canvas, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, TEXT_BGR, 2,
                cv2.LINE_AA)
    return canvas


def water_mask_of(analysis):
    """The water mask an analysis carries (``water_mask``, else ``water.mask``), or None."""
    mask = getattr(analysis, 'water_mask', None)
    if mask is None and getattr(analysis, 'water', None) is not None:
        mask = analysis.water.mask
    return None if mask is None else np.asarray(mask)


def blend_water(canvas, mask, colour=WATER_BGR, alpha=WATER_ALPHA):
    """Tint the water pixels of ``canvas`` (in place): translucent, the scene stays visible."""
    on = mask > 0
    tint = np.asarray(colour, np.float32)
    canvas[on] = (canvas[on].astype(np.float32) * (1.0 - alpha) + tint * alpha).astype(np.uint8)
    return canvas


def draw_legend(canvas, entries, scale=0.45):
    """A legend of (label, BGR, kind) entries, kind 'line', 'fill' or 'box', top right."""
    if not entries:
        return canvas
    font = cv2.FONT_HERSHEY_SIMPLEX
    sizes = [cv2.getTextSize(label, font, scale, 1)[0] for label, _, _ in entries]
    line_h = max(h for _, h in sizes) + 8
    width = max(w for w, _ in sizes) + 36
    x0 = max(0, canvas.shape[1] - width - 6)
    y0 = 6
    height = line_h * len(entries) + 6
    box = canvas[y0:y0 + height, x0:x0 + width]
    box[:] = (box.astype(np.float32) * 0.4).astype(np.uint8)
    for i, (label, colour, kind) in enumerate(entries):
        y = y0 + 4 + line_h * i + line_h // 2
        if kind == 'fill':
            cv2.rectangle(canvas, (x0 + 6, y - 5), (x0 + 24, y + 5), colour, -1)
        elif kind == 'box':
            cv2.rectangle(canvas, (x0 + 6, y - 5), (x0 + 24, y + 5), colour, 2)
        else:
            cv2.line(canvas, (x0 + 6, y), (x0 + 24, y), colour, 2, cv2.LINE_AA)
        cv2.putText(canvas, label, (x0 + 30, y + 4), font, scale, TEXT_BGR, 1, cv2.LINE_AA)
    return canvas
