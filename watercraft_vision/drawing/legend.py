"""The one legend: a key of what a picture shows, in the palette's colours.

Pure (OpenCV).  A picture lists only what it has drawn, so the legend never names a thing
that is not there.
"""

from dataclasses import dataclass

import cv2

from watercraft_vision.drawing import palette

KINDS = ('line', 'dots', 'ring', 'fill', 'box')


@dataclass(frozen=True)
class LegendEntry:
    """One line of the legend: a sample of the mark (``kind``), its colour and its name."""

    label: str
    colour: tuple
    kind: str = 'line'

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f'legend kind must be one of {KINDS}, got {self.kind!r}')


def draw_legend(canvas, entries, corner='top-right', style=None):
    """Draw the legend of ``entries`` in a corner of ``canvas`` (in place).

    Parameters
    ----------
    canvas : (H, W, 3) uint8 ndarray
    entries : sequence of LegendEntry
        In the order to list them; nothing is drawn for an empty sequence.
    corner : {'top-right', 'top-left', 'bottom-right', 'bottom-left'}
    style : palette.TextStyle, optional
        Default: ``palette.text_style(canvas.shape)``.

    Returns
    -------
    tuple of int
        The legend's box ``(x, y, w, h)`` (zeros when empty).
    """
    entries = list(entries)
    if not entries:
        return (0, 0, 0, 0)
    style = style or palette.text_style(canvas.shape)
    sample = 2 * style.line_height
    text_w = max(style.size(e.label)[0] for e in entries)
    box_w = style.margin * 3 + sample + text_w
    box_h = style.margin + style.line_height * len(entries)
    height, width = canvas.shape[:2]
    x = style.margin if corner.endswith('left') else width - box_w - style.margin
    y = style.margin if corner.startswith('top') else height - box_h - style.margin
    palette.blend(canvas, (x, y), (x + box_w, y + box_h), palette.TEXT_PLATE,
                  palette.PLATE_ALPHA)
    thickness = max(1, style.thickness)
    for i, entry in enumerate(entries):
        top = y + style.margin + i * style.line_height
        mid = top + style.line_height // 2 - style.margin // 2
        x0, x1 = x + style.margin, x + style.margin + sample
        if entry.kind == 'line':
            cv2.line(canvas, (x0, mid), (x1, mid), entry.colour, thickness + 1, cv2.LINE_AA)
        elif entry.kind == 'dots':
            for k in range(4):
                cv2.circle(canvas, (x0 + (2 * k + 1) * sample // 8, mid), thickness,
                           entry.colour, -1)
        elif entry.kind == 'ring':
            cv2.ellipse(canvas, ((x0 + x1) // 2, mid), (sample // 2, style.line_height // 4),
                        0, 0, 360, entry.colour, thickness, cv2.LINE_AA)
        else:
            top_left = (x0, top + style.margin // 2)
            bottom_right = (x1, top + style.line_height - style.margin)
            if entry.kind == 'fill':
                palette.blend(canvas, top_left, bottom_right, entry.colour, 0.8)
            else:
                cv2.rectangle(canvas, top_left, bottom_right, entry.colour, thickness)
        palette.put_text(canvas, entry.label, (x1 + style.margin, mid + style.size('H')[1] // 2),
                         style, plate=False)
    return (x, y, box_w, box_h)
