"""The strongest long near-horizontal edge of a frame, as a first split of the scene.

The EM of the scene model stays near where it starts (started from the labelled regions it
finds the water edge within 2 % of the height, from fixed bands 6 to 7 %), so the start
should come from the frame: the water edge is, on most frames, the longest straight
contrast edge within a few tens of degrees of horizontal (a shore line, a quay's foot, the
sea horizon).  This is the Canny + Hough line of the baseline (Canny 1986; Duda and Hart
1972, rho = x cos(theta) + y sin(theta)), on a reduced copy so it costs about a
millisecond.
"""

import math

import cv2
import numpy as np

from watercraft_vision.core.water.reduce import reduced_copy

WORK_WIDTH = 224           # px: the line is found on a copy this wide
CANNY_LOW, CANNY_HIGH = 20, 60
THETA_STEP_DEG = 0.5
ORIENTATION_SLACK_DEG = 15.0
PROBE_FACTOR = 2           # the line is first looked for with this many times the votes


def most_voted_line(edges, threshold, max_tilt_deg):
    """(rho, theta) of the Hough line with the most votes (more than ``threshold``) within
    ``max_tilt_deg`` of horizontal, or None.

    OpenCV returns every local maximum of the votes above the threshold, sorted by votes
    (ties by their place in the accumulator), and sorting and copying out the thousands of
    weak ones costs a fifth of the transform.  The first line is the same for any higher
    threshold it passes, so the votes are first asked above PROBE_FACTOR times the
    threshold, and again at the threshold itself only when no line reaches that (about
    one frame in a hundred).
    """
    for attempt in (PROBE_FACTOR * threshold, threshold):
        lines = cv2.HoughLines(edges, 1.0, math.radians(THETA_STEP_DEG), threshold=attempt,
                               min_theta=math.radians(90.0 - max_tilt_deg),
                               max_theta=math.radians(90.0 + max_tilt_deg))
        if lines is not None and len(lines) > 0:
            return tuple(float(v) for v in lines[0][0])
    return None


def strongest_line(grey, max_tilt_deg=30.0, work_width=WORK_WIDTH, halvings=None):
    """Rows of the strongest near-horizontal Hough line at every column, or None.

    Parameters
    ----------
    grey : (H, W) uint8 or float32 ndarray
    max_tilt_deg : float
        Lines steeper than this are not considered.
    work_width : int
        Width of the reduced copy (no reduction for narrower frames).
    halvings : Halvings, optional
        The halvings of ``grey``, when another search shares them (``reduce``).

    Returns
    -------
    (W,) float ndarray or None
        The line's row per full-resolution column (clipped to the image), None when
        no line has the votes of a tenth of the width.
    """
    height, width = grey.shape
    scale = min(1.0, work_width / width)
    small = grey
    if scale < 1.0:
        small = reduced_copy(grey, int(round(width * scale)), int(round(height * scale)),
                             halvings)
    if small.dtype != np.uint8:
        small = np.clip(np.rint(small), 0, 255).astype(np.uint8)
    small = cv2.GaussianBlur(small, (0, 0), 1.0)
    # Canny's own 3x3 Sobel (the same edges as cv2.Canny(small)), kept to drop the edge
    # pixels whose gradient is far from vertical: they cannot lie along a near-horizontal
    # line, and each would cast a vote for every angle (most of the cost).
    dx = cv2.Sobel(small, cv2.CV_16S, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    dy = cv2.Sobel(small, cv2.CV_16S, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    edges = cv2.Canny(dx, dy, CANNY_LOW, CANNY_HIGH)
    limit = math.tan(math.radians(min(89.0, max_tilt_deg + ORIENTATION_SLACK_DEG)))
    zero = np.zeros_like(dx)
    steep = cv2.compare(cv2.absdiff(dx, zero), cv2.multiply(cv2.absdiff(dy, zero), limit),
                        cv2.CMP_GT)
    edges = cv2.bitwise_and(edges, cv2.bitwise_not(steep))
    line = most_voted_line(edges, max(10, small.shape[1] // 10), max_tilt_deg)
    if line is None:
        return None
    rho, theta = line
    sin_t, cos_t = math.sin(theta), math.cos(theta)
    x_small = (np.arange(width, dtype=np.float64) + 0.5) * scale - 0.5
    y_small = (rho - x_small * cos_t) / sin_t
    return np.clip((y_small + 0.5) / scale - 0.5, 0.0, float(height))
