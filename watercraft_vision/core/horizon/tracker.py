"""The horizon detector of a sequence: the chosen variant, and the last horizon as a prior.

Pure numpy/OpenCV: no ROS, no clock.
"""

from __future__ import annotations

from typing import Optional
from typing import Tuple

from numpy.typing import ArrayLike

from watercraft_vision.core.horizon.faithful import detect_faithful
from watercraft_vision.core.horizon.improved import detect_improved
from watercraft_vision.core.horizon.improved import MIN_SIZE_PX
from watercraft_vision.core.horizon.params import HorizonParams
from watercraft_vision.core.horizon.result import HorizonResult
from watercraft_vision.core.images import require_grey

# While the horizon is lost the prior's confidence halves every frame; below this it goes.
PRIOR_FORGET_BELOW = 0.05


def detect_horizon(grey: ArrayLike, params: Optional[HorizonParams] = None) -> HorizonResult:
    """Detect the horizon in one image, with no temporal state.

    Parameters
    ----------
    grey : (H, W) uint8 ndarray
        The PSI (mono8), at least 8 x 8.
    params : HorizonParams, optional
        Variant and options; default ``HorizonParams.improved()``.

    Raises
    ------
    ValueError
        An image that is not (H, W) uint8 of at least 8 x 8.
    """
    params = params if params is not None else HorizonParams.improved()
    if params.variant == 'faithful':
        return detect_faithful(grey, params)
    return detect_improved(grey, params)


class HorizonDetector:
    """Horizon detector with temporal state (the improved variant uses the last horizon).

    Parameters
    ----------
    params : HorizonParams, optional
        Variant and options; default ``HorizonParams.improved()``.  With ``temporal`` (and
        the improved variant) each found horizon is the prior of the next frame
        (``detect_improved``'s ``prior``); the faithful variant keeps no state.
    """

    def __init__(self, params: Optional[HorizonParams] = None):
        self.params = params if params is not None else HorizonParams.improved()
        # (centre row px, confidence, image shape) of the last horizon, or None.
        self._last: Optional[Tuple[float, float, Tuple[int, int]]] = None

    @property
    def variant(self) -> str:
        """The variant that runs: 'improved' or 'faithful'."""
        return self.params.variant

    def reset(self) -> None:
        """Forget the previous horizon (a new sequence, or a camera that moved)."""
        self._last = None

    def detect(self, grey: ArrayLike) -> HorizonResult:
        """Detect the horizon in the next frame of a sequence.

        Parameters
        ----------
        grey : (H, W) uint8 ndarray
            The PSI (mono8), at least 8 x 8.

        Returns
        -------
        HorizonResult

        Raises
        ------
        ValueError
            An image that is not (H, W) uint8 of at least 8 x 8 (the state is kept).
        """
        grey = require_grey(grey, user='the horizon detector', min_size=MIN_SIZE_PX)
        if self.params.variant == 'faithful':
            return detect_faithful(grey, self.params)
        prior = None
        if self.params.temporal and self._last is not None and self._last[2] == grey.shape:
            prior = self._last[:2]
        result = detect_improved(grey, self.params, prior=prior)
        if result.found:
            self._last = (result.centre_row(), result.confidence, grey.shape)
        elif self._last is not None:
            # Fade the prior while the horizon is lost, so an old one cannot hold on.
            row, conf, shape = self._last
            self._last = (row, conf * 0.5, shape) if conf > PRIOR_FORGET_BELOW else None
        return result
