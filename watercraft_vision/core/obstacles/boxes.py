"""Boxes from masks: connected components with their boxes, and merging boxes that overlap."""

import numpy as np

from watercraft_vision.core.components import edge_group_boxes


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
    return edge_group_boxes(np.asarray(mask, bool), merge_px, min_area_px)
