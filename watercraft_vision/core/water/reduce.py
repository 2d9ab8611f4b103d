"""A small float32 copy of a luminance frame, by area averaging, quickly.

OpenCV's area resampling by a fractional factor costs several times a halving: 640 to
224 columns about 0.85 ms, 640 to 320 (exactly half) 0.1 ms and 320 to 224 0.15 ms.
Halving first while the frame is at least twice the width asked for, then one last
fractional step, gives nearly the same copy (each is an area average) for a fraction of the
time.
"""

import cv2
import numpy as np


class Halvings:
    """The successive halvings of one frame (float32), each made once, when first asked.

    The line search and the mirror search both reduce the same luminance frame, and both
    start by halving it: sharing the halvings saves one full-frame resampling per frame.
    ``halvings[0]`` is the frame itself, ``halvings[i]`` the i-th halving.
    """

    def __init__(self, grey):
        self._levels = [np.asarray(grey).astype(np.float32, copy=False)]

    def __getitem__(self, level):
        while len(self._levels) <= level:
            last = self._levels[-1]
            self._levels.append(cv2.resize(last, (last.shape[1] // 2, last.shape[0] // 2),
                                           interpolation=cv2.INTER_AREA))
        return self._levels[level]


def reduced_copy(grey, width, height=None, halvings=None):
    """``grey`` (H, W), as float32, area-averaged to ``width`` x ``height`` columns and rows.

    ``height`` defaults to the frame's aspect.  A frame no wider than ``width`` is returned
    as float32 without resampling (never enlarged).  ``halvings``: the ``Halvings`` of
    ``grey``, when another reduction shares them.
    """
    if halvings is None:
        halvings = Halvings(grey)
    image = halvings[0]
    h, w = image.shape[:2]
    width = int(width)
    if height is None:
        height = int(round(h * width / max(w, 1)))
    if w <= width:
        return image
    level = 0
    while image.shape[1] >= 2 * width and image.shape[0] >= 2 * height:
        level += 1
        image = halvings[level]
    if image.shape[1] != width or image.shape[0] != height:
        image = cv2.resize(image, (width, int(height)), interpolation=cv2.INTER_AREA)
    return image
