"""Parameters of the sky/shore/water scene model, as a typed preset.

``WaterParams.faithful()`` is the model of Kristan et al. (2016) as water.md restates it:
position and a luminance/chroma colour per grid cell, three Gaussians and a uniform
outlier, smoothed priors and posteriors, weak hyperpriors on the components' rows, a warm
start, and the water edge read from the grid.  ``WaterParams.improved()`` (the default)
adds what measurement on the halves of ../shared/data asked for; each field's comment
says which.  Every option is keyword-only so a preset can be varied by name
(``dataclasses.replace`` or ``WaterParams.improved(grid_cols=48)``).
"""

from dataclasses import dataclass
from dataclasses import fields
from dataclasses import replace

from watercraft_vision.core.typed_fields import check_field_types

COMPONENTS = ('sky', 'shore', 'water')


@dataclass(frozen=True, kw_only=True)
class WaterParams:
    """Options of ``WaterModel`` (see the module docstring for the two presets).

    Attributes
    ----------
    variant : str
        Name shown in results and diagnostics.
    grid_cols, grid_rows : int
        Size of the small copy the model is fitted on (cells).
    iterations : int
        EM iterations on the first frame.
    warm_iterations : int
        At most this many EM iterations on a frame started from the previous one (4 in
        the improved preset, as close as 6 on the a halves; 6 in the faithful one).
    tolerance : float
        Stop early when the mean absolute change of the posteriors is below this (0.001
        in both presets: 0.004 measured closer on the a halves run cold, equal in
        `watercraft detect`'s warm-started sequences, and left a shoreless colour sea's
        edge 30 rows low in a 240-row frame, 21 at 0.001).
    smoothing_cells : float
        Standard deviation of the Gaussian kernel that smooths priors and posteriors
        (the mean-field stand-in for the Markov random field), in cells.
    outlier_density : float
        Density of the uniform outlier component in the normalised feature space.
    sky_band : float
        Initial sky/shore boundary, as a fraction of the height (the horizon instead when
        one is known).
    band_softness_cells : float
        Width of the logistic step between two initial bands, in cells.
    water_start : float
        Initial shore/water boundary, as a share of the distance from the sky/shore
        boundary to the bottom.
    line_start : bool
        Start the shore/water boundary at the frame's strongest near-horizontal edge
        in the luminance (``lines.strongest_line``) instead of ``water_start`` (when it lies
        below the sky/shore boundary): EM stays near its start, so the start should come
        from the frame.
    line_weight : float
        Pull of that line on the column split (log-odds units per cell away from it;
        0 = none; ``edge.split_edge``); not on a two-region fit, which has no shore.
    line_cap_cells : float
        Distance (cells) beyond which the pull grows no more (5: on the a halves as close
        as 3 on the lake and the coast, closer on the river, since EM stops sooner).
    horizon_line_weight, horizon_line_cap_cells : float
        The same pull where the line is not a shore's foot (on the sea horizon, a far
        coast, a cloud).  Far water, lighter and hazier than the near water, is otherwise
        taken by the shore part and the edge drops to the middle of the water.  Kept under
        the largest log-odds step a cell can give (2 x 9.2: cells clipped at 1e-4), so a
        cell that is surely sky or shore always outweighs it and only doubtful cells follow
        the line, and uncapped (48: the grid's height).  10: 6 to 14 tie on the a halves
        (with position_conditional on: the river 5.32 -> 5.20 %, the coast and the lake
        equal); 25 to 50 with the foot's cap of 5 were closer on the lake but overrode sure
        shore, and at 40 put a textured shore band 10 cells high under the water (the
        water model tests' scene).
    line_lifts_horizon : bool
        Where the line lies a cell or more above a detected horizon, the horizon prior's
        "no water above it" starts at the line instead: a horizon detector that took a
        haze band or a wake in the water for the horizon otherwise forbids the far water
        (on the a halves the river's IoU 0.886 -> 0.892, the edges equal).
    grow_step : float
        Continue the water upward, column by column, through cells that differ from the
        one under it by less than this in every colour channel (``grow.grow_water``), up
        to the strongest line (or the horizon): far water changes gradually, a shore or a
        hull with a step (0 = off).  0.05: on the a halves the edges as close, the IoU
        higher on all three (coast 0.946 -> 0.952, lake 0.967 -> 0.974, river 0.896 ->
        0.915), the share of columns claiming water over shore up by at most 0.5 points;
        0.08 added 0.7 to 0.8 points of that for a few thousandths of IoU.
    line_inside_water_cells, open_water_horizon_cells : float
        The line is dropped (no pull, no barrier to the growth; the horizon bounds the
        water instead) when, in most columns, the fitted water reaches more than
        ``line_inside_water_cells`` above it and to within ``open_water_horizon_cells`` of
        the sea horizon: the line then lies inside open water (a wake, a ship's waterline,
        the bow's railing), not at its edge (0 = off).  Without the horizon condition a
        lake's quay, taken for water by the mixture, lost the line's pull (lake b: columns
        claiming shore as water 25 -> 30 %).  3 and 10 on the a halves: coast 10.7 -> 8.4
        % (IoU 0.949 -> 0.964), lake and river unchanged (2 and 4 cells as close on the
        coast, the river 0.08 worse; a horizon margin of 6 cost the coast 0.3, 16 moved the
        lake).
    reflection_min_score : float
        Take the axis of a mirror (``reflection.reflection_axis``) for the line when its
        mean correlation reaches this (0 = never): on calm water the shore's reflection
        has the shore's colours and the edge otherwise drops to the reflection's foot.
        0.45: the river's a half 5.20 -> 3.66 %, the lake and the coast unchanged; 0.40
        and 0.42 took patterns on the lake for mirrors (1.58 -> 4.5 and 4.0 %), 0.48 was
        about as close on the river (3.71 %), 0.50 missed river mirrors (4.35 %).
    hyperprior_rows : tuple of float
        Typical row (fraction of the height) of the sky, shore and water means.
    hyperprior_strength : float
        Weight of the row hyperprior in equivalent cells (weak: a few per cent of the grid).
    position_weight : float
        Scale of the position features against the colour ones (1 = unit range both).
    position_features : bool
        Whether row and column are features of the Gaussians (the anchor's choice); without
        them position acts through the priors only.
    position_conditional : bool
        Score a cell by its features given its position, p(colour | row, column), instead
        of the joint density: a region that is a half-plane (the water below its edge) is
        not Gaussian in its row, and the joint density pushes its far rows, the ones at the
        edge, into the shore; the trend of colour with distance is kept.  On (the
        improved preset): the IoU on every a half rose (coast 0.90 -> 0.94, lake 0.95 ->
        0.97, river 0.86 -> 0.89), the edge closer on the coast, within 0.05 % elsewhere.
    use_texture : bool
        Add the cell's luminance standard deviation as a feature (shore is textured,
        sky and water mostly not).
    use_psi : bool
        Add the PSI (mono8) as a feature when it is given.
    warm_blend : float
        Share of the previous frame's priors in a warm start (the rest: fresh bands).
    horizon_prior : bool
        Use a given sea horizon as a prior: no water above it, no sky below it.
    grey_two_regions : bool
        On a grey image with a usable horizon, fit two regions (sky above it, water below)
        and no shore: without chroma, a shore part takes the far sea, which is darker or
        brighter than the near water only by distance.
    horizon_margin : float
        Margin of that prior, as a fraction of the height.
    horizon_min_confidence : float
        Horizons less confident than this are not used as a prior.
    column_split : bool
        Read the edge as the best split of each grid column, continuous across columns
        (``edge.split_edge``), instead of the top of the cleaned water region.
    edge_smoothness : float
        Cost per row of jump between neighbouring columns of that split (log-odds units).
    merge_distance : float
        A shore whose appearance is closer to the water's than this Bhattacharyya distance
        is water (the open sea has no shore; 0 = never merge).
    refine_edge : bool
        Refine the water edge at full resolution (else the grid's edge, in steps).
    refine_band_cells : float
        Half height of the full-resolution search band around the grid edge, in cells
        (one: closer than 0.75, 1.25, 1.5 or 2 on the a halves, and cheaper).
    refine_ratio_clip : float
        Clip of the per-pixel log-likelihood ratio (one odd pixel must not decide).
    refine_gradient_weight : float
        Weight of the luminance step at the split against the ratio sums (the water edge is
        usually a contrast edge too).
    edge_median_px : int
        Median filter along the refined edge (columns; odd, 1 = none).
    min_blob_cells : int
        Smallest non-water blob inside the water that is reported.
    """

    variant: str = 'improved'
    grid_cols: int = 64
    grid_rows: int = 48
    iterations: int = 12
    warm_iterations: int = 4
    tolerance: float = 1e-3
    smoothing_cells: float = 1.0
    outlier_density: float = 0.05
    sky_band: float = 0.3
    band_softness_cells: float = 1.5
    water_start: float = 0.3
    line_start: bool = True
    line_weight: float = 50.0
    line_cap_cells: float = 5.0
    horizon_line_weight: float = 10.0
    horizon_line_cap_cells: float = 48.0
    line_lifts_horizon: bool = True
    grow_step: float = 0.05
    reflection_min_score: float = 0.45
    line_inside_water_cells: float = 3.0
    open_water_horizon_cells: float = 10.0
    hyperprior_rows: tuple = (0.15, 0.4, 0.75)
    hyperprior_strength: float = 0.02
    position_weight: float = 1.0
    position_features: bool = True
    position_conditional: bool = True
    use_texture: bool = True
    use_psi: bool = False
    warm_blend: float = 0.5
    horizon_prior: bool = True
    grey_two_regions: bool = True
    horizon_margin: float = 0.01
    horizon_min_confidence: float = 0.2
    column_split: bool = True
    edge_smoothness: float = 1.0
    merge_distance: float = 0.0
    refine_edge: bool = True
    refine_band_cells: float = 1.0
    refine_ratio_clip: float = 10.0
    refine_gradient_weight: float = 0.0
    edge_median_px: int = 9
    min_blob_cells: int = 2

    def __post_init__(self):
        check_field_types(self)
        if self.grid_cols < 8 or self.grid_rows < 8:
            raise ValueError(f'the grid must be at least 8 x 8 cells, got '
                             f'{self.grid_cols} x {self.grid_rows}')
        if self.iterations < 1 or self.warm_iterations < 1:
            raise ValueError('iterations and warm_iterations must be >= 1')
        if not self.smoothing_cells >= 0:
            raise ValueError(f'smoothing_cells must be >= 0, got {self.smoothing_cells}')
        if not self.outlier_density > 0:
            raise ValueError(f'outlier_density must be > 0, got {self.outlier_density}')
        if not 0 < self.sky_band < 1:
            raise ValueError(f'sky_band must be in (0, 1), got {self.sky_band}')
        if not 0 <= self.water_start < 1:
            raise ValueError(f'water_start must be in [0, 1), got {self.water_start}')
        if len(self.hyperprior_rows) != len(COMPONENTS):
            raise ValueError('hyperprior_rows needs one row per component (sky, shore, water)')
        if not 0 <= self.warm_blend <= 1:
            raise ValueError(f'warm_blend must be in [0, 1], got {self.warm_blend}')
        if self.edge_median_px < 1 or self.edge_median_px % 2 == 0:
            raise ValueError(f'edge_median_px must be odd and >= 1, got {self.edge_median_px}')

    @classmethod
    def faithful(cls, **overrides):
        """The anchor's model as restated in water.md (grid edge, colour and position)."""
        base = cls(variant='faithful', tolerance=1e-3, warm_iterations=6, use_texture=False,
                   line_start=False, line_weight=0.0, horizon_line_weight=0.0,
                   position_conditional=False, line_lifts_horizon=False, grow_step=0.0,
                   reflection_min_score=0.0, line_inside_water_cells=0.0,
                   use_psi=False, horizon_prior=False, column_split=False,
                   grey_two_regions=False,
                   refine_edge=False, edge_median_px=1)
        return replace(base, **overrides)

    @classmethod
    def improved(cls, **overrides):
        """The default: texture feature, horizon prior, a start from the frame's strongest
        near-horizontal edge, full-resolution edge refinement."""
        return replace(cls(), **overrides)

    @classmethod
    def preset(cls, name, **overrides):
        """``faithful`` or ``improved`` by name (for configuration files and the CLI)."""
        if name not in ('faithful', 'improved'):
            raise ValueError(f'unknown water model preset {name!r} (faithful or improved)')
        return getattr(cls, name)(**overrides)

    @classmethod
    def field_names(cls):
        """Names of the options (for parameter validation in nodes)."""
        return tuple(f.name for f in fields(cls))
