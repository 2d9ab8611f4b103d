"""Pseudo spectra image (PSI): a grey image at one wavelength (thesis chapter 4, Algorithm 1).

A camera integrates the spectrum into R, G, B.  The PSI runs that backwards for three
wavelengths (lu, lv, lw) and keeps the intensity at lv:

- RGB to XYZ with the row-vector convention X = R M (4.1, 4.11, 4.12);
- X = S C (4.5) where row i of C is the CIE 1964 10-degree colour matching functions
  [x(li), y(li), z(li)] at 5 nm (4.4), so S = R M C^-1 (4.6);
- P(x, y) = R(x, y) . T with T the second column of M C^-1 (4.9, 4.10).

The basis (4.13 to 4.15) wraps around the range 400 to 700 nm: lu = lv - 100 nm and
lw = lv + 100 nm, with the index formulas of Algorithm 1 (``wavelength_basis``).

Everything here is pure numpy: no ROS, no clock.  Image coordinates: (H, W) arrays, row 0 at
the top.
"""

from __future__ import annotations

from functools import lru_cache
import os
from typing import Optional
from typing import Sequence
from typing import Tuple

import cv2
import numpy as np
from numpy.typing import ArrayLike

from watercraft_vision.core.stats import percentiles

# RGB to XYZ (OpenCV's matrix, transposed for X = R M; thesis 4.12).
M_RGB_TO_XYZ = np.array([
    [0.412453, 0.212671, 0.019334],
    [0.357580, 0.715160, 0.119193],
    [0.180423, 0.072169, 0.950227],
])

DEFAULT_WAVELENGTH_NM = 415.0
BASIS_START_NM = 400
BASIS_STEP_NM = 5
BASIS_COUNT = 60                      # lv = 400, 405, ..., 695 nm
WAVELENGTHS_NM = BASIS_START_NM + BASIS_STEP_NM * np.arange(BASIS_COUNT)

CMF_FILE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'data',
                        'CIE_xyz_1964_10deg_5nm.csv')

# Default percentiles of the float PSI mapped to 0 and 255 by psi_to_mono8.
MONO8_PERCENTILES = (0.5, 99.5)

GREY_ENCODINGS = ('mono8', '8UC1')
COLOUR_ORDERS = {'rgb8': (0, 1, 2), 'rgba8': (0, 1, 2), 'bgr8': (2, 1, 0),
                 'bgra8': (2, 1, 0), '8UC3': (2, 1, 0)}


@lru_cache(maxsize=1)
def cie1964_10deg_cmf() -> np.ndarray:
    """The CIE 1964 10-degree colour matching functions at 5 nm, as shipped with the package.

    Returns
    -------
    (N, 4) ndarray
        Columns: wavelength in nm (360 to 830, step 5), x_bar_10, y_bar_10, z_bar_10.
        Read-only.

    Notes
    -----
    The table is the CIE's own (``CIE_xyz_1964_10deg.csv``), sampled at its 5 nm rows; the
    tests compare it with the independent copy in colour-science.
    """
    table = np.loadtxt(CMF_FILE, delimiter=',', comments='#')
    table.flags.writeable = False
    return table


def cmf_at(wavelength_nm: float) -> np.ndarray:
    """Return [x_bar, y_bar, z_bar] of the CIE 1964 10-degree observer at a 5 nm wavelength.

    Raises
    ------
    ValueError
        When the wavelength is not a tabulated 5 nm step between 360 and 830 nm.
    """
    table = cie1964_10deg_cmf()
    index = np.flatnonzero(np.isclose(table[:, 0], float(wavelength_nm)))
    if index.size != 1:
        raise ValueError(f'no CIE 1964 10-degree entry at {wavelength_nm} nm '
                         '(5 nm steps from 360 to 830 nm)')
    return table[index[0], 1:].copy()


def wavelength_basis(wavelength_nm: float) -> Tuple[int, int, int]:
    """Return the wavelength triple (lu, lv, lw) of Algorithm 1 for ``lv = wavelength_nm``.

    Parameters
    ----------
    wavelength_nm : float
        One of the 60 basis wavelengths 400, 405, ..., 695 nm.

    Returns
    -------
    (int, int, int)
        (lu, lv, lw) in nm.  With i = (lv - 400) / 5: lu = 400 + 5 (i - 20) if i >= 20 else
        400 + 5 (40 + i); lw = 400 + 5 (i + 20) if i <= 40 else 400 + 5 (i - 40)
        (thesis 4.13 to 4.15).  Example: 415 gives (615, 415, 515).

    Raises
    ------
    ValueError
        When ``wavelength_nm`` is not a basis wavelength.

    Notes
    -----
    The formulas are kept exactly as written: lw reaches 700 nm at i = 40 (lv = 600) and
    wraps to 405 nm at i = 41, so 700 nm is used as an upper wavelength but never as lv.
    """
    i = (float(wavelength_nm) - BASIS_START_NM) / BASIS_STEP_NM
    if not (abs(i - round(i)) < 1e-9 and 0 <= round(i) < BASIS_COUNT):
        raise ValueError(f'wavelength {wavelength_nm} nm is not a basis wavelength '
                         f'({BASIS_START_NM} to {WAVELENGTHS_NM[-1]} nm in {BASIS_STEP_NM} '
                         'nm steps)')
    i = int(round(i))
    u = i - 20 if i >= 20 else 40 + i
    w = i + 20 if i <= 40 else i - 40
    return (BASIS_START_NM + BASIS_STEP_NM * u, BASIS_START_NM + BASIS_STEP_NM * i,
            BASIS_START_NM + BASIS_STEP_NM * w)


def cmf_matrix(wavelength_nm: float) -> np.ndarray:
    """C of (4.4): rows [x, y, z] at (lu, lv, lw) of ``wavelength_basis(wavelength_nm)``."""
    return np.array([cmf_at(lam) for lam in wavelength_basis(wavelength_nm)])


@lru_cache(maxsize=128)
def _psi_vector_cached(wavelength_nm):
    T = (M_RGB_TO_XYZ @ np.linalg.inv(cmf_matrix(wavelength_nm)))[:, 1]
    T.flags.writeable = False
    return T


def psi_vector(wavelength_nm: float = DEFAULT_WAVELENGTH_NM) -> np.ndarray:
    """T of (4.10): the weights of R, G, B giving the PSI at ``wavelength_nm``.

    Parameters
    ----------
    wavelength_nm : float
        A basis wavelength (400 to 695 nm in 5 nm steps).

    Returns
    -------
    (3,) float64 ndarray
        The second column of M C^-1 (4.9), for RGB input in that channel order.
        At 415 nm about (0.0268, 0.0765, 1.4349).

    Raises
    ------
    ValueError
        When the wavelength is not a basis wavelength.
    """
    return _psi_vector_cached(float(wavelength_nm)).copy()


def _rgb_weights(encoding, wavelength_nm):
    """T reordered to the channel order of ``encoding`` (None for grey)."""
    if encoding in GREY_ENCODINGS:
        return None
    try:
        order = COLOUR_ORDERS[encoding]
    except KeyError:
        raise ValueError(f'unsupported encoding {encoding!r} for the PSI '
                         f'(supported: {", ".join(GREY_ENCODINGS + tuple(COLOUR_ORDERS))})'
                         ) from None
    T = psi_vector(wavelength_nm)
    weights = np.empty(3)
    weights[list(order)] = T       # channel c of the image holds RGB component order[c]
    return weights


def _check_image(image, encoding):
    image = np.asarray(image)
    if image.size == 0:
        raise ValueError('empty image')
    if encoding in GREY_ENCODINGS:
        if image.ndim == 3 and image.shape[2] == 1:
            image = image[:, :, 0]
        if image.ndim != 2:
            raise ValueError(f'a {encoding} image must be (H, W), got shape {image.shape}')
    else:
        if image.ndim != 3 or image.shape[2] < 3:
            raise ValueError(f'a {encoding} image must be (H, W, 3 or 4), got shape '
                             f'{image.shape}')
    return image


def pseudo_spectra_image(image: ArrayLike, encoding: str = 'rgb8',
                         wavelength_nm: float = DEFAULT_WAVELENGTH_NM) -> np.ndarray:
    """The PSI P = R . T at one wavelength, as float (Algorithm 1).

    Parameters
    ----------
    image : (H, W, 3 or 4) or (H, W) ndarray
        Camera image, channel order given by ``encoding``; any numeric dtype (uint8 values
        0 to 255 usual).  Alpha channels are ignored.
    encoding : str
        ``'rgb8'``, ``'bgr8'``, ``'rgba8'``, ``'bgra8'``, ``'8UC3'`` (BGR) or grey
        ``'mono8'`` / ``'8UC1'``.
    wavelength_nm : float
        The basis wavelength lv (default 415 nm, where clouds and sky match best).

    Returns
    -------
    (H, W) float32 ndarray
        The intensity at lv in the units of the input (not clipped: the inversion gives
        values below 0 and above 255).  A grey image passes through, converted to float32.

    Raises
    ------
    ValueError
        Empty image, a shape that does not fit the encoding, an unknown encoding or a
        wavelength that is not a basis wavelength.
    """
    image = _check_image(image, encoding)
    weights = _rgb_weights(encoding, wavelength_nm)
    if weights is None:
        return image.astype(np.float32)
    if image.shape[2] != 3:
        image = image[:, :, :3]
    # One dot product per pixel (4.10); float32 is exact enough for 8-bit input.
    return cv2.transform(image.astype(np.float32), weights.astype(np.float32)[None, :])


def psi_difference(image: ArrayLike, encoding: str, wavelength_a_nm: float,
                   wavelength_b_nm: float) -> np.ndarray:
    """PSI(a) - PSI(b), float32 (H, W): e.g. PSI(415) - PSI(475) shows detail under the sky.

    T is linear, so this is one dot product with T(a) - T(b).  A grey image gives zeros.
    """
    image = _check_image(image, encoding)
    wa = _rgb_weights(encoding, wavelength_a_nm)
    if wa is None:
        return np.zeros(image.shape[:2], np.float32)
    wb = _rgb_weights(encoding, wavelength_b_nm)
    return image[:, :, :3].reshape(-1, 3).astype(np.float32).dot(
        (wa - wb).astype(np.float32)).reshape(image.shape[:2])


def psi_to_mono8(psi: np.ndarray, lo: Optional[float] = None, hi: Optional[float] = None,
                 percentiles: Tuple[float, float] = MONO8_PERCENTILES) -> np.ndarray:
    """Map a float PSI to uint8 by an explicit linear stretch with clipping.

    Parameters
    ----------
    psi : (H, W) ndarray
        Float PSI (any range; may be negative or above 255).
    lo, hi : float, optional
        The PSI values mapped to 0 and 255.  When omitted, they are the ``percentiles`` of
        the image (a contrast stretch that keeps 99 % of the pixels unclipped).
    percentiles : (float, float)
        Lower and upper percentile used when ``lo`` / ``hi`` are not given (0.5, 99.5).

    Returns
    -------
    (H, W) uint8 ndarray
        ``round(255 (psi - lo) / (hi - lo))`` clipped to 0..255.  A flat image (hi <= lo)
        maps to the clipped value of ``psi`` itself.

    Notes
    -----
    The inversion of (4.6) is ill-posed: at 415 nm a saturated white pixel gives about 393,
    and negative weights at other wavelengths give values below 0.  Clipping at 0 and 255
    (the raw PSI) would flatten the bright sky near the horizon where the thesis saw
    saturation; a percentile stretch keeps the sky/water step inside the 8 bits.  The
    percentiles are computed on a subsample (every 4th pixel in both directions) for speed.
    """
    psi = np.asarray(psi, dtype=np.float32)
    if psi.ndim != 2 or psi.size == 0:
        raise ValueError(f'psi must be a non-empty (H, W) array, got shape {psi.shape}')
    if lo is None or hi is None:
        sample = psi[::4, ::4]
        p_lo, p_hi = np.percentile(sample, percentiles)
        lo = p_lo if lo is None else lo
        hi = p_hi if hi is None else hi
    lo, hi = float(lo), float(hi)
    if not hi > lo:
        return np.clip(np.rint(psi), 0, 255).astype(np.uint8)
    scale = 255.0 / (hi - lo)
    out = (psi - np.float32(lo)) * np.float32(scale)
    np.clip(out, 0.0, 255.0, out=out)
    return np.rint(out).astype(np.uint8)


def grey_for_vision(image: ArrayLike, encoding: str,
                    wavelength_nm: float = DEFAULT_WAVELENGTH_NM) -> np.ndarray:
    """The mono8 PSI that psi_node publishes and every later stage consumes.

    Parameters
    ----------
    image : ndarray
        Camera image in ``encoding`` (see ``pseudo_spectra_image``).
    encoding : str
        Image encoding; ``mono8`` / ``8UC1`` pass through unchanged (a grey or infrared
        camera: the PSI has nothing to do).
    wavelength_nm : float
        Basis wavelength (default 415 nm).

    Returns
    -------
    (H, W) uint8 ndarray
        ``psi_to_mono8(pseudo_spectra_image(image, encoding, wavelength_nm))`` for colour
        input (percentile stretch, see ``psi_to_mono8``); the grey image itself otherwise.
    """
    if encoding in GREY_ENCODINGS:
        grey = _check_image(image, encoding)
        return grey if grey.dtype == np.uint8 else np.clip(grey, 0, 255).astype(np.uint8)
    image = _check_image(image, encoding)
    weights = _rgb_weights(encoding, wavelength_nm)
    if image.dtype != np.uint8 or image.shape[2] != 3:
        return psi_to_mono8(pseudo_spectra_image(image, encoding, wavelength_nm))
    # The same result as psi_to_mono8(pseudo_spectra_image(...)), with the stretch folded
    # into the weights (P is linear) to save passes over the image.
    # Converted as it is gathered (one copy of the subsample, not two), the same values.
    sample = image[::4, ::4].astype(np.float32).reshape(-1, 3).dot(weights.astype(np.float32))
    lo, hi = percentiles(sample, MONO8_PERCENTILES)
    if not hi > lo:
        return psi_to_mono8(pseudo_spectra_image(image, encoding, wavelength_nm))
    scale = 255.0 / (hi - lo)
    out = cv2.transform(image.astype(np.float32), (weights * scale).astype(np.float32)[None, :])
    out -= np.float32(lo * scale)
    np.clip(out, 0.0, 255.0, out=out)
    return np.rint(out, out=out).astype(np.uint8)


# --- Automatic wavelength selection (the thesis's future work) -------------------------


def wavelength_scores(image: ArrayLike, encoding: str, sky_mask: np.ndarray,
                      water_mask: np.ndarray,
                      wavelengths_nm: Sequence[float] = WAVELENGTHS_NM) -> np.ndarray:
    """Sky/water contrast over sky inhomogeneity, for every basis wavelength at once.

    Parameters
    ----------
    image : (H, W, 3 or 4) ndarray
        Colour image in ``encoding``.
    encoding : str
        A colour encoding.
    sky_mask, water_mask : (H, W) bool ndarray
        Pixels known (or estimated) to be sky (above the horizon) and water (below it).
    wavelengths_nm : sequence of float
        Candidate basis wavelengths (default all 60).

    Returns
    -------
    (N,) float ndarray
        J(l) = (T(l) . (m_sky - m_water))^2 / (T(l)^T (S_sky + S_water) T(l)): the squared
        step between the mean sky and mean water PSI over the variances of the sky PSI
        (clouds) and of the water PSI (Fisher's criterion).  Large is good: clouds vanish
        (small variance) while the horizon stays a strong step.

    Notes
    -----
    P is linear in RGB, so the means and the 3x3 sky covariance are computed once and every
    wavelength costs a few multiplications.  T is scale-free in J (scaling T scales both
    sides alike), so wavelengths with small T are not favoured.
    """
    image = _check_image(image, encoding)
    order = COLOUR_ORDERS.get(encoding)
    if order is None:
        raise ValueError(f'wavelength selection needs a colour image, got {encoding!r}')
    rgb = image[:, :, list(order)].astype(np.float64) if order != (0, 1, 2) \
        else image[:, :, :3].astype(np.float64)
    sky = rgb[np.asarray(sky_mask, bool)]
    water = rgb[np.asarray(water_mask, bool)]
    if len(sky) < 10 or len(water) < 10:
        raise ValueError('need at least 10 sky and 10 water pixels')
    step = sky.mean(axis=0) - water.mean(axis=0)
    cov = np.cov(sky, rowvar=False) + np.cov(water, rowvar=False) + np.eye(3) * 1e-6
    scores = []
    for lam in wavelengths_nm:
        T = psi_vector(lam)
        scores.append(float(T @ step) ** 2 / float(T @ cov @ T))
    return np.array(scores)


def select_wavelength(image: ArrayLike, encoding: str, sky_mask: np.ndarray,
                      water_mask: np.ndarray,
                      wavelengths_nm: Sequence[float] = WAVELENGTHS_NM) -> float:
    """The basis wavelength maximising ``wavelength_scores`` (automatic selection).

    Returns
    -------
    float
        The chosen wavelength in nm.
    """
    scores = wavelength_scores(image, encoding, sky_mask, water_mask, wavelengths_nm)
    return float(np.asarray(wavelengths_nm)[int(np.argmax(scores))])


AUTO_SEED_FRACTION = 1.0 / 3.0


def seed_masks(height: int, width: int,
               fraction: float = AUTO_SEED_FRACTION) -> Tuple[np.ndarray, np.ndarray]:
    """Seed regions for the automatic wavelength: the top and bottom ``fraction`` of rows.

    A boat's forward camera sees water in the bottom of its image and sky (or whatever is
    not water: shore, trees, buildings) in the top; the middle, where the horizon lies, is
    left out.
    """
    rows = np.arange(height)[:, None]
    n = max(1, int(round(fraction * height)))
    top = np.broadcast_to(rows < n, (height, width))
    bottom = np.broadcast_to(rows >= height - n, (height, width))
    return top, bottom


def auto_wavelength(image: ArrayLike, encoding: str, fallback_nm: float = DEFAULT_WAVELENGTH_NM,
                    fraction: float = AUTO_SEED_FRACTION) -> float:
    """Automatic PSI wavelength for a colour frame (``wavelength_nm = 0``).

    Parameters
    ----------
    image : (H, W, 3 or 4) ndarray
        Colour frame in ``encoding``; grey frames give ``fallback_nm``.
    encoding : str
    fallback_nm : float
        Returned for grey frames or frames too small to have seeds.
    fraction : float
        Height of each seed region, fraction of the image (1/3).

    Returns
    -------
    float
        The basis wavelength maximising ``wavelength_scores`` between the top seed (sky and
        what is not water) and the bottom seed (water) of ``seed_masks``: the two regions
        most homogeneous relative to the contrast between them.

    Notes
    -----
    The scores are computed on a 4 x 4 area-averaged copy (the criterion only needs means
    and covariances).  docs/decisions/0006-automatic-wavelength.md records what the choice
    changed on labelled water scenes.
    """
    if encoding in GREY_ENCODINGS:
        return float(fallback_nm)
    image = _check_image(image, encoding)
    h, w = image.shape[:2]
    if h < 12 or w < 4:
        return float(fallback_nm)
    small = cv2.resize(np.ascontiguousarray(image[:, :, :3]), (max(1, w // 4), max(3, h // 4)),
                       interpolation=cv2.INTER_AREA)
    top, bottom = seed_masks(small.shape[0], small.shape[1], fraction)
    small_encoding = 'bgr8' if COLOUR_ORDERS[encoding] == (2, 1, 0) else 'rgb8'
    try:
        return select_wavelength(small, small_encoding, top, bottom)
    except ValueError:
        return float(fallback_nm)
