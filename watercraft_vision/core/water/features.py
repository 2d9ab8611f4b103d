"""Cell features of the scene model: colour, PSI, texture and position on a small grid.

The anchor (water.md, first step) works on a small copy of the frame in which every cell
has a feature vector: its position (row, column) and its colour in a luminance/chroma
space.  Here the colour space is OpenCV's YCrCb (the anchor's choice), each cell's colour
is the area average of its pixels, and two optional channels are added: the luminance's
standard deviation inside the cell (texture) and the PSI.  A grey or infrared image has
luminance only: the model then works with intensity, texture and position.

All features are scaled to about [0, 1] so one outlier density fits every scene.
"""

from dataclasses import dataclass
from dataclasses import field
import functools

import cv2
import numpy as np

COLOUR_CODES = {
    'rgb8': cv2.COLOR_RGB2YCrCb, 'bgr8': cv2.COLOR_BGR2YCrCb,
    'rgba8': cv2.COLOR_RGB2YCrCb, 'bgra8': cv2.COLOR_BGR2YCrCb, '8UC3': cv2.COLOR_BGR2YCrCb,
}
GREY_ENCODINGS = ('mono8', '8UC1')
TEXTURE_SCALE = 48.0      # grey levels of cell standard deviation that map to 1
MIN_IMAGE_PX = 16


@dataclass
class GridFeatures:
    """Features of one frame.

    Attributes
    ----------
    values : (rows * cols, D) float32 ndarray
        One feature vector per cell, row-major.
    names : tuple of str
        Feature names, e.g. ``('row', 'col', 'Y', 'Cr', 'Cb', 'texture')``.
    image : (H, W, C) uint8 ndarray
        The full-resolution image (its own channel order; C = 1 for grey).
    code : int or None
        OpenCV's conversion of ``image`` to YCrCb (None for grey).
    grid_shape : (int, int)
        (rows, cols) of the grid.
    grey : (H, W) uint8 ndarray, optional
        The full-resolution luminance, when it was needed already (``luminance``).
    grey_float : (H, W) float32 ndarray, optional
        The same as float32, when it was needed already (``luminance_float``).
    tables : dict
        Products of the features the EM keeps for the frame (``em.model_table``).
    """

    values: np.ndarray
    names: tuple
    image: np.ndarray
    code: object
    grid_shape: tuple
    grey: np.ndarray = None
    grey_float: np.ndarray = None
    tables: dict = field(default_factory=dict)

    @property
    def shape(self):
        """(H, W) of the full-resolution image."""
        return self.image.shape[:2]

    def colour_in_band(self, rows, columns):
        """YCrCb (or Y) of the full-resolution pixels of a band (uint8, (B, n, C)).

        ``rows`` (B, n) holds the rows to read in each of the ``columns`` (n,).  Only the
        band's own pixels are gathered, then converted as one small image (each pixel's
        conversion is its own): copying every row the band spans instead costs about
        three times as much, those rows being several times the band's height wherever
        the edge tilts or bends.  A contiguous image is read at the flat pixel indices
        rows * W + column, in one gather (a quarter of the cost of two-index fancy
        indexing, the same pixels).
        """
        image = self.image
        columns = np.asarray(columns)[None, :]
        if image.flags.c_contiguous:
            pixels = np.take(image.reshape(-1, image.shape[2]), rows * image.shape[1] + columns,
                             axis=0)
        else:
            pixels = image[rows, columns]
        if self.code is not None:
            pixels = cv2.cvtColor(pixels, self.code)
        return pixels.reshape(rows.shape + (-1,))

    @property
    def colour_index(self):
        """Indices of the colour features (those the full-resolution image also has)."""
        return [self.names.index(n) for n in ('Y', 'Cr', 'Cb') if n in self.names]


def checked_image(image, encoding=None):
    """The image as (H, W, C) uint8 and its YCrCb conversion code (None for grey).

    Parameters
    ----------
    image : ndarray
        (H, W) or (H, W, 1) grey, or (H, W, 3|4) colour, uint8.
    encoding : str, optional
        ``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``, ``mono8`` (default: ``mono8`` for a
        single channel, ``rgb8`` otherwise).

    Raises
    ------
    ValueError
        For another dtype or shape, an image smaller than 16 x 16 px, or an encoding that
        does not match the channels.
    """
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f'the water model needs a uint8 image, got {image.dtype}')
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (3, 4)):
        raise ValueError(f'the water model needs an (H, W) or (H, W, 3|4) image, got '
                         f'{image.shape}')
    if min(image.shape[:2]) < MIN_IMAGE_PX:
        raise ValueError(f'image too small for the water model: {image.shape[:2]}')
    if encoding is None:
        encoding = 'mono8' if image.ndim == 2 else 'rgb8'
    if image.ndim == 2:
        if encoding not in GREY_ENCODINGS:
            raise ValueError(f'a single-channel image cannot be {encoding!r}')
        return image[:, :, None], None
    if encoding not in COLOUR_CODES:
        raise ValueError(f'unsupported encoding {encoding!r} for a colour image (one of '
                         f'{", ".join(COLOUR_CODES)})')
    if image.shape[2] == 4:
        image = np.ascontiguousarray(image[:, :, :3])
    return image, COLOUR_CODES[encoding]


def grey_of(image, code):
    """The luminance of an (H, W, C) image with YCrCb conversion ``code`` (None: grey)."""
    if code is None:
        return image[:, :, 0]
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if code == cv2.COLOR_BGR2YCrCb
                        else cv2.COLOR_RGB2GRAY)


def luminance_float(features):
    """``luminance`` as float32 (kept: the texture and the line both resample it)."""
    if features.grey_float is None:
        features.grey_float = luminance(features).astype(np.float32)
    return features.grey_float


def luminance(features):
    """The full-resolution luminance (grey) of the frame the features were taken from."""
    if features.grey is None:
        features.grey = grey_of(features.image, features.code)
    return features.grey


@functools.lru_cache(maxsize=8)
def _positions(rows, cols, weight):
    """Row and column features of every cell (the same for every frame of a size)."""
    r, c = np.mgrid[0:rows, 0:cols].astype(np.float32)
    return weight * r / (rows - 1), weight * c / (cols - 1)


@functools.lru_cache(maxsize=8)
def _column_summer(block, channels):
    """(block * channels, channels) float32 matrix adding ``block`` interleaved pixels."""
    summer = np.zeros((block * channels, channels), np.float32)
    summer[np.arange(block * channels), np.arange(block * channels) % channels] = 1.0
    return summer


def exact_area_mean(image, size, largest, squares=False):
    """``cv2.resize(image, size, interpolation=cv2.INTER_AREA)`` before its rounding, as
    float32, for a frame made of whole blocks larger than 2 x 2 pixels; else None.

    ``image``: (H, W) or (H, W, C) uint8, or float32 holding whole numbers; ``largest``: the
    largest value a pixel may hold.  ``squares``: the mean of the squares of a float32
    ``image`` instead (``largest`` then bounds the squares), without a full-frame array of
    them.  For such blocks OpenCV adds each block's pixels one
    output pixel at a time, then multiplies by its float 1 / area (a 2 x 2 block has its
    own rounded formula, hence left out): a third of a millisecond for a 640 x 480 colour
    frame to 64 x 48.  The same sums are taken here as whole rows added down each block
    and each block's columns added by one float32 product: all whole numbers under 2^24,
    exact in any order (None where a block's sum could reach 2^24), so the mean is
    OpenCV's to the bit.  uint8 callers round it with ``np.rint`` as OpenCV rounds.
    """
    cols, rows = size
    height, width = image.shape[:2]
    fy, fx = height // rows, width // cols
    if fy * rows != height or fx * cols != width or min(fx, fy) < 2 or fx * fy <= 4 or \
            float(largest) * fx * fy >= 2.0 ** 24 or \
            (image.dtype == np.uint8 and float(largest) * fy >= 2.0 ** 16):
        return None
    channels = image.shape[2] if image.ndim == 3 else 1
    # Row sums in uint16 for uint8 (exact: the bound above), in float32 otherwise.
    blocks = np.ascontiguousarray(image).reshape(rows, fy, -1)
    if squares:
        down = np.einsum('ijk,ijk->ik', blocks, blocks)
    else:
        down = blocks.sum(axis=1, dtype=np.uint16 if image.dtype == np.uint8 else np.float32)
    sums = down.astype(np.float32, copy=False).reshape(rows * cols, fx * channels) @ \
        _column_summer(fx, channels)
    sums *= np.float32(1.0) / np.float32(fx * fy)
    return sums.reshape((rows, cols) + image.shape[2:])


def area_resize(image, size):
    """``cv2.resize(image, size, interpolation=cv2.INTER_AREA)`` of a uint8 image, to the
    bit, by ``exact_area_mean`` where it applies."""
    mean = exact_area_mean(image, size, 255)
    if mean is None:
        return cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return np.rint(mean, out=mean).astype(np.uint8)


def grid_features(image, params, encoding=None, psi=None):
    """The cell features of ``image`` (see the module docstring).

    Parameters
    ----------
    image : ndarray
        The camera image (``to_colour_space``).
    params : WaterParams
        Grid size, ``use_texture``, ``use_psi``, ``position_weight``.
    encoding : str, optional
    psi : (H, W) uint8 ndarray, optional
        The mono8 PSI of the same frame (used when ``params.use_psi``).

    Returns
    -------
    GridFeatures
    """
    image, code = checked_image(image, encoding)
    rows, cols = params.grid_rows, params.grid_cols
    size = (cols, rows)
    # YCrCb is affine in RGB: the area average of the colours converted is the conversion
    # of the area average, so the full frame is never converted.
    small = area_resize(image if code is not None else image[:, :, 0], size)
    if code is not None:
        small = cv2.cvtColor(small, code)
    small = small.reshape(rows, cols, -1).astype(np.float32) / 255.0
    channels = [small[:, :, i] for i in range(small.shape[2])]
    names = ['Y', 'Cr', 'Cb'][:len(channels)]
    grey = grey_float = None
    if params.use_texture:
        grey = grey_of(image, code)
        grey_float = grey.astype(np.float32)
        # The cell means summed from the uint8 frame (a quarter of the float32 copy's
        # bytes, the same sums); the squares' cell means rounded to a grey level squared
        # (a variance error below 0.5), as OpenCV's area resampling of the exact uint16
        # squares rounds them.
        mean = exact_area_mean(grey, size, 255)
        mean_sq = None if mean is None else \
            exact_area_mean(grey_float, size, 255 ** 2, squares=True)
        if mean_sq is None:
            mean = cv2.resize(grey_float, size, interpolation=cv2.INTER_AREA)
            # (Squared in place: a second full-frame array would cost as much as the
            # product.)
            y16 = grey.astype(np.uint16)
            mean_sq = cv2.resize(np.multiply(y16, y16, out=y16), size,
                                 interpolation=cv2.INTER_AREA)
        else:
            np.rint(mean_sq, out=mean_sq)
        std = np.sqrt(np.maximum(mean_sq - mean * mean, 0.0))
        channels.append(np.minimum(std / TEXTURE_SCALE, 2.0))
        names.append('texture')
    if params.use_psi and psi is not None:
        psi = np.asarray(psi)
        if psi.shape != image.shape[:2] or psi.dtype != np.uint8:
            raise ValueError(f'the PSI must be uint8 of the image size {image.shape[:2]}, '
                             f'got {psi.dtype} {psi.shape}')
        channels.append(cv2.resize(psi, size, interpolation=cv2.INTER_AREA)
                        .astype(np.float32) / 255.0)
        names.append('psi')
    values = np.stack(list(_positions(rows, cols, float(params.position_weight))) + channels,
                      axis=-1).reshape(rows * cols, -1)
    return GridFeatures(values, tuple(['row', 'col'] + names), image, code, (rows, cols), grey,
                        grey_float)
