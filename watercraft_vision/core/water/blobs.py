"""Non-water blobs inside the water: the obstacle candidates of the anchor's last step.

A blob is a connected group of grid cells that are not water and lie below the water edge
of their column (enclosed by water).  Its box is scaled to full resolution; the obstacle
step refines it there.
"""

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class WaterBlob:
    """One non-water blob inside the water.

    Attributes
    ----------
    bbox : (int, int, int, int)
        (x, y, w, h) in full-resolution pixels.
    cells : int
        Its area in grid cells.
    foot_row : float
        Bottom row of the box (px): where the blob meets the water below it.
    """

    bbox: tuple
    cells: int
    foot_row: float


def holes_below_edge(water, edge_cells):
    """Grid cells that are not water but lie below their column's water edge."""
    rows = np.arange(water.shape[0])[:, None]
    return (~water) & (rows > edge_cells[None, :])


def find_blobs(holes, width, height, min_cells=2):
    """The connected hole regions of at least ``min_cells`` cells, boxed at full resolution.

    Parameters
    ----------
    holes : (rows, cols) bool ndarray
    width, height : int
        Full-resolution size.
    min_cells : int

    Returns
    -------
    list of WaterBlob
        Largest first.
    """
    if not holes.any():
        return []
    g_rows, g_cols = holes.shape
    sx, sy = width / g_cols, height / g_rows
    count, _, stats, _ = cv2.connectedComponentsWithStats(holes.astype(np.uint8),
                                                          connectivity=8)
    blobs = []
    for i in range(1, count):
        x, y, w, h, area = (int(v) for v in stats[i])
        if area < min_cells:
            continue
        x0, y0 = int(np.floor(x * sx)), int(np.floor(y * sy))
        x1, y1 = int(np.ceil((x + w) * sx)), int(np.ceil((y + h) * sy))
        blobs.append(WaterBlob((x0, y0, min(x1, width) - x0, min(y1, height) - y0), area,
                               float(min(y1, height))))
    blobs.sort(key=lambda b: -b.cells)
    return blobs
