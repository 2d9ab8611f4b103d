"""Parameters of the horizon detector, with the two variants as presets.

``HorizonParams.faithful()`` is the thesis's Algorithm 2 as written (``faithful.py``);
``HorizonParams.improved()`` (the default) the interface search of ``improved.py``.  Any
field can be overridden by keyword: ``HorizonParams.improved(blur_sigma=1.5)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal
from typing import Tuple

from watercraft_vision.core.typed_fields import check_field_types

Variant = Literal['improved', 'faithful']
VARIANTS: Tuple[str, ...] = ('improved', 'faithful')


@dataclass(frozen=True, kw_only=True)
class HorizonParams:
    """Horizon detector parameters (immutable; validated on construction).

    Attributes
    ----------
    variant : {'improved', 'faithful'}
        Which algorithm runs.
    blur_sigma : float
        Standard deviation of the Gaussian before the gradient, px (Algorithm 2 step 2: 1).
    candidates : int
        Faithful: how many of the largest edge components get an ellipse (10).  Improved:
        how many row-separated maxima of the coarse interface score are kept (10).
    temporal : bool
        ``HorizonDetector`` uses the last horizon as a prior (improved variant only).

    The remaining fields are those of the improved variant (``improved.detect_improved``
    documents the steps they steer):

    max_tilt_deg : float
        Largest horizon tilt searched, deg (25).  A ship's bow camera rolls its horizon
        past 20 degrees (oasis_onboard a: water edge 12.0 -> 10.7 % from 20 to 25); at 30
        the river's banks began to pass for tilted horizons (usvinland_river a 3.68 -> 4.07
        %), at 25 not (3.69); the infrared set is the same at all three.
    region_width, coarse_width : int
        Widths of the area-averaged small images on which lines are searched finely
        (80 px) and coarsely (40 px).
    coarse_band : float
        Band height of the coarse interface search, fraction of the image height (0.15).
    fine_bands : tuple of float
        Band heights of the local searches around the best candidate, in turn (0.08, 0.04).
    global_weight : float
        Weight of the whole regions' variances in the coarse score (0.5).
    window : float
        Half-height of the local searches and least row distance between candidates,
        fraction of the height (0.06).
    refine_band : float
        Half-height of the sub-pixel edge search, fraction of the height, plus 2 px (0.015).
    column_step : int
        Columns sampled by the edge refinement, px (4).
    two_phase : bool
        Place the line where the transition ends (two-phase regression) rather than at the
        steepest gradient (True).
    prior_sigma : float
        Width of the temporal prior, fraction of the height (0.05).
    min_inliers : float
        Least share of sampled columns that must carry an inlier edge point (0.3).
    """

    variant: Variant = 'improved'
    blur_sigma: float = 1.0
    candidates: int = 10
    temporal: bool = True
    max_tilt_deg: float = 25.0
    region_width: int = 80
    coarse_width: int = 40
    coarse_band: float = 0.15
    fine_bands: Tuple[float, ...] = (0.08, 0.04)
    global_weight: float = 0.5
    window: float = 0.06
    refine_band: float = 0.015
    column_step: int = 4
    two_phase: bool = True
    prior_sigma: float = 0.05
    min_inliers: float = 0.3

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f'unknown horizon variant {self.variant!r} (one of '
                             f'{", ".join(VARIANTS)})')
        check_field_types(self)
        if not self.blur_sigma >= 0:
            raise ValueError(f'blur_sigma must be >= 0, got {self.blur_sigma}')
        if int(self.candidates) < 1:
            raise ValueError(f'candidates must be >= 1, got {self.candidates}')
        if not 0 < self.max_tilt_deg < 90:
            raise ValueError(f'max_tilt_deg must be in (0, 90), got {self.max_tilt_deg}')
        for name in ('region_width', 'coarse_width', 'column_step'):
            if int(getattr(self, name)) < 1:
                raise ValueError(f'{name} must be >= 1, got {getattr(self, name)}')
        for name in ('coarse_band', 'window', 'refine_band', 'prior_sigma'):
            if not getattr(self, name) > 0:
                raise ValueError(f'{name} must be > 0, got {getattr(self, name)}')
        if not all(b > 0 for b in self.fine_bands):
            raise ValueError(f'fine_bands must be > 0, got {self.fine_bands}')
        if not 0 <= self.min_inliers <= 1:
            raise ValueError(f'min_inliers must be in [0, 1], got {self.min_inliers}')
        if not self.global_weight >= 0:
            raise ValueError(f'global_weight must be >= 0, got {self.global_weight}')
        # Normalise the types once, so a detector never converts per frame.
        object.__setattr__(self, 'candidates', int(self.candidates))
        object.__setattr__(self, 'blur_sigma', float(self.blur_sigma))
        object.__setattr__(self, 'fine_bands', tuple(float(b) for b in self.fine_bands))

    @classmethod
    def faithful(cls, **options) -> HorizonParams:
        """Algorithm 2 as written (blur 1 px, the 10 largest components)."""
        return cls(variant='faithful', **options)

    @classmethod
    def improved(cls, **options) -> HorizonParams:
        """The interface search with sub-pixel, two-phase refinement (the default)."""
        return cls(variant='improved', **options)

    @classmethod
    def preset(cls, variant: str, **options) -> HorizonParams:
        """The preset named ``variant`` ('faithful' or 'improved') with ``options``.

        Raises
        ------
        ValueError
            Unknown variant.
        TypeError
            Unknown option.
        """
        if variant not in VARIANTS:
            raise ValueError(f'unknown horizon variant {variant!r} (one of '
                             f'{", ".join(VARIANTS)})')
        return getattr(cls, variant)(**options)
