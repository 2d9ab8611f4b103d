"""Pseudo spectra image: Algorithm 1 pinned against hand computation and colour-science."""

import numpy as np
import pytest

from watercraft_vision.core import psi

M = np.array([[0.412453, 0.212671, 0.019334],
              [0.357580, 0.715160, 0.119193],
              [0.180423, 0.072169, 0.950227]])

# CIE 1964 10-degree colour matching functions, typed here from the CIE's table
# (CIE_xyz_1964_10deg.csv) for the wavelengths of the two pinned bases.
CMF_BY_HAND = {
    415: (0.140638, 0.014456, 0.656760),
    515: (0.071358, 0.685660, 0.082248),
    615: (0.950740, 0.461834, 0.000000),
    475: (0.132349, 0.219940, 1.030200),
    575: (0.951162, 0.915175, 0.000000),
    675: (0.0579300, 0.0226017, 0.0000000),
}


def hand_T(lu, lv, lw):
    C = np.array([CMF_BY_HAND[lu], CMF_BY_HAND[lv], CMF_BY_HAND[lw]])
    return (M @ np.linalg.inv(C))[:, 1]


def test_shipped_table_matches_colour_science():
    colour = pytest.importorskip('colour', reason='colour-science (a test requirement) is '
                                 'the independent copy of the CIE table')
    cmfs = colour.MSDS_CMFS['CIE 1964 10 Degree Standard Observer']
    table = psi.cie1964_10deg_cmf()
    assert table.shape == (95, 4)
    assert table[0, 0] == 360 and table[-1, 0] == 830
    assert np.all(np.diff(table[:, 0]) == 5)
    reference = cmfs[table[:, 0]]
    # The CIE CSV rounds 580..610 nm to 5 decimals where colour-science keeps 6.
    np.testing.assert_allclose(table[:, 1:], reference, rtol=0, atol=5.1e-6)
    inside = (table[:, 0] >= 400) & (table[:, 0] <= 700)
    assert inside.sum() == 61


def test_cmf_rows_typed_by_hand_match_the_table():
    for lam, xyz in CMF_BY_HAND.items():
        np.testing.assert_array_equal(psi.cmf_at(lam), xyz)


@pytest.mark.parametrize('lv,basis', [(415, (615, 415, 515)), (475, (675, 475, 575))])
def test_T_pinned_against_hand_computation(lv, basis):
    assert psi.wavelength_basis(lv) == basis
    np.testing.assert_allclose(psi.psi_vector(lv), hand_T(*basis), rtol=1e-12)


def test_T_values_quoted_in_the_issue():
    np.testing.assert_allclose(psi.psi_vector(415), [0.02679, 0.07653, 1.43495], atol=5e-5)
    np.testing.assert_allclose(psi.psi_vector(475), [0.01877, 0.11570, 0.92237], atol=5e-5)


@pytest.mark.parametrize('lv,expected', [
    (400, (600, 400, 500)),     # i = 0: lu wraps to 400 + 5 * 40
    (495, (695, 495, 595)),     # i = 19: last wrapped lu
    (500, (400, 500, 600)),     # i = 20: lu = lv - 100
    (600, (500, 600, 700)),     # i = 40: lw reaches 700
    (605, (505, 605, 405)),     # i = 41: lw wraps to 400 + 5 (i - 40)
    (695, (595, 695, 495)),     # i = 59
])
def test_wrap_around_basis(lv, expected):
    assert psi.wavelength_basis(lv) == expected


def test_every_basis_wavelength_inverts():
    assert len(psi.WAVELENGTHS_NM) == 60
    for lam in psi.WAVELENGTHS_NM:
        lu, lv, lw = psi.wavelength_basis(lam)
        assert lv == lam and 400 <= lu <= 700 and 400 <= lw <= 700
        assert np.all(np.isfinite(psi.psi_vector(lam)))


@pytest.mark.parametrize('bad', [402.0, 700.0, 395.0, 0.0, float('nan')])
def test_non_basis_wavelength_raises(bad):
    with pytest.raises(ValueError):
        psi.psi_vector(bad)


def test_psi_is_the_dot_product_in_any_channel_order():
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, (7, 9, 3), dtype=np.uint8)
    expected = rgb.astype(np.float64) @ psi.psi_vector(415)
    out = psi.pseudo_spectra_image(rgb, 'rgb8', 415)
    assert out.dtype == np.float32 and out.shape == (7, 9)
    np.testing.assert_allclose(out, expected, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(psi.pseudo_spectra_image(rgb[:, :, ::-1], 'bgr8'), out,
                               rtol=1e-6)
    rgba = np.dstack([rgb, np.full((7, 9), 7, np.uint8)])
    np.testing.assert_allclose(psi.pseudo_spectra_image(rgba, 'rgba8'), out, rtol=1e-6)
    bgra = np.dstack([rgb[:, :, ::-1], np.full((7, 9), 7, np.uint8)])
    np.testing.assert_allclose(psi.pseudo_spectra_image(bgra, 'bgra8'), out, rtol=1e-6)


def test_float_psi_is_not_clipped():
    white = np.full((2, 2, 3), 255, np.uint8)
    assert psi.pseudo_spectra_image(white, 'rgb8', 415)[0, 0] > 255  # about 393
    # Some wavelengths have negative weights: a saturated channel goes below 0.
    negative = [lam for lam in psi.WAVELENGTHS_NM if psi.psi_vector(lam).min() < 0]
    assert negative
    lam = negative[0]
    channel = int(np.argmin(psi.psi_vector(lam)))
    pure = np.zeros((1, 1, 3), np.uint8)
    pure[0, 0, channel] = 255
    assert psi.pseudo_spectra_image(pure, 'rgb8', lam)[0, 0] < 0


def test_difference_image():
    rng = np.random.default_rng(2)
    rgb = rng.integers(0, 256, (5, 6, 3), dtype=np.uint8)
    diff = psi.psi_difference(rgb, 'rgb8', 415, 475)
    np.testing.assert_allclose(diff, psi.pseudo_spectra_image(rgb, 'rgb8', 415)
                               - psi.pseudo_spectra_image(rgb, 'rgb8', 475), atol=1e-3)


def test_grey_passes_through():
    grey = np.arange(64, dtype=np.uint8).reshape(8, 8)
    out = psi.grey_for_vision(grey, 'mono8')
    np.testing.assert_array_equal(out, grey)
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(psi.pseudo_spectra_image(grey, 'mono8'), grey)
    assert psi.pseudo_spectra_image(grey, 'mono8').dtype == np.float32


def test_mono8_mapping_is_the_documented_stretch():
    ramp = np.linspace(-50.0, 400.0, 1000, dtype=np.float32).reshape(20, 50)
    out = psi.psi_to_mono8(ramp, lo=0.0, hi=300.0)
    assert out.dtype == np.uint8
    expected = np.clip(np.rint(255.0 * (ramp - 0.0) / 300.0), 0, 255)
    np.testing.assert_array_equal(out, expected)
    auto = psi.psi_to_mono8(ramp)
    lo, hi = np.percentile(ramp[::4, ::4], psi.MONO8_PERCENTILES)
    np.testing.assert_array_equal(auto, np.clip(np.rint(255 * (ramp - lo) / (hi - lo)), 0,
                                                255))
    flat = np.full((4, 4), 300.0, np.float32)
    assert np.all(psi.psi_to_mono8(flat) == 255)


def test_grey_for_vision_equals_the_two_steps():
    rng = np.random.default_rng(3)
    bgr = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    fused = psi.grey_for_vision(bgr, 'bgr8', 415)
    two_steps = psi.psi_to_mono8(psi.pseudo_spectra_image(bgr, 'bgr8', 415))
    assert np.abs(fused.astype(int) - two_steps).max() <= 1


@pytest.mark.parametrize('image,encoding', [
    (np.zeros((0, 4, 3), np.uint8), 'rgb8'),
    (np.zeros((4, 4), np.uint8), 'rgb8'),
    (np.zeros((4, 4, 3), np.uint8), 'mono8'),
    (np.zeros((4, 4, 3), np.uint8), 'yuv422'),
])
def test_bad_input_raises(image, encoding):
    with pytest.raises(ValueError):
        psi.pseudo_spectra_image(image, encoding)


def synthetic_sky(seed=0, height=120, width=160):
    """A blue sky with white clouds over a darker sea (RGB).

    Clouds are brighter than the sky in red and green, as white is, but scatter blue about
    as strongly as the clear sky does: the case the thesis found at 415 nm.
    """
    rng = np.random.default_rng(seed)
    rgb = np.zeros((height, width, 3), np.float64)
    horizon = height // 2
    rgb[:horizon] = (95, 150, 220)
    yy, xx = np.mgrid[:horizon, :width]
    clouds = np.zeros((horizon, width))
    for _ in range(6):
        cy, cx = rng.uniform(5, horizon - 5), rng.uniform(0, width)
        r = rng.uniform(6, 14)
        clouds = np.maximum(clouds, np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * r * r)))
    cloud_rgb = np.array((225, 228, 222))
    rgb[:horizon] = rgb[:horizon] * (1 - clouds[..., None]) + cloud_rgb * clouds[..., None]
    rgb[horizon:] = (40, 70, 95)
    rgb += rng.normal(0, 1.0, rgb.shape)
    cloudy = np.zeros((height, width), bool)
    cloudy[:horizon] = clouds > 0.6
    clear = np.zeros((height, width), bool)
    clear[:horizon] = clouds < 0.05
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8), horizon, cloudy, clear


def test_clouds_vanish_at_415_nm():
    rgb, horizon, cloudy, clear = synthetic_sky()
    assert cloudy.sum() > 100 and clear.sum() > 1000
    sky = np.zeros(rgb.shape[:2], bool)
    sky[:horizon] = True
    water = ~sky

    def contrasts(image):
        cloud_vs_sky = abs(image[cloudy].mean() - image[clear].mean())
        sky_vs_water = abs(image[sky].mean() - image[water].mean())
        return cloud_vs_sky / sky_vs_water

    p415 = psi.pseudo_spectra_image(rgb, 'rgb8', 415)
    luminance = rgb.astype(float) @ np.array([0.299, 0.587, 0.114])
    assert contrasts(p415) < 0.1            # clouds almost gone
    assert contrasts(luminance) > 0.5       # ...but plain grey shows them strongly
    scores = psi.wavelength_scores(rgb, 'rgb8', sky, water)
    assert scores.shape == (60,)
    index_415 = int(np.flatnonzero(psi.WAVELENGTHS_NM == 415)[0])
    index_550 = int(np.flatnonzero(psi.WAVELENGTHS_NM == 550)[0])
    assert scores[index_415] > 10 * scores[index_550]
    chosen = psi.select_wavelength(rgb, 'rgb8', sky, water)
    assert scores[int(np.flatnonzero(psi.WAVELENGTHS_NM == chosen)[0])] == scores.max()
    assert contrasts(psi.pseudo_spectra_image(rgb, 'rgb8', chosen)) < 0.1


def test_auto_wavelength_on_a_synthetic_sky():
    rgb, horizon, cloudy, clear = synthetic_sky(seed=4, height=240, width=320)
    chosen = psi.auto_wavelength(rgb, 'rgb8')
    assert chosen in psi.WAVELENGTHS_NM
    p = psi.pseudo_spectra_image(rgb, 'rgb8', chosen)
    cloud_vs_sky = abs(p[cloudy].mean() - p[clear].mean())
    assert cloud_vs_sky < 0.05 * abs(p[:horizon].mean() - p[horizon:].mean())
    assert 400 <= chosen <= 430          # the thesis's blue band, found without being told
    # The same choice in BGR order; grey frames keep the fallback.
    assert psi.auto_wavelength(rgb[:, :, ::-1], 'bgr8') == chosen
    assert psi.auto_wavelength(rgb[:, :, 0], 'mono8') == psi.DEFAULT_WAVELENGTH_NM


def test_seed_masks():
    top, bottom = psi.seed_masks(9, 4)
    assert top[:3].all() and not top[3:].any()
    assert bottom[6:].all() and not bottom[:6].any()
