"""A small float32 copy of a luminance frame, by area averaging, quickly.

OpenCV's area resampling by a fractional factor costs several times a halving: 640 to
224 columns about 0.85 ms, 640 to 320 (exactly half) 0.1 ms and 320 to 224 0.15 ms.
Halving first while the frame is at least twice the width asked for, then one last
fractional step, gives nearly the same copy (each is an area average) for a fraction of the
time.
"""

import cv2
import numpy as np


def reduced_copy(grey, width, height=None):
    """``grey`` (H, W), as float32, area-averaged to ``width`` x ``height`` columns and rows.

    ``height`` defaults to the frame's aspect.  A frame no wider than ``width`` is returned
    as float32 without resampling (never enlarged).
    """
    image = np.asarray(grey).astype(np.float32, copy=False)
    h, w = image.shape[:2]
    width = int(width)
    if height is None:
        height = int(round(h * width / max(w, 1)))
    if w <= width:
        return image
    while image.shape[1] >= 2 * width and image.shape[0] >= 2 * height:
        image = cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2),
                           interpolation=cv2.INTER_AREA)
    if image.shape[1] != width or image.shape[0] != height:
        image = cv2.resize(image, (width, int(height)), interpolation=cv2.INTER_AREA)
    return image
