"""Boxes from masks: connected components with their boxes, and merging boxes that overlap."""

import cv2
import numpy as np

from watercraft_vision.core.components import component_labels


def merge_boxes(boxes, extra, gap_px=0):
    """Boxes of ``extra`` merged into ``boxes`` where they overlap (within ``gap_px``).

    Each (x, y, w, h, area); a merged box is the union of the two, areas added.
    """
    out = [tuple(b) for b in boxes]
    for e in extra:
        ex, ey, ew, eh, ea = e
        for i, b in enumerate(out):
            x, y, bw, bh, a = b
            if ex - gap_px < x + bw and x < ex + ew + gap_px and \
                    ey - gap_px < y + bh and y < ey + eh + gap_px:
                x0, y0 = min(x, ex), min(y, ey)
                x1, y1 = max(x + bw, ex + ew), max(y + bh, ey + eh)
                out[i] = (x0, y0, x1 - x0, y1 - y0, a + ea)
                break
        else:
            out.append(tuple(e))
    return out


def boxes_of_mask(mask, merge_px=0, min_area_px=1):
    """One box per group of edge pixels, (x, y, w, h, area) at the mask's resolution.

    Parameters
    ----------
    mask : (H, W) bool ndarray
        Boundary-edge pixels.
    merge_px : int
        Pieces closer than this (a dilation by a square of side 2 merge_px + 1) are one
        group: an obstacle's outline often breaks into several pieces.
    min_area_px : int
        Groups of fewer edge pixels are dropped.

    Returns
    -------
    list of (x, y, w, h, area)
        Each box is shrunk back to the edge pixels it was grown from; ``area`` counts them.
    """
    if not mask.any():
        return []
    grow = int(merge_px)
    src = mask.astype(np.uint8)
    if grow > 0:
        src = cv2.dilate(src, cv2.getStructuringElement(
            cv2.MORPH_RECT, (2 * grow + 1, 2 * grow + 1)))
    count, labels = component_labels(src, connectivity=8)
    # Each group's box from its own edge pixels (every group holds one: the dilation's
    # squares are centred on them), in one pass over those pixels; found in the flat
    # mask (numpy's 2-D nonzero is ten times slower on a frame).
    edge = np.flatnonzero(mask)
    ys, xs = np.divmod(edge, mask.shape[1])
    owner = labels.ravel()[edge]
    areas = np.bincount(owner, minlength=count)
    x0, y0 = np.full(count, np.iinfo(np.int64).max), np.full(count, np.iinfo(np.int64).max)
    x1, y1 = np.full(count, -1), np.full(count, -1)
    np.minimum.at(x0, owner, xs)
    np.minimum.at(y0, owner, ys)
    np.maximum.at(x1, owner, xs)
    np.maximum.at(y1, owner, ys)
    return [(int(x0[k]), int(y0[k]), int(x1[k] - x0[k]) + 1, int(y1[k] - y0[k]) + 1,
             int(areas[k])) for k in range(1, count) if areas[k] >= min_area_px]
