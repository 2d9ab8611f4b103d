"""The vision pipeline without ROS: PSI, horizon, water, obstacles for one frame.

The water edge of a frame comes from the water model (``core.water``: the sky/shore/water
scene model, ``water.variant`` ``improved`` or ``faithful``); ``thesis`` keeps the thesis's
chain for comparison (the horizon, lowered to obstacle feet: ``water_edge``).

``watercraft detect`` and tests use it; the nodes run the same stages one per process.
Pure (numpy/OpenCV); the only clock read is ``time.perf_counter`` for the per-stage ``ms``
figures, which are reported, never used in a decision.
"""

from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field
import math
import time
from typing import Any
from typing import Dict
from typing import List
from typing import Optional
from typing import Sequence

import numpy as np

from watercraft_vision.core.camera import CameraModel
from watercraft_vision.core.horizon import HorizonDetector
from watercraft_vision.core.horizon import HorizonParams
from watercraft_vision.core.horizon import HorizonResult
from watercraft_vision.core.obstacles import ObstacleDetector
from watercraft_vision.core.psi import DEFAULT_WAVELENGTH_NM
from watercraft_vision.core.psi import grey_for_vision
from watercraft_vision.core.water import WaterModel
from watercraft_vision.core.water import WaterParams

WATER_EDGE_STEP_PX = 8

DEFAULT_CONFIG = {
    'wavelength_nm': DEFAULT_WAVELENGTH_NM,   # 0 = automatic (psi.auto_wavelength)
    'auto_interval_frames': 100,              # frames between two automatic choices
    'horizon': {'variant': 'improved', 'blur_sigma': 1.0, 'candidates': 10},
    'obstacles': {'variant': 'improved'},
    'camera_height_m': 1.0,
    'horizontal_fov_deg': 60.0,
    'detect_obstacles': True,
    'water': {'variant': 'improved'},          # improved | faithful | thesis (+ WaterParams)
    # The obstacle step searches the water model's mask (and takes its blobs) instead of
    # everything below the horizon.  Off: measured worse on both box sets' half a
    # (docs/decisions/0005-obstacles-on-real-water.md).
    'obstacles_in_water': False,
}
WATER_VARIANTS = ('improved', 'faithful', 'thesis')


@dataclass
class FrameAnalysis:
    """Everything the pipeline found in one frame.

    Attributes
    ----------
    width, height : int
        Image size.
    grey : (H, W) uint8 ndarray
        The mono8 PSI all stages used.
    horizon : HorizonResult
    obstacles : ObstacleResult or None
        None when the obstacle stage is off (``detect_obstacles`` False).
    water_edge : list of [int, float]
        [column, row] every 8 px and at the last column: the first row of free water
        (``height`` where a column has none; [] when no water was found).  With the
        ``thesis`` water variant: the horizon row lowered to an obstacle's foot row inside
        its box ([] when there is no horizon).
    ms : dict
        Milliseconds per stage: ``psi``, ``horizon``, ``water``, ``obstacles``.
    water : WaterResult or None
        The water model's result (None with the ``thesis`` variant).
    """

    width: int
    height: int
    grey: np.ndarray
    horizon: HorizonResult
    obstacles: object = None
    water_edge: list = field(default_factory=list)
    ms: dict = field(default_factory=dict)
    water: object = None


def water_edge_columns(width: int, step: int = WATER_EDGE_STEP_PX) -> List[int]:
    """Columns 0, step, 2 step, ... and the last column."""
    cols = list(range(0, int(width), step))
    if cols[-1] != width - 1:
        cols.append(int(width) - 1)
    return cols


def water_edge(horizon: HorizonResult, obstacles: Optional[Sequence[Any]], width: int,
               step: int = WATER_EDGE_STEP_PX) -> List[list]:
    """The water edge: the horizon row per sampled column, lowered to obstacle feet.

    Parameters
    ----------
    horizon : HorizonResult
    obstacles : list of Obstacle or None
        Each with ``bbox`` (x, y, w, h) and ``foot_row``.
    width : int
        Image width.

    Returns
    -------
    list of [int, float]
        [] when no horizon was found.
    """
    if not horizon.found:
        return []
    cols = water_edge_columns(width, step)
    rows = horizon.row_at(np.asarray(cols, float))
    edge = []
    for c, r in zip(cols, rows):
        row = float(r)
        for ob in obstacles or []:
            x, _, w, _ = ob.bbox
            if x <= c < x + w:
                row = max(row, float(ob.foot_row))
        edge.append([int(c), row])
    return edge


def _merged(config):
    merged = {k: (dict(v) if isinstance(v, dict) else v) for k, v in DEFAULT_CONFIG.items()}
    for key, value in (config or {}).items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key].update(value)
        else:
            merged[key] = value
    return merged


class Pipeline:
    """PSI -> horizon -> obstacles -> water edge, with the stages' temporal state.

    Parameters
    ----------
    config : dict or None
        Overrides of ``DEFAULT_CONFIG``: ``wavelength_nm`` (0 = chosen automatically from a
        colour frame, again every ``auto_interval_frames`` frames and after ``reset()`` or
        ``choose_wavelength_again()``; the last choice is ``wavelength_in_use``),
        ``horizon`` (fields of HorizonParams, ``variant`` choosing the preset),
        ``obstacles`` (kwargs of ObstacleDetector), ``camera_height_m``,
        ``horizontal_fov_deg`` (camera used when none is given), ``detect_obstacles``,
        ``water`` (``variant``: improved, faithful or thesis; other keys are
        ``WaterParams`` options of that preset), ``obstacles_in_water`` (the obstacle step
        searches the water model's mask and takes its blobs).
    """

    def __init__(self, config: Optional[Dict[str, Any]] = None):
        self.config = _merged(config)
        self.wavelength_in_use = self.config['wavelength_nm'] or None
        self.wavelengths_chosen = []     # every automatic choice, for reports
        self._frames_since_choice = None
        self.horizon_detector = HorizonDetector(HorizonParams(**self.config['horizon']))
        self.water_model = water_model_for(self.config['water'])
        self.obstacle_detector = None
        if self.config['detect_obstacles']:
            self.obstacle_detector = ObstacleDetector(**self.config['obstacles'])

    def choose_wavelength_again(self) -> None:
        """With wavelength 0: choose on the next colour frame (e.g. an unrelated picture)."""
        self._frames_since_choice = None

    def _wavelength_for(self, image, encoding):
        if self.config['wavelength_nm']:
            return self.config['wavelength_nm']
        if encoding == 'mono8':
            return DEFAULT_WAVELENGTH_NM  # unused: a grey image passes through
        if self._frames_since_choice is None or \
                self._frames_since_choice >= self.config['auto_interval_frames']:
            from watercraft_vision.core.psi import auto_wavelength
            self.wavelength_in_use = auto_wavelength(image, encoding)
            self.wavelengths_chosen.append(self.wavelength_in_use)
            self._frames_since_choice = 0
        self._frames_since_choice += 1
        return self.wavelength_in_use

    def reset(self) -> None:
        """Forget temporal state (a new sequence)."""
        self.choose_wavelength_again()
        self.horizon_detector.reset()
        if self.water_model is not None:
            self.water_model.reset()
        if self.obstacle_detector is not None and hasattr(self.obstacle_detector, 'reset'):
            self.obstacle_detector.reset()

    def process(self, image: np.ndarray, encoding: str,
                camera: Optional[CameraModel] = None) -> FrameAnalysis:
        """Analyse one frame.

        Parameters
        ----------
        image : ndarray
            The camera image in ``encoding`` (rgb8, bgr8, rgba8, bgra8 or mono8).
        encoding : str
        camera : CameraModel, optional
            Intrinsics; default an ideal camera of ``horizontal_fov_deg``.

        Returns
        -------
        FrameAnalysis
        """
        ms = {}
        t0 = time.perf_counter()
        grey = grey_for_vision(image, encoding, self._wavelength_for(image, encoding))
        t1 = time.perf_counter()
        horizon = self.horizon_detector.detect(grey)
        t2 = time.perf_counter()
        ms['psi'] = (t1 - t0) * 1e3
        ms['horizon'] = (t2 - t1) * 1e3
        height, width = grey.shape
        water = None
        if self.water_model is not None:
            water = self.water_model.segment(grey if encoding in ('mono8', '8UC1') else image,
                                             encoding=_water_encoding(encoding), psi=grey,
                                             horizon=horizon)
            ms['water'] = (time.perf_counter() - t2) * 1e3
        t2 = time.perf_counter()
        obstacles = None
        if self.obstacle_detector is not None:
            if camera is None:
                camera = CameraModel.from_fov(width, height,
                                              self.config['horizontal_fov_deg'])
            obstacles = self.obstacle_detector.detect(
                grey, horizon, camera, self.config['camera_height_m'],
                **(obstacle_water_inputs(water) if self.config['obstacles_in_water'] else {}))
            ms['obstacles'] = (time.perf_counter() - t2) * 1e3
        if water is not None:
            edge = water.edge_points(WATER_EDGE_STEP_PX)
        else:
            edge = water_edge(horizon, obstacles.obstacles if obstacles is not None else [],
                              width)
        return FrameAnalysis(width, height, grey, horizon, obstacles, edge, ms, water)


def obstacle_water_inputs(water):
    """The obstacle step's water arguments from a WaterResult (none without one).

    The water mask replaces the below-horizon region of the boundary test, the blobs it
    encloses are candidates; a frame where the model found no water keeps the horizon's.
    """
    if water is None or not water.found:
        return {}
    return {'water_mask': water.mask > 0, 'water_blobs': [b.bbox for b in water.blobs]}


def water_model_for(config: Optional[Dict[str, Any]]) -> Optional[WaterModel]:
    """The water model of a ``water`` configuration, or None for the ``thesis`` chain.

    Raises
    ------
    ValueError
        For an unknown variant or option (the message names the known ones).
    """
    options = dict(config or {})
    variant = options.pop('variant', 'improved')
    if variant not in WATER_VARIANTS:
        raise ValueError(f'unknown water variant {variant!r} (one of '
                         f'{", ".join(WATER_VARIANTS)})')
    if variant == 'thesis':
        return None
    unknown = sorted(set(options) - set(WaterParams.field_names()))
    if unknown:
        raise ValueError(f'unknown water option(s) {", ".join(unknown)}')
    return WaterModel(WaterParams.preset(variant, **options))


def _water_encoding(encoding: str) -> str:
    return 'mono8' if encoding in ('mono8', '8UC1') else encoding


def _num(value, digits=3):
    if value is None:
        return None
    value = float(value)
    return round(value, digits) if math.isfinite(value) else None


def analysis_to_record(image_name: str, analysis: FrameAnalysis) -> Dict[str, Any]:
    """The JSON line of ``watercraft detect`` for one analysed frame.

    Returns
    -------
    dict
        ``image, width, height, horizon, water_edge, obstacles [{bbox, bearing_rad,
        range_m, danger}], scale, threshold, ms``; numbers rounded to 3 decimals (ms to 2),
        non-finite values as null.
    """
    horizon = analysis.horizon
    obstacles = []
    scale = threshold = None
    result = analysis.obstacles
    if result is not None:
        for ob in result.obstacles:
            obstacles.append({'bbox': [int(v) for v in ob.bbox],
                              'bearing_rad': _num(ob.bearing_rad, 4),
                              'range_m': _num(ob.range_m, 2),
                              'danger': bool(ob.danger)})
        scale, threshold = _num(result.scale), _num(result.threshold)
    return {
        'image': str(image_name),
        'width': int(analysis.width),
        'height': int(analysis.height),
        'horizon': [[_num(x), _num(y)] for x, y in horizon.points] if horizon.found else [],
        'water_edge': [[int(c), _num(r)] for c, r in analysis.water_edge],
        'obstacles': obstacles,
        'scale': scale,
        'threshold': threshold,
        'ms': {k: round(float(v), 2) for k, v in analysis.ms.items()},
    }
