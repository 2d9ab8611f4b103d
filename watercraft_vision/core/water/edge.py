"""From the fitted grid to the water region, its edge per column and its full-resolution mask.

The anchor (water.md): the water mask is the cells where water wins, cleaned to the largest
connected water region and large companions; the water edge is the top of that region per
column.  A grid edge moves in steps of one cell (10 to 20 px on a 640 x 480 frame), so the
edge is then refined at full resolution: in a band of a cell or two around it, every column
is split where the pixels above are best explained by the non-water parts and those below by
the water part (the fitted Gaussians' colour and row marginals, a per-pixel log-likelihood
ratio, summed by prefix sums; the split that maximises the sum is the edge).
"""

import functools

import cv2
import numpy as np

from watercraft_vision.core.water.em import log_densities
from watercraft_vision.core.water.em import WATER

REFINE_COLUMN_STEP = 4
GRADIENT_SCALE = 16.0     # grey levels of step across 2 px that count as one unit
COMPANION_SHARE = 0.25     # a water region this share of the largest is kept too


def clean_water(winner):
    """Water cells after cleaning (largest connected region and large companions).

    Parameters
    ----------
    winner : (rows, cols) int ndarray
        The part with the largest posterior per cell.

    Returns
    -------
    (rows, cols) bool ndarray
    """
    water = (winner == WATER).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(water, connectivity=4)
    if count <= 1:
        return np.zeros(water.shape, bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    kept = np.zeros(count, bool)
    kept[1:] = areas >= COMPANION_SHARE * areas.max()
    return kept[labels]


def grid_edge(water):
    """First water row of each grid column (rows where a column has none)."""
    has = water.any(axis=0)
    return np.where(has, np.argmax(water, axis=0), water.shape[0]).astype(np.float64)


def split_edge(probability, smoothness, allowed=None, line=None, line_weight=0.0,
               line_cap_cells=3.0):
    """The water edge as the best split of every grid column, continuous across columns.

    Each column is split at the row s (0 to rows) above which cells count as non-water
    and from which down as water; the unary score is the sum of the cells' log odds of
    water below s minus that above s (isolated water-like cells above a non-water band,
    a white hull or a bright wall, no longer lift the edge).  Neighbouring columns pay
    ``smoothness`` per row of jump (a chain Markov field along the edge), solved exactly
    by dynamic programming.

    Parameters
    ----------
    probability : (rows, cols) ndarray
        Water posterior of each cell.
    smoothness : float
        Cost per row of difference between neighbouring columns' edges (log-odds units).
    allowed : (cols,) bool ndarray, optional
        Columns that may hold water; the others get the edge ``rows`` (none).
    line : (cols,) float ndarray, optional
        A straight edge found in the frame (cells): each column's split pays
        ``line_weight`` per row away from it, up to ``line_cap_cells`` rows (a robust
        pull: where the parts clearly disagree, at an obstacle or a bend of the shore,
        the cap lets them win).
    line_weight, line_cap_cells : float

    Returns
    -------
    (cols,) float ndarray
        The first water row of each column (``rows`` where a column has no water).
    """
    rows, cols = probability.shape
    p = np.clip(probability.astype(np.float64), 1e-4, 1 - 1e-4)
    odds = np.log(p) - np.log1p(-p)
    prefix = np.vstack([np.zeros((1, cols)), np.cumsum(odds, axis=0)])
    # cost(s) = -(sum below s - sum above s) = 2 prefix(s) - total
    unary = 2.0 * prefix - prefix[-1][None, :]
    if line is not None and line_weight > 0:
        states_col = np.arange(rows + 1, dtype=np.float64)[:, None]
        unary = unary + line_weight * np.minimum(np.abs(states_col - line[None, :]),
                                                 line_cap_cells)
    if allowed is not None:
        unary[:, ~allowed] = np.where(np.arange(rows + 1)[:, None] == rows, -1e6, 1e6)
    n = rows + 1
    states = np.arange(n, dtype=np.float64)
    jump = smoothness * np.abs(states[:, None] - states[None, :])
    unary_t = np.ascontiguousarray(unary.T)
    total = unary_t[0].copy()
    back = np.zeros((cols, n), np.intp)
    cand = np.empty((n, n))
    flat = cand.ravel()
    row_starts = np.arange(n) * n
    for c in range(1, cols):
        np.add(jump, total, out=cand)         # [to, from]
        best = cand.argmin(axis=1, out=back[c])
        # Each row's minimum read through the flat view: a third cheaper than a 2-D gather.
        total = flat[row_starts + best]
        total += unary_t[c]
    edge = np.empty(cols)
    s = int(np.argmin(total))
    for c in range(cols - 1, -1, -1):
        edge[c] = s
        s = back[c, s]
    return edge


def edge_to_columns(edge_cells, grid_shape, width, height):
    """A grid edge (top of its cell) as a row per full-resolution column, in steps."""
    rows, cols = grid_shape
    cell_of_column = np.minimum((np.arange(width) * cols) // width, cols - 1)
    return edge_cells[cell_of_column] * (height / rows)


def columns_to_grid(rows_px, grid_shape, height):
    """Full-resolution rows per column as rows in cells at each grid column's centre."""
    rows, cols = grid_shape
    centres = ((np.arange(cols) + 0.5) * len(rows_px) / cols).astype(int)
    return np.asarray(rows_px, float)[centres] * rows / height


def pixel_features(features, rows_px, columns, position_weight):
    """Features (row, col, colour...) of full-resolution pixels, as the grid scales them.

    ``rows_px`` (B, n) are the rows to take in each of the ``columns`` (n,); the result is
    (features, B, n) float32: one plane per feature, the layout the densities read (so
    written in place, not stacked and transposed).
    """
    height, width = features.shape
    g_rows, g_cols = features.grid_shape
    pix = features.colour_in_band(rows_px, columns)
    x = np.empty((2 + pix.shape[-1],) + rows_px.shape, np.float32)
    x[0] = (((rows_px + 0.5) * g_rows / height - 0.5) / (g_rows - 1) * position_weight)
    x[1] = (((columns + 0.5) * g_cols / width - 0.5) / (g_cols - 1) * position_weight
            ).astype(np.float32)[None, :]
    np.divide(np.moveaxis(pix, -1, 0), np.float32(255.0), out=x[2:])
    return x


def water_log_ratio(x, state, features, log_outlier, conditional=False, shore='other'):
    """log p(x | water) - log sum over the other parts, from the colour and row marginals.

    ``x``: (features, ...) planes (``pixel_features``).  With ``conditional`` the
    densities are those of the colour given the position (as the EM scored the cells).
    ``shore``: 'other' (a part that is not water), 'water' (the far water of an open sea)
    or 'none' (a two-region fit: left out).
    """
    index = features.colour_index
    with_position = state.means.shape[1] == len(features.names)
    if with_position:
        index = [0, 1] + index
    else:
        x = x[2:]
        index = [i - 2 for i in index]
    index = np.asarray(index)
    # float32 is ample here (the ratio is clipped to +-10) and halves the memory traffic.
    columns = np.ascontiguousarray(x.reshape(len(x), -1), dtype=np.float32)
    means = state.means[:3][:, index]
    covs = state.covariances[:3][:, index[:, None], index[None, :]]
    logs = log_densities(columns, means, covs)
    if conditional and with_position:
        logs -= log_densities(columns[:2], means[:, :2], covs[:, :2, :2])
    outlier = np.full_like(logs[0], log_outlier)
    if shore == 'water':
        water, others = log_sum_exp(logs[WATER], logs[1]), log_sum_exp(logs[0], outlier)
    elif shore == 'none':
        water, others = logs[WATER], log_sum_exp(logs[0], outlier)
    else:
        water, others = logs[WATER], log_sum_exp(logs[0], logs[1], outlier)
    return (water - others).reshape(x.shape[1:])


def log_sum_exp(*logs):
    """log(sum exp) of equally shaped arrays, stably (several times faster than chained
    ``np.logaddexp``); terms e^-60 below the largest count as that (no denormals)."""
    stacked = np.stack(logs)
    top = stacked.max(axis=0)
    return top + np.log(np.exp(np.maximum(stacked - top, -60.0)).sum(axis=0))


def running_median(values, size):
    """Median over a window of ``size`` columns (edges replicated); ``size`` odd."""
    if size <= 1:
        return values
    pad = size // 2
    values = np.asarray(values)
    padded = np.concatenate([np.repeat(values[:1], pad), values, np.repeat(values[-1:], pad)])
    # The windows as ``size`` shifted rows, sorted down the columns: sorting along the
    # first axis of a (size, W) array costs 40 % less than selecting along the short last
    # axis of its (W, size) transpose.  The middle row is the same order statistic.
    n = len(values)
    windows = np.stack([padded[i:i + n] for i in range(size)])
    windows.sort(axis=0)
    return windows[pad]


def refine(edge_px, has_water, features, state, params, shore='other', highest=None):
    """The water edge refined at full resolution (see the module docstring).

    Parameters
    ----------
    edge_px : (W,) float ndarray
        The grid edge per full-resolution column (``edge_to_columns``).
    has_water : (W,) bool ndarray
        Columns where the grid has water (the others are left as they are).
    features : GridFeatures
    state : MixtureState
    params : WaterParams
    shore : str
        How the shore part counts (``water_log_ratio``).
    highest : (W,) float ndarray, optional
        The highest row the edge may take per column (the horizon prior's limit).

    Returns
    -------
    (W,) float ndarray
        Rows of the edge: the first water row of each column.
    """
    height, width = features.shape
    g_rows = features.grid_shape[0]
    cell_px = height / g_rows
    half = max(2, int(round(params.refine_band_cells * cell_px)))
    # The grid edge is the top of the first water cell: the true edge lies within a cell
    # above or below it, so the band is centred there.
    # Every REFINE_COLUMN_STEP-th column is searched, the others interpolated (a quarter
    # of the cost; as close on the a halves as every second column).
    columns = np.arange(0, width, REFINE_COLUMN_STEP)
    if columns[-1] != width - 1:
        columns = np.append(columns, width - 1)
    top = np.clip(np.round(edge_px[columns]).astype(int) - half, 0, height - 1)
    offsets = np.arange(2 * half + 1)
    rows_px = np.minimum(top[None, :] + offsets[:, None], height - 1)
    x = pixel_features(features, rows_px, columns, params.position_weight)
    ratio = water_log_ratio(x, state, features, np.log(params.outlier_density),
                            params.position_conditional, shore)
    ratio = np.clip(ratio, -params.refine_ratio_clip, params.refine_ratio_clip)
    ratio = cv2.blur(ratio.astype(np.float32), (3, 3), borderType=cv2.BORDER_REPLICATE)
    # Split s: rows above are non-water, rows from s down are water.  Score(s) = sum of the
    # ratio below s minus the sum above it = total - 2 prefix(s): minimise the prefix.
    prefix = np.vstack([np.zeros((1, len(columns)), np.float32), np.cumsum(ratio, axis=0)])
    cost = 2.0 * prefix
    if params.refine_gradient_weight > 0:
        luma = x[2] * np.float32(255.0)
        above = np.vstack([luma[:1], luma[:1], luma[:-2]])
        below = luma
        step = cv2.blur(np.abs(below - above), (3, 1), borderType=cv2.BORDER_REPLICATE)
        gain = np.minimum(step / GRADIENT_SCALE, 3.0)
        cost[:-1] -= params.refine_gradient_weight * gain * (2 * half + 1)
    split = np.argmin(cost, axis=0)
    refined = np.interp(np.arange(width), columns, (top + split).astype(np.float64))
    refined = running_median(refined, params.edge_median_px)
    if highest is not None:
        refined = np.maximum(refined, np.ceil(highest))
    return np.where(has_water, np.minimum(refined, height), edge_px)


def full_mask(edge_px, holes, height, width):
    """The full-resolution water mask: below the edge in every column, minus the holes.

    Parameters
    ----------
    edge_px : (W,) float ndarray
        First water row of each column (``height`` where none).
    holes : (rows, cols) bool ndarray
        Non-water grid cells below the edge (obstacles inside the water).
    """
    # Rows compared as int16 (exact for any row of a frame under 32768 rows): half the
    # memory traffic of float32, and twice as fast.
    row_index = _row_index(height)
    first = np.ceil(edge_px - 1e-6).astype(row_index.dtype)
    mask = row_index >= first[None, :]
    if holes.any():
        up, region = upsampled_holes(holes, height, width)
        mask[region] &= up < 128
    values = mask.view(np.uint8)
    return np.multiply(values, np.uint8(255), out=values)


def upsampled_holes(holes, height, width):
    """The holes bilinearly upsampled to full resolution, as uint8 (255 = hole; a quarter
    of float32's memory traffic: 128 of 255 is 0.5), and the region they cover (a row and
    a column slice).

    Where the frame is whole blocks of pixels per cell, the region is the holes' box and a
    cell around it (a third of the full frame's upsampling cost or less): bilinear
    upsampling by a whole factor gives every pixel there the same cells with the same
    weights as in the whole frame, and a pixel further out has only cells of no hole
    around it (0).  Elsewhere the region is the whole frame.
    """
    rows, cols = holes.shape
    fy, fx = height // rows, width // cols
    if fy * rows != height or fx * cols != width:
        r0, r1, c0, c1, fy, fx = 0, rows, 0, cols, height / rows, width / cols
    else:
        r = np.flatnonzero(holes.any(axis=1))
        c = np.flatnonzero(holes.any(axis=0))
        r0, r1 = max(int(r[0]) - 1, 0), min(int(r[-1]) + 2, rows)
        c0, c1 = max(int(c[0]) - 1, 0), min(int(c[-1]) + 2, cols)
    ys = slice(round(r0 * fy), round(r1 * fy))
    xs = slice(round(c0 * fx), round(c1 * fx))
    up = cv2.resize(holes[r0:r1, c0:c1].astype(np.uint8) * np.uint8(255),
                    (xs.stop - xs.start, ys.stop - ys.start), interpolation=cv2.INTER_LINEAR)
    return up, (ys, xs)


@functools.lru_cache(maxsize=8)
def _row_index(height):
    """(height, 1) row numbers in the smallest integer type that holds them exactly."""
    return np.arange(height, dtype=np.int16 if height < 2 ** 15 else np.int32)[:, None]
