"""A boat and its wake: the hull stands taller than the trail of foam behind it.

A fast boat drags a long, thin band of white water whose edges the boundary test finds as
well as the hull's, and the two merge into one wide, low box whose centre lies on the wake.
Along the box, the hull is where the edges reach highest: the trail is a few rows thick,
the hull (and its cabin) several times that.  A long low ship is tall along most of its
length, so only a box whose tall part is short beside its width is cut.  Pure numpy.
"""

import numpy as np


def hull_of_wake(box, mask, min_aspect=4.0, tall_share=0.6, max_hull_share=0.5, gap_px=4):
    """The box of the hull when ``box`` is a boat merged with its wake, else ``box``.

    Parameters
    ----------
    box : (x, y, w, h, area)
        A candidate at working resolution.
    mask : (H, W) bool ndarray
        The boundary pixels the box was made of.
    min_aspect : float
        Only boxes at least this many times wider than high are looked at.
    tall_share : float
        A column belongs to the hull when its edges span at least this share of the
        tallest column's span.
    max_hull_share : float
        The box is cut only when the hull's run of columns is at most this share of its
        width (a long ship is tall along most of it).
    gap_px : int
        Columns of the hull may be this far apart (the gaps between a cabin's windows).

    Returns
    -------
    (x, y, w, h, area)
        The hull's box (its rows those of its columns' edges; area its edge pixels), or
        ``box`` unchanged.
    """
    x, y, bw, bh, area = (int(v) for v in box)
    if bw < min_aspect * bh or bh < 2:
        return box
    piece = np.asarray(mask[y:y + bh, x:x + bw], bool)
    filled = piece.any(axis=0)
    if not filled.any():
        return box
    top = np.where(filled, piece.argmax(axis=0), bh)
    bottom = np.where(filled, bh - 1 - piece[::-1].argmax(axis=0), -1)
    span = np.where(filled, bottom - top + 1, 0)
    tall = span >= tall_share * span.max()
    # The run of tall columns around the tallest one, bridging short gaps.
    cols = np.flatnonzero(tall)
    peak = int(np.argmax(span))
    breaks = np.flatnonzero(np.diff(cols) > gap_px + 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [cols.size - 1]])
    run = int(np.searchsorted(cols[starts], peak, side='right')) - 1
    c0, c1 = int(cols[starts[run]]), int(cols[ends[run]])
    if c1 - c0 + 1 > max_hull_share * bw:
        return box
    r0, r1 = int(top[c0:c1 + 1].min()), int(bottom[c0:c1 + 1].max())
    return (x + c0, y + r0, c1 - c0 + 1, r1 - r0 + 1, int(piece[:, c0:c1 + 1].sum()))
