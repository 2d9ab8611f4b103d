"""Drawing the obstacle step: boxes with bearing and range, the boundary mask, the OT trace.

Pure (numpy and OpenCV).  Canvases are BGR uint8 (H, W, 3), origin top-left.
"""

import math

import cv2
import numpy as np

from watercraft_msgs_py.frames import bearing_from_north_deg

BOX_BGR = (0, 0, 255)
MASK_BGR = (0, 255, 255)
TEXT_BGR = (255, 255, 255)
TRACE_BGR = (255, 160, 0)
CHOSEN_BGR = (0, 0, 255)


def draw_obstacles(canvas, result, mask_alpha=0.5, heading_deg=None):
    """Draw an ObstacleResult on a BGR image, in place.

    Parameters
    ----------
    canvas : (H, W, 3) uint8 ndarray
        BGR image of the frame the result belongs to (its mask must have this size to be
        tinted; boxes are drawn anyway).
    result : ObstacleResult
    mask_alpha : float
        Opacity of the boundary-mask tint (0 = none).

    Returns
    -------
    ndarray
        ``canvas``, with the boundary edges tinted, each obstacle boxed and labelled with its
        bearing (degrees, left positive), range (m, or ``?``) and, given ``heading_deg``
        (compass, degrees), bearing from north (``N047``), and the chosen scale and
        threshold written at the top right.
    """
    if canvas.ndim != 3 or canvas.shape[2] != 3:
        raise ValueError(f'canvas must be (H, W, 3) BGR, got {canvas.shape}')
    mask = getattr(result, 'mask', None)
    if mask_alpha > 0 and mask is not None and mask.shape == canvas.shape[:2] and mask.any():
        on = mask > 0
        tint = np.array(MASK_BGR, np.float32)
        canvas[on] = (canvas[on] * (1.0 - mask_alpha) + tint * mask_alpha).astype(np.uint8)
    scale = max(canvas.shape[1] / 1280.0, 0.4)
    for ob in result.obstacles:
        x, y, w, h = (int(v) for v in ob.bbox)
        cv2.rectangle(canvas, (x, y), (x + w, y + h), BOX_BGR, max(1, int(round(2 * scale))))
        rng = '?' if ob.range_m is None else f'{ob.range_m:.0f} m'
        label = f'{math.degrees(ob.bearing_rad):+.1f} deg {rng}'
        if heading_deg is not None:
            label += f' N{bearing_from_north_deg(heading_deg, ob.bearing_rad):03.0f}'
        # readable at any image size, on a dark plate so the horizon line cannot hide it
        font_scale = max(0.4, 0.4 * canvas.shape[1] / 640.0)
        (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, font_scale, 1)
        ty = y - 4 if y - th - base - 4 >= 0 else y + h + th + 4
        cv2.rectangle(canvas, (x, ty - th - 2), (x + tw + 2, ty + base), (0, 0, 0), -1)
        cv2.putText(canvas, label, (x + 1, ty), cv2.FONT_HERSHEY_SIMPLEX, font_scale,
                    TEXT_BGR, 1, cv2.LINE_AA)
    if result.scale is not None:
        text = f't {result.scale:.2f}  OT {result.threshold:.2f}  n {len(result.obstacles)}'
    elif result.obstacles:
        # the improved variant decides per tile: there is no one (scale, OT) for the frame
        text = f'{len(result.obstacles)} obstacle(s), per-tile scales'
    else:
        text = 'no discontinuity'
    size = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.5 * scale, 1)[0]
    cv2.putText(canvas, text, (canvas.shape[1] - size[0] - 8, int(20 * scale) + 4),
                cv2.FONT_HERSHEY_SIMPLEX, 0.5 * scale, TEXT_BGR, 1, cv2.LINE_AA)
    return canvas


def plot_otsu_trace(result, width=480, height=320):
    """Plot of the OT trace (threshold against scale) with the chosen point.

    Parameters
    ----------
    result : ObstacleResult or SweepResult
        Anything with ``trace_scales``/``trace_thresholds`` (or ``scales``/``thresholds``)
        and ``scale``/``threshold``.
    width, height : int
        Size of the plot in pixels.

    Returns
    -------
    (height, width, 3) uint8 ndarray
        BGR plot: axes, the trace, a circle at the upper point of inflection when the trace
        rose, and the axis ranges as text.
    """
    scales = np.asarray(getattr(result, 'trace_scales', getattr(result, 'scales', [])), float)
    thr = np.asarray(getattr(result, 'trace_thresholds',
                             getattr(result, 'thresholds', [])), float)
    img = np.full((int(height), int(width), 3), 255, np.uint8)
    left, right, top, bottom = 50, 12, 24, 36
    x0, x1, y0, y1 = left, width - right, top, height - bottom
    cv2.rectangle(img, (x0, y0), (x1, y1), (0, 0, 0), 1)
    ok = np.isfinite(scales) & np.isfinite(thr)
    scales, thr = scales[ok], thr[ok]
    if scales.size == 0:
        cv2.putText(img, 'no trace', (x0 + 10, (y0 + y1) // 2), cv2.FONT_HERSHEY_SIMPLEX,
                    0.6, (0, 0, 0), 1, cv2.LINE_AA)
        return img
    s_lo, s_hi = float(scales.min()), float(scales.max())
    t_lo, t_hi = float(thr.min()), float(thr.max())
    if s_hi <= s_lo:
        s_hi = s_lo + 1.0
    if t_hi <= t_lo:
        t_hi = t_lo + 1.0

    def to_px(s, t):
        return (int(round(x0 + (s - s_lo) / (s_hi - s_lo) * (x1 - x0))),
                int(round(y1 - (t - t_lo) / (t_hi - t_lo) * (y1 - y0))))

    pts = np.array([to_px(s, t) for s, t in zip(scales, thr)], np.int32)
    cv2.polylines(img, [pts], False, TRACE_BGR, 2, cv2.LINE_AA)
    for p in pts:
        cv2.circle(img, tuple(int(v) for v in p), 2, TRACE_BGR, -1)
    if getattr(result, 'scale', None) is not None and result.threshold is not None:
        cv2.circle(img, to_px(result.scale, result.threshold), 7, CHOSEN_BGR, 2, cv2.LINE_AA)
        title = f'OT trace: t {result.scale:.2f}, OT {result.threshold:.2f}'
    elif getattr(result, 'obstacles', None):
        title = 'OT trace of the water region (obstacles decided per tile)'
    else:
        title = 'OT trace: monotone (no discontinuity)'
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(img, title, (x0, 16), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f'{s_lo:g}', (x0 - 4, y1 + 16), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f'{s_hi:g}', (x1 - 24, y1 + 16), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, 'scale t (px^2)', ((x0 + x1) // 2 - 50, y1 + 30), font, 0.4, (0, 0, 0),
                1, cv2.LINE_AA)
    cv2.putText(img, f'{t_hi:.3g}', (4, y0 + 10), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f'{t_lo:.3g}', (4, y1), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img
