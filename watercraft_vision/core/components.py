"""Connected components of binary masks: labels, boxes and areas, and grouped edge boxes.

The obstacle detector, the horizon's Algorithm 2 and the overlay all label masks of sparse
edge pixels; ``component_stats`` gives OpenCV's statistics from the foreground's bounding box
only, which on those masks is several times faster than ``cv2.connectedComponentsWithStats``
of the whole image.
"""

from __future__ import annotations

from typing import List
from typing import Tuple

import cv2
import numpy as np
from numpy.typing import ArrayLike

Box = Tuple[int, int, int, int, int]


def _labelling_box(src: np.ndarray, reach: int = 0):
    """(r0, r1, c0, c1): the foreground's bounding box grown by ``reach`` pixels (within
    the image), started on an even row and column, or None for an empty image.

    OpenCV scans in 2 x 2 blocks, so labelling only that crop numbers the components
    exactly as the whole image would, at a fraction of the cost on sparse edge masks.
    """
    rows = np.flatnonzero(src.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(src[rows[0]:rows[-1] + 1].any(axis=0))
    h, w = src.shape
    return (max(int(rows[0]) - reach, 0) & ~1, min(int(rows[-1]) + 1 + reach, h),
            max(int(cols[0]) - reach, 0) & ~1, min(int(cols[-1]) + 1 + reach, w))


def component_stats(binary: ArrayLike,
                    connectivity: int = 8) -> Tuple[int, np.ndarray, np.ndarray]:
    """Connected components of a binary image with their boxes and areas.

    Parameters
    ----------
    binary : (H, W) array_like
        Non-zero = foreground.
    connectivity : {4, 8}

    Returns
    -------
    (count, labels, stats)
        As ``cv2.connectedComponentsWithStats`` without the centroids: ``count`` labels
        including the background 0, (H, W) int32 ``labels``, (count, 5) int64 ``stats``
        with columns x, y, width, height, area (px).
    """
    src = np.ascontiguousarray(binary, dtype=np.uint8)
    h, w = src.shape
    stats = np.zeros((1, 5), np.int64)
    labels = np.zeros((h, w), np.int32)
    box = _labelling_box(src)
    if box is None:
        stats[0] = (0, 0, w, h, src.size)
        return 1, labels, stats
    r0, r1, c0, c1 = box
    # Its statistics are those of the whole image but for the offset and the background's.
    count, crop, crop_stats, _ = cv2.connectedComponentsWithStats(
        np.ascontiguousarray(src[r0:r1, c0:c1]), connectivity=connectivity)
    labels[r0:r1, c0:c1] = crop
    stats = crop_stats.astype(np.int64)
    stats[1:, cv2.CC_STAT_LEFT] += c0
    stats[1:, cv2.CC_STAT_TOP] += r0
    stats[0] = (0, 0, w, h, src.size - int(stats[1:, cv2.CC_STAT_AREA].sum()))
    return count, labels, stats


def component_labels(binary: ArrayLike, connectivity: int = 8) -> Tuple[int, np.ndarray]:
    """Connected components of a binary image, labels only: ``(count, labels)`` of
    ``component_stats(binary, connectivity)``, the same labels numbered the same way.

    Notes
    -----
    OpenCV's labelling without statistics is several times faster than with them (its
    default algorithm gathers the statistics in a costly extra pass), and the same
    algorithm numbers the components the same way; where only the components' areas or
    the boxes of a few of them are needed, they are cheaper from the labels.  The
    foreground's bounding box is labelled as in ``component_stats``.
    """
    src = np.ascontiguousarray(binary, dtype=np.uint8)
    labels = np.zeros(src.shape, np.int32)
    box = _labelling_box(src)
    if box is None:
        return 1, labels
    r0, r1, c0, c1 = box
    count, crop = cv2.connectedComponents(np.ascontiguousarray(src[r0:r1, c0:c1]),
                                          connectivity=connectivity)
    labels[r0:r1, c0:c1] = crop
    return count, labels


def foreground_pixels(binary: ArrayLike, labels: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Flat indices (raster order) of the foreground pixels and their labels.

    Found in a boolean copy: numpy's ``flatnonzero`` of a uint8 or int32 image is several
    times slower than that of a boolean one.
    """
    pixels = np.flatnonzero(np.asarray(binary) != 0)
    return pixels, labels.ravel()[pixels]


def component_boxes(pixels: np.ndarray, owner: np.ndarray, wanted: ArrayLike, count: int,
                    width: int) -> np.ndarray:
    """Statistics (x, y, width, height, area) of some components, from their pixels.

    Parameters
    ----------
    pixels, owner : (N,) int ndarrays
        ``foreground_pixels`` of the labelled image.
    wanted : (K,) int array_like
        Labels (1 .. count - 1) whose statistics are wanted, in the order wanted.
    count : int
        The number of labels, background included.
    width : int
        The labelled image's width.

    Returns
    -------
    (K, 5) int64 ndarray
        The rows of ``component_stats`` for those labels.

    Notes
    -----
    When a few components of many are worth a closer look (the others fail on their
    area, a ``bincount`` of ``owner``), their boxes cost a pass over the foreground's
    pixels instead of OpenCV's statistics of every component.
    """
    wanted = np.asarray(wanted, dtype=np.intp)
    out = np.zeros((wanted.size, 5), np.int64)
    if wanted.size == 0:
        return out
    table = np.zeros(int(count), bool)
    table[wanted] = True
    keep = table[owner]
    owner = owner[keep]
    ys, xs = np.divmod(pixels[keep], int(width))
    for i, k in enumerate(wanted.tolist()):
        mine = owner == k
        ky, kx = ys[mine], xs[mine]
        x0, y0 = int(kx.min()), int(ky.min())
        out[i] = (x0, y0, int(kx.max()) - x0 + 1, int(ky.max()) - y0 + 1, ky.size)
    return out


def large_components(binary: np.ndarray, min_area_px: int, rows=None):
    """Labels of a binary image and the statistics of its components of at least
    ``min_area_px`` pixels only.

    Parameters
    ----------
    binary : (H, W) uint8 or bool ndarray
    min_area_px : int
    rows : (r0, r1), optional
        The rows that hold all of the foreground (its pixels are looked for there only).

    Returns
    -------
    count : int
        Labels, background included (as ``component_stats``).
    labels : (H, W) int32 ndarray
    big : (K,) int ndarray
        The labels of the components of at least ``min_area_px`` pixels, ascending.
    stats : (K, 5) int64 ndarray
        Their rows of ``component_stats`` (x, y, width, height, area).

    Notes
    -----
    Where most components are specks that fail on their area (a band of haze, the crumbs
    an opening leaves), OpenCV's statistics of every component cost more than the labels,
    one count of the foreground's labels and the boxes of the few that are left.
    """
    count, labels = component_labels(binary, connectivity=8)
    r0, r1 = (0, binary.shape[0]) if rows is None else rows
    pixels, owner = foreground_pixels(binary[r0:r1], labels[r0:r1])
    pixels += r0 * binary.shape[1]
    areas = np.bincount(owner, minlength=count)
    big = np.flatnonzero(areas[1:] >= min_area_px) + 1
    return count, labels, big, component_boxes(pixels, owner, big, count, binary.shape[1])


def edge_group_boxes(edge: np.ndarray, merge_px: int = 0, min_area_px: int = 1) -> List[Box]:
    """One box per group of edge pixels, in label order (raster order of each group's first
    pixel of the grown mask).

    Parameters
    ----------
    edge : (H, W) bool ndarray
        Edge pixels.
    merge_px : int
        Edge pixels closer than this are one group (a dilation by a square of side
        2 merge_px + 1 before labelling), px.
    min_area_px : int
        Groups with fewer edge pixels are dropped.

    Returns
    -------
    list of (x, y, w, h, area)
        Boxes of the edge pixels themselves (not of the dilation); ``area`` counts them.

    Notes
    -----
    Each group's box comes from its own edge pixels (every group holds one: the dilation's
    squares are centred on them) in one pass over those pixels, found in the flat mask
    (numpy's 2-D nonzero is ten times slower on a frame).

    Only the edge pixels' bounding box, grown by the dilation's reach, is dilated and
    labelled: the dilation is zero beyond that reach and the same within it (what lies
    outside the crop is zero or off the image, where the dilation's border ignores it
    alike), and the crop starts on an even row and column (``_labelling_box``, as for
    ``component_labels``), so the groups are numbered as in the whole frame.
    """
    w = edge.shape[1]
    reach = int(merge_px) if merge_px > 0 else 0
    box = _labelling_box(edge, reach)
    if box is None:
        return []
    y0, y1, x0, x1 = box
    grouped = edge[y0:y1, x0:x1].astype(np.uint8)
    if merge_px > 0:
        grouped = cv2.dilate(grouped, np.ones((2 * reach + 1,) * 2, np.uint8))
    count, labels = component_labels(grouped, connectivity=8)
    pixels = np.flatnonzero(edge)
    ys, xs = np.divmod(pixels, w)
    owner = labels[ys - y0, xs - x0]
    area = np.bincount(owner, minlength=count)
    x0 = np.full(count, np.iinfo(np.int64).max)
    y0 = np.full(count, np.iinfo(np.int64).max)
    x1 = np.full(count, -1)
    y1 = np.full(count, -1)
    np.minimum.at(x0, owner, xs)
    np.minimum.at(y0, owner, ys)
    np.maximum.at(x1, owner, xs)
    np.maximum.at(y1, owner, ys)
    return [(int(x0[k]), int(y0[k]), int(x1[k] - x0[k] + 1), int(y1[k] - y0[k] + 1),
             int(area[k])) for k in range(1, count) if area[k] >= min_area_px]


def boxes_from_mask(mask: ArrayLike, merge_px: int = 3, min_area_px: int = 3) -> List[Box]:
    """Pixel boxes of the connected groups of edge pixels in ``mask``, left to right.

    Parameters
    ----------
    mask : (H, W) ndarray
        Non-zero = edge pixel.
    merge_px, min_area_px : int
        As ``edge_group_boxes``.

    Returns
    -------
    list of (x, y, w, h, area)
        Boxes of the edge pixels themselves (not of the dilation), sorted.

    Raises
    ------
    ValueError
        A mask that is not two-dimensional.
    """
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f'mask must be (H, W), got shape {mask.shape}')
    return sorted(edge_group_boxes(mask > 0, merge_px, min_area_px))
