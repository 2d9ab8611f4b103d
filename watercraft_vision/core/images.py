"""Validation of the grey images the vision core takes (the mono8 PSI and its gradients).

Every detector checks its input here, so a wrong image gets the same clear ``ValueError``
wherever it enters, before any computation.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from numpy.typing import ArrayLike


def require_grey(image: ArrayLike, *, user: str = 'the vision core', min_size: int = 1,
                 dtype: Optional[type] = np.uint8) -> np.ndarray:
    """The image as an (H, W) array, or a ValueError saying what is wrong with it.

    Parameters
    ----------
    image : array_like
        (H, W) or (H, W, 1).
    user : str
        Who needs the image, for the message (``'the horizon detector'``).
    min_size : int
        Least height and width, px.
    dtype : numpy dtype or None
        Required dtype (uint8, the mono8 PSI); None accepts any numeric or bool dtype.

    Returns
    -------
    (H, W) ndarray
        A view of ``image`` (a single channel squeezed), not copied.

    Raises
    ------
    ValueError
        Not two-dimensional, smaller than ``min_size``, or of another dtype.
    """
    grey = np.asarray(image)
    if grey.ndim == 3 and grey.shape[2] == 1:
        grey = grey[:, :, 0]
    if grey.ndim != 2:
        raise ValueError(f'{user} needs a grey (H, W) image, got shape {grey.shape}')
    if grey.shape[0] < min_size or grey.shape[1] < min_size:
        raise ValueError(f'image too small for {user}: {grey.shape} (at least {min_size} x '
                         f'{min_size})')
    if dtype is not None and grey.dtype != dtype:
        raise ValueError(f'{user} needs {np.dtype(dtype).name} (the mono8 PSI), got '
                         f'{grey.dtype}')
    if dtype is None and not (np.issubdtype(grey.dtype, np.number) or grey.dtype == bool):
        raise ValueError(f'{user} needs a numeric image, got {grey.dtype}')
    return grey


def magnitude(gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """sqrt(gx^2 + gy^2) of two float32 gradient images, the same in every run.

    OpenCV's ``cv2.magnitude`` is not correctly rounded (about a third of its values are one
    float32 step off), and which values depends on the alignment of its buffers, which the
    heap decides: the same frame could give another threshold in another run.  Here the
    squares and their sum are float32 operations in a fixed order and the square root is
    correctly rounded; for Sobel responses of uint8 grey levels (integers below 2^11) the
    sum is exact, so the result is the correctly rounded magnitude.
    """
    out = np.multiply(gx, gx, dtype=np.float32)
    out += np.multiply(gy, gy, dtype=np.float32)
    return np.sqrt(out, out=out)
