"""The obstacle step's parameters: one frozen dataclass, two presets (faithful, improved)."""

from dataclasses import dataclass
from dataclasses import fields
from dataclasses import replace

import numpy as np

from watercraft_vision.core.typed_fields import check_field_types

VARIANTS = ('improved', 'faithful')
PERSISTENCE_OF = ('mask', 'candidates')

# Algorithm 3 as the thesis ran it: scale increments of 0.1 (t = 0.1 .. 12) and 255 bins.
THESIS_SCALES = tuple(round(0.1 * k, 10) for k in range(1, 121))


def _polygon(points):
    """((x, y), ...) of floats in 0..1 from pairs or a flat list; () or >= 3 vertices."""
    values = [float(v) for v in np.asarray(points, dtype=float).ravel()]
    if not values:
        return ()
    if len(values) % 2 or len(values) < 6:
        raise ValueError('hull_polygon needs at least 3 (x, y) vertices, got '
                         f'{len(values)} numbers')
    if any(not 0.0 <= v <= 1.0 for v in values):
        raise ValueError('hull_polygon vertices are fractions of the image size (0..1)')
    return tuple(zip(values[0::2], values[1::2]))


@dataclass(frozen=True, kw_only=True)
class ObstacleParams:
    """Parameters of ``ObstacleDetector``; build them with ``faithful()`` or ``improved()``.

    Attributes
    ----------
    variant : {'improved', 'faithful'}
        ``'faithful'``: Algorithm 3 as written over the whole water region (raw Sobel
        magnitude, one OT trace, the first rise followed to its maximum; every pixel over
        the OT at that scale is boundary).  ``'improved'``: the gradient in units of its
        row's mean water texture, one OT trace per tile against its row band's, and the
        intensity rules (``rules``).
    scales : tuple of float
        Variances t (working-resolution pixels^2), increasing.
    bins : int
        Histogram bins; the error bound e of Theorem 5 is the bin width, range / bins.
    max_width : int or None
        Working width (px); wider images are reduced first.  None = full resolution.
    horizon_margin_px : float
        Rows skipped under the horizon so that its own edge is not taken for an obstacle.
    min_rise_bins : float
        A trace must rise by this many bins to count as an inflection.
    min_area_px : int
        Smallest obstacle, in boundary pixels at working resolution.
    merge_px : int
        Boundary pieces closer than this are one obstacle.
    persistence_k, persistence_n : int
        An obstacle is reported when seen in k of the last n frames (1, 1 = every frame).
    persistence_of : {'mask', 'candidates'}
        What counts as seen in a past frame: any boundary pixel (``'mask'``) or only the
        boxes that passed the rules (``'candidates'``: a glint speck dropped as part of a
        field does not confirm one kept later).
    horizontal_fov_deg : float
        Field of view of the ideal camera used when ``detect`` gets none.
    row_band_px : int
        Rows of the band the mean texture gradient is taken over (``row_normalised``).
    tile_px : int
        Tile side of the per-tile sweep (``tiled_sweep.tiled_sweep``).
    tile_min_fill : float
        Tiles with less than this share of water pixels are skipped.
    tile_contrast : float
        A tile holds an interface when its trace reaches this many times its row band's
        median trace at some scale.
    tile_grow_contrast : float
        Neighbouring tiles join a deciding tile above this contrast (hysteresis in space).
    dark_bodies : bool
        Add compact bodies darker than the water's range (``rules.dark_bodies``).
    body_open_px, body_min_area_px, body_ring_px, body_ring_water, body_min_size_m
        See ``rules.dark_bodies``.
    glint_max_share : float
        A candidate whose largest bright speck holds less than this share of its bright
        pixels is glitter (``rules.is_glint_field``); 0 = no glint test.
    glint_min_px, glint_context_px
        See ``rules.is_glint_field``.
    range_band_px, range_tail, range_margin
        The water's grey-level range per row band (``rules.water_range``).
    min_edge_grey : float
        Candidates in the water (boundary sweep, dark bodies) whose 95th percentile of the
        Sobel magnitude is below this (grey levels per pixel) are dropped
        (``rules.is_faint``); 0 = no such test.
    wake_min_aspect : float
        Candidates at least this many times wider than high are looked at as a boat merged
        with its wake, and cut to the hull when their tall part is short
        (``wakes.hull_of_wake``); 0 = no such test.
    wake_tall_share, wake_max_hull_share
        See ``wakes.hull_of_wake`` (its ``tall_share``, ``max_hull_share``).
    horizon_objects : bool
        Also search a band along the horizon for hulls and sails rising above it
        (``horizon_band.horizon_objects``).
    band_up, band_down, band_k_sigma, band_min_contrast, band_window, band_foot_above,
    band_max_width, band_min_area_px, band_min_height_px, band_clutter_max,
    band_clutter_count, band_min_box_height
        See ``horizon_band.horizon_objects`` (its ``up``, ``down``, ``k_sigma``, ...).
    hull_polygon : tuple of (x, y)
        The boat's own hull (or anything fixed in view) as a polygon in fractions of the
        image width and height (0..1, origin top-left); nothing inside it is an obstacle.
        Empty = no mask.
    danger_range_m : float
        Obstacles nearer than this (flat-water range) are flagged ``danger``.
    """

    variant: str = 'improved'
    scales: tuple = (1.0, 2.0, 4.0, 6.0, 8.0)
    bins: int = 128
    max_width: int | None = 1280
    horizon_margin_px: float = 3.0
    min_rise_bins: float = 1.0
    min_area_px: int = 40
    merge_px: int = 8
    persistence_k: int = 1
    persistence_n: int = 1
    persistence_of: str = 'candidates'
    horizontal_fov_deg: float = 60.0
    row_band_px: int = 16
    tile_px: int = 32
    tile_min_fill: float = 0.25
    tile_contrast: float = 3.0
    tile_grow_contrast: float = 2.5
    dark_bodies: bool = True
    body_open_px: int = 5
    body_min_area_px: int = 25
    body_ring_px: int = 4
    body_ring_water: float = 0.6
    body_min_size_m: float = 0.1
    glint_max_share: float = 0.7
    glint_min_px: int = 50
    glint_context_px: int = 32
    range_band_px: int = 16
    range_tail: float = 0.05
    range_margin: float = 0.7
    min_edge_grey: float = 15.0
    wake_min_aspect: float = 4.0
    wake_tall_share: float = 0.6
    wake_max_hull_share: float = 0.5
    horizon_objects: bool = True
    band_up: float = 0.14
    band_down: float = 0.02
    band_k_sigma: float = 4.0
    band_min_contrast: float = 5.0
    band_window: float = 0.08
    band_foot_above: float = 0.07
    band_max_width: float = 0.3
    band_min_area_px: int = 100
    band_min_height_px: int = 5
    band_clutter_max: float = 0.1
    band_clutter_count: int = 3
    band_min_box_height: float = 0.012
    hull_polygon: tuple = ()
    danger_range_m: float = 30.0

    def __post_init__(self):
        check_field_types(self)
        object.__setattr__(self, 'scales', tuple(float(t) for t in self.scales))
        object.__setattr__(self, 'hull_polygon', _polygon(self.hull_polygon))
        if self.variant not in VARIANTS:
            raise ValueError(f'variant must be one of {VARIANTS}, got {self.variant!r}')
        if not self.scales or any(t <= 0 for t in self.scales) or \
                any(b <= a for a, b in zip(self.scales, self.scales[1:])):
            raise ValueError('scales must be positive and increasing')
        if not 2 <= int(self.bins) <= 4096:
            raise ValueError(f'bins must be in 2..4096, got {self.bins}')
        if not 1 <= int(self.persistence_k) <= int(self.persistence_n):
            raise ValueError('persistence needs 1 <= k <= n, got '
                             f'k={self.persistence_k} n={self.persistence_n}')
        if self.persistence_of not in PERSISTENCE_OF:
            raise ValueError(f'persistence_of must be one of {PERSISTENCE_OF}, '
                             f'got {self.persistence_of!r}')
        if not self.danger_range_m >= 0:
            raise ValueError(f'danger_range_m must be >= 0, got {self.danger_range_m}')
        if int(self.tile_px) < 4:
            raise ValueError(f'tile_px must be at least 4, got {self.tile_px}')

    @classmethod
    def improved(cls, **overrides):
        """The improved variant, its defaults measured on ../shared/data."""
        return cls(**overrides)

    @classmethod
    def faithful(cls, **overrides):
        """Algorithm 3 as the thesis ran it: t = 0.1 .. 12 step 0.1, 255 bins, no rules."""
        preset = dict(variant='faithful', scales=THESIS_SCALES, bins=255, max_width=None,
                      horizon_margin_px=2.0, min_rise_bins=0.0, min_area_px=1, merge_px=0,
                      persistence_of='mask', dark_bodies=False, glint_max_share=0.0,
                      horizon_objects=False, min_edge_grey=0.0, wake_min_aspect=0.0)
        preset.update(overrides)
        return cls(**preset)

    @classmethod
    def preset(cls, variant='improved', **overrides):
        """``faithful(**overrides)`` or ``improved(**overrides)`` by name.

        Raises
        ------
        ValueError
            An unknown variant or parameter name, or a bad value.
        """
        if variant not in VARIANTS:
            raise ValueError(f'variant must be one of {VARIANTS}, got {variant!r}')
        unknown = set(overrides) - {f.name for f in fields(cls)} - {'variant'}
        if unknown:
            raise ValueError(f'unknown obstacle parameters: {", ".join(sorted(unknown))}')
        return getattr(cls, variant)(**overrides)

    def replace(self, **changes):
        """A copy with ``changes`` (validated as at construction)."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f'unknown obstacle parameters: {", ".join(sorted(unknown))}')
        return replace(self, **changes)
