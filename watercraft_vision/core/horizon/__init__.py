"""The horizon (thesis chapter 4): Algorithm 2 as written, and the interface search.

``result``: HorizonResult, attitude and line helpers; ``params``: the typed presets;
``moments``: the moment ellipse and Horizon Measure (eqs. 4.16 to 4.21); ``faithful``:
Algorithm 2; ``improved``: the interface search with sub-pixel refinement; ``tracker``:
``HorizonDetector`` over a sequence and ``detect_horizon`` for one image.
"""

from watercraft_vision.core.horizon.faithful import detect_faithful
from watercraft_vision.core.horizon.improved import detect_improved
from watercraft_vision.core.horizon.improved import interface_score
from watercraft_vision.core.horizon.improved import refine_edge
from watercraft_vision.core.horizon.improved import refine_two_phase
from watercraft_vision.core.horizon.moments import component_moments
from watercraft_vision.core.horizon.moments import moment_ellipse
from watercraft_vision.core.horizon.moments import Moments
from watercraft_vision.core.horizon.params import HorizonParams
from watercraft_vision.core.horizon.params import VARIANTS
from watercraft_vision.core.horizon.result import camera_attitude
from watercraft_vision.core.horizon.result import horizon_from_points
from watercraft_vision.core.horizon.result import HorizonResult
from watercraft_vision.core.horizon.result import line_points
from watercraft_vision.core.horizon.tracker import detect_horizon
from watercraft_vision.core.horizon.tracker import HorizonDetector

__all__ = [
    'camera_attitude', 'component_moments', 'detect_faithful', 'detect_horizon',
    'detect_improved', 'horizon_from_points', 'HorizonDetector', 'HorizonParams',
    'HorizonResult', 'interface_score', 'line_points', 'moment_ellipse', 'Moments',
    'refine_edge', 'refine_two_phase', 'VARIANTS',
]
