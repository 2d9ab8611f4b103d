"""The water model of one camera: fit each frame, started from the previous one.

``WaterModel(params).segment(image, psi=..., horizon=...)`` runs the anchor's steps
(water.md) in order: the feature grid (``features``), the band or warm-start priors and the
horizon prior, EM (``em.fit``), the cleaned water region and its edge (``edge``), refined at
full resolution, and the non-water blobs inside the water (``blobs``).  The only state is
the warm start; ``reset()`` forgets it.
"""

from dataclasses import dataclass
from dataclasses import field

import numpy as np

from watercraft_vision.core.stats import median
from watercraft_vision.core.water import edge as edge_ops
from watercraft_vision.core.water.blobs import find_blobs
from watercraft_vision.core.water.blobs import holes_below_edge
from watercraft_vision.core.water.em import band_priors
from watercraft_vision.core.water.em import fit
from watercraft_vision.core.water.em import model_dims
from watercraft_vision.core.water.em import model_table
from watercraft_vision.core.water.em import normalise
from watercraft_vision.core.water.em import SHORE
from watercraft_vision.core.water.em import shore_is_water
from watercraft_vision.core.water.em import SKY
from watercraft_vision.core.water.em import table_moments
from watercraft_vision.core.water.em import WATER
from watercraft_vision.core.water.features import grid_features
from watercraft_vision.core.water.features import luminance_float
from watercraft_vision.core.water.grow import grow_water
from watercraft_vision.core.water.lines import strongest_line
from watercraft_vision.core.water.params import WaterParams
from watercraft_vision.core.water.reduce import Halvings
from watercraft_vision.core.water.reflection import reflection_axis

STRUCTURE_FLOOR = 0.02     # prior factor of a part the horizon rules out
GROWN_WATER = 0.99         # water posterior of a cell the water reached by gradual steps


@dataclass
class WaterResult:
    """The free water in one frame.

    Attributes
    ----------
    mask : (H, W) uint8 ndarray
        255 = water, 0 = anything else, at full resolution.
    edge_rows : (W,) float ndarray
        Per column, the first row of free water (``height`` where a column has none).
    confidence : float
        In [0, 1]: how clearly the water differs from what is above its edge.
    blobs : list of WaterBlob
        Non-water blobs enclosed by the water (obstacle candidates).
    water_probability : (rows, cols) float ndarray
        The grid's water posterior (for drawing and diagnostics).
    variant : str
        The preset that produced it.
    iterations : int
        EM iterations run on this frame.
    warm : bool
        Whether the frame was started from the previous one.
    """

    mask: np.ndarray
    edge_rows: np.ndarray
    confidence: float
    blobs: list = field(default_factory=list)
    water_probability: np.ndarray = None
    variant: str = ''
    iterations: int = 0
    warm: bool = False

    @property
    def height(self):
        return int(self.mask.shape[0])

    @property
    def width(self):
        return int(self.mask.shape[1])

    @property
    def found(self):
        """Whether any column has free water."""
        return bool(np.any(self.edge_rows < self.height))

    def edge_points(self, step=8):
        """[[column, row], ...] every ``step`` columns and at the last one ([] when no water).

        Columns without water carry the row ``height`` (no free water there).
        """
        if not self.found:
            return []
        cols = list(range(0, self.width, int(step)))
        if cols[-1] != self.width - 1:
            cols.append(self.width - 1)
        return [[int(c), float(self.edge_rows[c])] for c in cols]


def horizon_rows(horizon, width):
    """Rows of a usable horizon at every column, or None (duck-typed ``HorizonResult``)."""
    if horizon is None or not getattr(horizon, 'found', False):
        return None
    return np.asarray(horizon.row_at(np.arange(width, dtype=float)), float)


class WaterModel:
    """Sky/shore/water segmentation with a warm start (see the module docstring).

    Parameters
    ----------
    params : WaterParams, optional
        Default ``WaterParams.improved()``.
    """

    def __init__(self, params=None):
        self.params = params if params is not None else WaterParams.improved()
        if not isinstance(self.params, WaterParams):
            raise TypeError(f'params must be a WaterParams, got {type(self.params).__name__}')
        self._state = None
        self._shape = None

    def reset(self):
        """Forget the previous frame (a new sequence, or a camera that moved)."""
        self._state = None
        self._shape = None

    def _bands(self, grid_shape, height, h_rows, line_cells=None):
        """Per column, the starting sky/shore and shore/water boundaries (cells), and
        the weight and cap of the pull of the line (``line_cells``, grid rows) on the
        water edge: ``line_weight`` where it lies a cell or more below the sky/shore
        boundary (a shore's foot), else (the sea horizon, a far coast, a cloud)
        ``horizon_line_weight``."""
        rows, cols = grid_shape
        if h_rows is None:
            h = np.full(cols, self.params.sky_band * rows)
        else:
            h = np.clip(edge_ops.columns_to_grid(h_rows, grid_shape, height), 0.0, rows)
        water_top = h + self.params.water_start * (rows - h)
        pull = (0.0, 0.0)
        if line_cells is not None:
            line = np.clip(line_cells, 0.0, rows)
            # A line above the sky/shore boundary is a cloud or the horizon itself: then
            # the shore band starts where it did and the line lowers only the sky.
            below = float(median(line - h))
            p = self.params
            pull = (p.line_weight, p.line_cap_cells) if below >= 1.0 else \
                (p.horizon_line_weight, p.horizon_line_cap_cells)
            if below >= 0:
                water_top = np.maximum(line, h)
            else:
                h = np.minimum(h, line)
        return np.stack([h, water_top]), pull

    def _structure(self, grid_shape, height, h_rows, water_rows=None):
        rows, cols = grid_shape
        centres = ((np.arange(cols) + 0.5) * len(h_rows) / cols).astype(int)
        h = h_rows[centres][None, :]
        top = h if water_rows is None else np.minimum(h, water_rows[centres][None, :])
        y = (np.arange(rows)[:, None] + 0.5) * height / rows
        margin = self.params.horizon_margin * height
        # Written as (part, row, col) planes, EM's own layout, and handed over as their
        # (row, col, part) view: EM then takes the planes as they are, without a copy.
        planes = np.ones((4, rows, cols), np.float32)
        planes[WATER] = np.where(y < top - margin, STRUCTURE_FLOOR, 1.0)
        planes[SKY] = np.where(y > h + margin, STRUCTURE_FLOOR, 1.0)
        return np.moveaxis(planes, 0, -1)

    def segment(self, image, *, encoding=None, psi=None, horizon=None):
        """Find the free water in the next frame.

        Parameters
        ----------
        image : ndarray
            uint8 colour (H, W, 3|4) or grey (H, W).
        encoding : str, optional
            ``rgb8`` (default for colour), ``bgr8``, ``rgba8``, ``bgra8``, ``mono8``.
        psi : (H, W) uint8 ndarray, optional
            The frame's PSI (a feature when ``params.use_psi``).
        horizon : HorizonResult, optional
            The sea horizon of this frame: a prior when found and confident enough.

        Returns
        -------
        WaterResult

        Raises
        ------
        ValueError
            For an image the model cannot use (dtype, shape, size, encoding); the warm
            start is kept.
        """
        p = self.params
        features = grid_features(image, p, encoding, psi)
        height, width = features.shape
        grid_shape = features.grid_shape
        h_rows = None
        if p.horizon_prior and horizon is not None and \
                getattr(horizon, 'confidence', 0.0) >= p.horizon_min_confidence:
            h_rows = horizon_rows(horizon, width)
        two_regions = h_rows is not None and p.grey_two_regions and features.code is None
        line_rows = None
        if p.line_start or (p.line_weight > 0 and not two_regions):
            line_rows = start_line(luminance_float(features), p, two_regions)
        line_cells = None if line_rows is None else \
            edge_ops.columns_to_grid(line_rows, grid_shape, height)
        structure = None
        if h_rows is not None:
            lift = None
            if p.line_lifts_horizon and line_rows is not None and not two_regions and \
                    median(line_rows - h_rows) <= -height / grid_shape[0]:
                lift = line_rows
            structure = self._structure(grid_shape, height, h_rows, lift)
        if two_regions:
            structure[:, :, SHORE] = STRUCTURE_FLOOR
        bands, pull = self._bands(grid_shape, height, h_rows, line_cells)
        if not p.line_start:
            bands, _ = self._bands(grid_shape, height, h_rows)
        priors = band_priors(grid_shape, bands, p.band_softness_cells)
        previous = self._state
        warm = previous is not None and self._shape == (height, width) and \
            previous.names == features.names
        start = None
        if warm:
            priors = normalise(p.warm_blend * previous.priors + (1 - p.warm_blend) * priors)
            fresh = table_moments(model_table(features, p),
                                  np.ascontiguousarray(priors.reshape(-1, 4)[:, :3].T),
                                  model_dims(features, p))
            start = (0.5 * (previous.means + fresh[0]),
                     0.5 * (previous.covariances + fresh[1]))
        state = fit(features, priors.astype(np.float32, copy=False), p, structure,
                    p.warm_iterations if warm else p.iterations, start)
        posteriors = state.posteriors
        if two_regions:
            # The shore's Gaussian is fitted to almost no weight: it takes no cell.
            posteriors = posteriors.copy()
            posteriors[:, :, SHORE] = 0.0
        winner = np.argmax(posteriors, axis=2)
        water_parts = state.posteriors[:, :, WATER]
        merged = p.merge_distance > 0 and shore_is_water(state, p)
        if merged:
            winner = np.where(winner == SHORE, WATER, winner)
            water_parts = water_parts + state.posteriors[:, :, SHORE]
        water = edge_ops.clean_water(winner)
        if line_cells is not None and h_rows is not None and p.line_inside_water_cells > 0 \
                and line_inside_water(water, line_cells, edge_ops.columns_to_grid(
                    h_rows, grid_shape, height), p.line_inside_water_cells,
                    p.open_water_horizon_cells):
            line_cells, pull = None, (0.0, 0.0)
        if p.grow_step > 0 and not two_regions and (line_cells is not None or h_rows is not None):
            barrier = line_cells if line_cells is not None else edge_ops.columns_to_grid(
                h_rows - p.horizon_margin * height, grid_shape, height)
            colour = features.values.reshape(grid_shape + (-1,))[:, :, features.colour_index]
            grown = grow_water(colour, water, barrier, p.grow_step)
            water = water | grown
            water_parts = np.where(grown, np.maximum(water_parts, GROWN_WATER), water_parts)
        edge_cells = edge_ops.grid_edge(water)
        if p.column_split:
            probability = np.where(water | (np.arange(grid_shape[0])[:, None] <
                                            edge_cells[None, :]),
                                   water_parts, 0.0)
            # With no shore part (two regions) the edge is the sky/water boundary, which
            # the horizon already places.
            pulled = pull[0] > 0 and not two_regions
            edge_cells = edge_ops.split_edge(probability, p.edge_smoothness,
                                             edge_cells < grid_shape[0],
                                             line_cells if pulled else None, *pull)
            rows_idx = np.arange(grid_shape[0])[:, None]
            water = water & (rows_idx >= edge_cells[None, :])
        has_water = edge_ops.edge_to_columns(edge_cells < grid_shape[0], grid_shape,
                                             width, 1).astype(bool)
        edge_px = edge_ops.edge_to_columns(edge_cells, grid_shape, width, height)
        if p.refine_edge and has_water.any():
            highest = None if h_rows is None else h_rows - p.horizon_margin * height
            edge_px = edge_ops.refine(edge_px, has_water, features, state, p,
                                      'water' if merged else 'none' if two_regions else 'other',
                                      highest)
        holes = holes_below_edge(water, edge_cells)
        mask = edge_ops.full_mask(edge_px, holes, height, width)
        self._state, self._shape = state, (height, width)
        probability = water_parts
        return WaterResult(mask, edge_px, _confidence(probability, water, edge_cells),
                           find_blobs(holes, width, height, p.min_blob_cells),
                           probability, p.variant, state.iterations, warm)


def start_line(grey, params, two_regions=False):
    """Rows per column of the line the water edge starts from and is pulled toward.

    A clear mirror axis (``reflection_axis``, score at least ``reflection_min_score``)
    wins over the strongest Hough line, so the mirror is measured first and the line is
    searched only when no mirror takes its place (a third of the frames skip the Hough
    transform).  Both share the halvings of ``grey``.
    """
    halvings = Halvings(grey)
    if params.reflection_min_score > 0 and not two_regions:
        mirror_rows, score = reflection_axis(grey, halvings=halvings)
        if mirror_rows is not None and score >= params.reflection_min_score:
            return mirror_rows
    return strongest_line(grey, halvings=halvings)


def line_inside_water(water, line_cells, horizon_cells, margin_cells, horizon_margin_cells):
    """Whether the line lies inside open water: in most columns that hold water, the
    fitted water reaches more than ``margin_cells`` above the line and to within
    ``horizon_margin_cells`` of the sea horizon (a lake's water stops at the shore's foot,
    far under its horizon, and a line there is that foot)."""
    has = water.any(axis=0)
    if not has.any():
        return False
    top = edge_ops.grid_edge(water)[has]
    above_line = line_cells[has] - top > margin_cells
    up_to_horizon = top - horizon_cells[has] <= horizon_margin_cells
    return float(np.mean(above_line & up_to_horizon)) > 0.5


def _confidence(probability, water, edge_cells):
    """Mean contrast of the water posterior across the edge (two cells each side)."""
    rows, cols = water.shape
    edge = edge_cells.astype(int)
    valid = edge < rows
    if not water.any() or not valid.any():
        return 0.0
    r = np.arange(rows)[:, None]
    below = (r >= edge[None, :]) & (r < edge[None, :] + 2)
    above = (r < edge[None, :]) & (r >= edge[None, :] - 2)
    n_below = np.maximum(below.sum(axis=0), 1)
    n_above = np.maximum(above.sum(axis=0), 1)
    contrast = (probability * below).sum(axis=0) / n_below - \
        (probability * above).sum(axis=0) / n_above
    return float(np.clip(contrast[valid].mean(), 0.0, 1.0))
