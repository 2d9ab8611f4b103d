"""Plots of the obstacle step and contact sheets of overlay frames.

``plot_otsu_trace``: the Otsu threshold (OT) against the scale-space variance t, with
labelled axes, the frame it belongs to and the chosen point.  ``contact_sheet``: frames side
by side, each with its frame number.  Pure (numpy and OpenCV); BGR uint8 pictures.
"""

import cv2
import numpy as np

from watercraft_vision.drawing import palette


def _put(img, text, origin, scale, colour=palette.PLOT_INK, thickness=1):
    cv2.putText(img, text, (int(origin[0]), int(origin[1])), palette.FONT, scale, colour,
                thickness, cv2.LINE_AA)


def _text_width(text, scale, thickness=1):
    return cv2.getTextSize(text, palette.FONT, scale, thickness)[0][0]


def otsu_trace_title(result, frame=None):
    """The title of an OT trace plot: the frame, and what the trace led to."""
    where = f'frame {frame}: ' if frame is not None else ''
    scales = np.asarray(getattr(result, 'trace_scales', getattr(result, 'scales', [])), float)
    if getattr(result, 'scale', None) is not None and result.threshold is not None:
        return f'{where}OT trace, chosen t {result.scale:.2f} px^2, OT {result.threshold:.2f}'
    if getattr(result, 'obstacles', None):
        return f'{where}OT trace of the water region (obstacles decided per tile)'
    if np.isfinite(scales).any():
        return f'{where}OT trace: no discontinuity (no obstacle)'
    return f'{where}no OT trace (no water region)'


def plot_otsu_trace(result, width=640, height=420, frame=None):
    """Plot of the OT trace (threshold against scale) with the chosen point.

    Parameters
    ----------
    result : ObstacleResult or SweepResult
        Anything with ``trace_scales``/``trace_thresholds`` (or ``scales``/``thresholds``)
        and ``scale``/``threshold``.
    width, height : int
        Size of the plot in pixels.
    frame : int or str, optional
        The frame the trace belongs to, named in the title.

    Returns
    -------
    (height, width, 3) uint8 ndarray
        BGR plot: both axes labelled with their quantity and range, grid lines, the trace,
        a circle at the upper point of inflection when the trace rose.
    """
    scales = np.asarray(getattr(result, 'trace_scales', getattr(result, 'scales', [])), float)
    thr = np.asarray(getattr(result, 'trace_thresholds',
                             getattr(result, 'thresholds', [])), float)
    width, height = int(width), int(height)
    img = np.full((height, width, 3), palette.PLOT_PAPER, np.uint8)
    small = max(0.35, height / 900.0)
    big = small * 1.2
    line_h = cv2.getTextSize('Hg', palette.FONT, small, 1)[0][1] + 6
    left = _text_width('00.000', small) + 2 * line_h
    x0, x1, y0, y1 = left, width - 16, 2 * line_h + 8, height - 3 * line_h
    ok = np.isfinite(scales) & np.isfinite(thr)
    scales, thr = scales[ok], thr[ok]
    _put(img, otsu_trace_title(result, frame), (x0, line_h + 4), big)
    cv2.rectangle(img, (x0, y0), (x1, y1), palette.PLOT_INK, 1)
    # the axes say what they measure, even on an empty plot
    x_label = 'scale-space variance t (px^2)'
    _put(img, x_label, ((x0 + x1 - _text_width(x_label, small)) // 2, height - line_h // 2),
         small)
    _put(img, 'Otsu threshold OT', (x0, y0 - 6), small)
    if scales.size == 0:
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

    for k in range(5):
        s = s_lo + (s_hi - s_lo) * k / 4
        t = t_lo + (t_hi - t_lo) * k / 4
        px, _ = to_px(s, t_lo)
        _, py = to_px(s_lo, t)
        cv2.line(img, (px, y0 + 1), (px, y1 - 1), palette.PLOT_GRID, 1)
        cv2.line(img, (x0 + 1, py), (x1 - 1, py), palette.PLOT_GRID, 1)
        tick = f'{s:.3g}'
        _put(img, tick, (px - _text_width(tick, small) // 2, y1 + line_h), small)
        tick = f'{t:.3g}'
        _put(img, tick, (x0 - _text_width(tick, small) - 6, py + line_h // 3), small)
    pts = np.array([to_px(s, t) for s, t in zip(scales, thr)], np.int32)
    cv2.polylines(img, [pts], False, palette.TRACE, 2, cv2.LINE_AA)
    for p in pts:
        cv2.circle(img, tuple(int(v) for v in p), 2, palette.TRACE, -1)
    if getattr(result, 'scale', None) is not None and result.threshold is not None:
        cv2.circle(img, to_px(result.scale, result.threshold), 7, palette.CHOSEN, 2,
                   cv2.LINE_AA)
    return img


def contact_sheet(frames, labels, tile_width=320, columns=4):
    """Frames in a grid, each captioned with its label (e.g. its frame number).

    Parameters
    ----------
    frames : sequence of (H, W, 3) uint8 ndarray
        BGR pictures (any sizes; each is scaled to ``tile_width``, keeping its aspect).
    labels : sequence of str
        One caption per frame, written under it.
    tile_width : int
    columns : int
        At most this many per row; fewer when there are fewer frames, and the rows are
        balanced (10 frames: 4, 3, 3) so no row is mostly empty.

    Returns
    -------
    uint8 ndarray
        The sheet; the space between and around tiles is ``palette.SHEET_BACKGROUND``.
    """
    frames = list(frames)
    labels = [str(label) for label in labels]
    if not frames:
        raise ValueError('a contact sheet needs at least one frame')
    if len(labels) != len(frames):
        raise ValueError(f'{len(frames)} frames but {len(labels)} labels')
    rows = -(-len(frames) // max(1, columns))
    per_row = -(-len(frames) // rows)
    thumbs = [cv2.resize(f, (tile_width, max(1, round(tile_width * f.shape[0] / f.shape[1]))),
                         interpolation=cv2.INTER_AREA) for f in frames]
    style = palette.text_style((240, 320))
    gap = style.margin * 2
    caption_h = style.line_height + style.margin
    tile_h = max(t.shape[0] for t in thumbs)
    sheet_w = gap + per_row * (tile_width + gap)
    sheet_h = gap + rows * (tile_h + caption_h + gap)
    sheet = np.full((sheet_h, sheet_w, 3), palette.SHEET_BACKGROUND, np.uint8)
    for i, (thumb, label) in enumerate(zip(thumbs, labels)):
        row, col = divmod(i, per_row)
        # the last row is centred, so the sheet has no empty tile
        in_row = min(per_row, len(thumbs) - row * per_row)
        offset = (per_row - in_row) * (tile_width + gap) // 2
        x = gap + offset + col * (tile_width + gap)
        y = gap + row * (tile_h + caption_h + gap)
        sheet[y:y + thumb.shape[0], x:x + tile_width] = thumb
        palette.put_text(sheet, label, (x, y + tile_h + caption_h - style.margin), style,
                         plate=False)
    return sheet
