"""The one grey-image validator: what it accepts, and the errors it gives."""

import numpy as np
import pytest

from watercraft_vision.core.images import require_grey


def test_accepts_grey_and_squeezes_one_channel():
    grey = np.zeros((9, 12), np.uint8)
    assert require_grey(grey) is grey
    squeezed = require_grey(np.zeros((9, 12, 1), np.uint8))
    assert squeezed.shape == (9, 12)
    assert require_grey(np.zeros((3, 3), np.float32), dtype=None).dtype == np.float32


@pytest.mark.parametrize('image, options, words', [
    (np.zeros((9, 12, 3), np.uint8), {}, 'grey (H, W)'),
    (np.zeros((4, 50), np.uint8), {'min_size': 8}, 'too small'),
    (np.zeros((9, 12), np.float32), {}, 'uint8'),
    (np.zeros((9, 12), object), {'dtype': None}, 'numeric'),
])
def test_refuses_with_a_message_naming_the_user(image, options, words):
    with pytest.raises(ValueError, match='the detector') as err:
        require_grey(image, user='the detector', **options)
    assert words in str(err.value)
