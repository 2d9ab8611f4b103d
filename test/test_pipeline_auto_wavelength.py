"""Pipeline with wavelength_nm = 0: the automatic PSI wavelength, chosen and re-chosen."""

import numpy as np

from watercraft_vision.core.pipeline import Pipeline
from watercraft_vision.core.psi import wavelength_basis
from watercraft_vision.scenes import make_scene


def test_wavelength_zero_is_chosen_from_the_frame_and_again_on_request():
    scene = make_scene(3, width=320, height=240)
    pipeline = Pipeline({'wavelength_nm': 0, 'auto_interval_frames': 2,
                         'detect_obstacles': False})
    for _ in range(3):
        analysis = pipeline.process(scene.image_rgb, 'rgb8', scene.camera)
    assert analysis.horizon.found
    # chosen on frames 1 and 3 (every 2 frames), each a wavelength of the basis
    assert len(pipeline.wavelengths_chosen) == 2
    assert 400 <= pipeline.wavelength_in_use <= 695
    wavelength_basis(pipeline.wavelength_in_use)  # raises for a non-basis value
    pipeline.choose_wavelength_again()
    pipeline.process(scene.image_rgb, 'rgb8', scene.camera)
    assert len(pipeline.wavelengths_chosen) == 3


def test_grey_frames_need_no_choice():
    pipeline = Pipeline({'wavelength_nm': 0, 'detect_obstacles': False})
    grey = np.tile(np.r_[np.full(60, 200, np.uint8), np.full(60, 60, np.uint8)][:, None],
                   (1, 160))
    analysis = pipeline.process(grey, 'mono8')
    assert pipeline.wavelengths_chosen == []
    assert np.array_equal(analysis.grey, grey)


def test_a_fixed_wavelength_is_never_replaced():
    scene = make_scene(4, width=320, height=240)
    pipeline = Pipeline({'wavelength_nm': 475.0, 'detect_obstacles': False})
    pipeline.process(scene.image_rgb, 'rgb8', scene.camera)
    assert pipeline.wavelengths_chosen == [] and pipeline.wavelength_in_use == 475.0
