"""The water continued across gradual change: the far water a Gaussian part cannot hold.

Far water is lighter, hazier and smoother than the near water; the change is gradual, cell
by cell, over tens of rows.  A mixture of Gaussians fitted to the whole frame gives the
far rows to the shore part (nearer to them in colour than the near water is), and the edge
drops to the middle of the water, under every far boat.  What sets a shore, a hull or the
sky apart from the water is a step at its boundary, not its colour alone; so from the
fitted water upward, every cell is water too that differs from the cell under it by less
than a small step in each colour channel, up to a barrier: the frame's strongest
near-horizontal line, which is the sea horizon, a far coast's foot or a shore's foot.
"""

import numpy as np


def grow_water(colour, water, barrier, step):
    """The cells reached upward from ``water`` through steps smaller than ``step``.

    Upward only, column by column: a cell is reached from the one right under it.  A flood
    fill that also moves sideways leaks into the shore along a sloping shoreline, through
    the cells that straddle it (each a little more shore than its neighbour).

    Parameters
    ----------
    colour : (rows, cols, C) float ndarray
        The cells' colour channels (about [0, 1]).
    water : (rows, cols) bool ndarray
        The water the mixture found.
    barrier : (cols,) float ndarray
        Per column, the first row that may be water (cells above it are never reached).
    step : float
        Largest difference between a cell and the one under it, in every channel.

    Returns
    -------
    (rows, cols) bool ndarray
        ``water`` and the cells reached from it.
    """
    colour = np.asarray(colour, np.float32)
    if colour.ndim == 2:
        colour = colour[:, :, None]
    rows = water.shape[0]
    first = np.ceil(np.asarray(barrier, float) - 1e-6)
    # Per channel plane: a test over the short last axis costs several times as much.
    steps = np.abs(np.diff(colour, axis=0)) <= step                   # (rows - 1, cols, C)
    smooth = steps[:, :, 0].copy()
    for channel in range(1, steps.shape[2]):
        smooth &= steps[:, :, channel]
    smooth &= np.arange(rows - 1)[:, None] >= first[None, :]
    return reached_upward(water, smooth)


def reached_upward(water, smooth):
    """``water`` and every cell above it joined to it through smooth steps only.

    ``smooth[r]`` says whether the step between rows r and r + 1 may be crossed.  Cell r
    is reached when the nearest water at or below row r + 1, row s, lies no lower than the
    first step from row r down that may not be crossed (then every step from r to s may):
    two running minima down the columns instead of a loop over the rows.
    """
    rows = water.shape[0]
    index = np.arange(rows)[:, None]
    # Sentinels: no water below (rows + 1) lies past no blocked step (rows).
    nearest_water = np.minimum.accumulate(np.where(water, index, rows + 1)[::-1], axis=0)[::-1]
    first_blocked = np.minimum.accumulate(np.where(smooth, rows, index[:-1])[::-1],
                                          axis=0)[::-1]
    grown = water.copy()
    grown[:-1] |= nearest_water[1:] <= first_blocked
    return grown
