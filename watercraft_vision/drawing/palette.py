"""The one palette of every picture: colours (BGR) and text sized to the image.

Pure (numpy and OpenCV).  Colours are chosen to stay apart from each other and from sea and
sky tones; each element keeps its colour in every picture (overlay, legend, plots).
"""

from dataclasses import dataclass

import cv2

HORIZON = (0, 255, 255)          # yellow
EDGE_POINTS = (255, 0, 255)      # magenta: the edge points the horizon was fitted to
ELLIPSE = (255, 255, 0)          # cyan: the moment ellipse of those points
WATER_EDGE = (0, 200, 0)         # green
FREE_WATER = (255, 120, 0)       # blue, translucent over the free water
OBSTACLE_MASK = (0, 140, 255)    # orange, translucent over the image
OBSTACLE_BOX = (0, 0, 255)       # red
TEXT = (255, 255, 255)
TEXT_PLATE = (0, 0, 0)           # behind text on images, drawn translucent
PLOT_INK = (0, 0, 0)
PLOT_PAPER = (255, 255, 255)
PLOT_GRID = (220, 220, 220)
TRACE = (255, 160, 0)            # blue-ish
CHOSEN = (0, 0, 255)             # red, as the boxes it led to
SHEET_BACKGROUND = (96, 96, 96)  # contact sheets: between tiles and where none is

MASK_ALPHA = 0.45                # the obstacle mask tints, it never hides the object
WATER_ALPHA = 0.35               # the free water tints less: the scene stays readable
PLATE_ALPHA = 0.6

FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class TextStyle:
    """Font scale, stroke and spacing for one picture size (pixels)."""

    scale: float
    thickness: int
    line_height: int
    margin: int

    def size(self, text):
        """(width, height, baseline) of ``text`` in this style."""
        (width, height), baseline = cv2.getTextSize(text, FONT, self.scale, self.thickness)
        return width, height, baseline


def text_style(shape):
    """The text style for a picture of ``shape`` (H, W[, C]).

    The letters are about 1/40 of the shorter side high (12 px at 480 rows, 54 px on 4K),
    never below the 0.35 scale (about 8 px) that stays legible on a 384x288 thermal image.
    """
    short = min(int(shape[0]), int(shape[1]))
    scale = max(0.35, short / 960.0)
    thickness = max(1, int(round(scale * 1.6)))
    (_, height), baseline = cv2.getTextSize('Hg', FONT, scale, thickness)
    margin = max(3, int(round(height * 0.4)))
    return TextStyle(scale=scale, thickness=thickness,
                     line_height=height + baseline + margin, margin=margin)


def blend(canvas, top_left, bottom_right, colour, alpha):
    """Mix ``colour`` into the rectangle of ``canvas`` (in place), clipped to the image."""
    height, width = canvas.shape[:2]
    x0, y0 = max(0, int(top_left[0])), max(0, int(top_left[1]))
    x1, y1 = min(width, int(bottom_right[0])), min(height, int(bottom_right[1]))
    if x1 <= x0 or y1 <= y0:
        return canvas
    region = canvas[y0:y1, x0:x1].astype('float32')
    canvas[y0:y1, x0:x1] = (region * (1.0 - alpha) + [c * alpha for c in colour]).astype(
        canvas.dtype)
    return canvas


def put_text(canvas, text, origin, style, colour=TEXT, plate=True):
    """Write ``text`` with its baseline-left at ``origin``, on a translucent dark plate."""
    x, y = int(origin[0]), int(origin[1])
    width, height, baseline = style.size(text)
    if plate:
        pad = max(1, style.margin // 2)
        blend(canvas, (x - pad, y - height - pad), (x + width + pad, y + baseline + pad),
              TEXT_PLATE, PLATE_ALPHA)
    cv2.putText(canvas, text, (x, y), FONT, style.scale, colour, style.thickness, cv2.LINE_AA)
    return width
