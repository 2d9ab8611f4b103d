"""sensor_msgs/Image <-> numpy: bit-exact round trips and clear errors."""

from types import SimpleNamespace

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import numpy as np
import pytest

from watercraft_msgs_py.image import array_to_image
from watercraft_msgs_py.image import encoding_layout
from watercraft_msgs_py.image import ENCODINGS
from watercraft_msgs_py.image import image_to_array
from watercraft_msgs_py.image import ImageFormatError
from watercraft_msgs_py.image import to_rgb

LISTED = ['rgb8', 'bgr8', 'rgba8', 'bgra8', 'mono8', 'mono16', '32FC1']


def fake_msg(**fields):
    return SimpleNamespace(**fields)


def random_pixels(rng, encoding, height, width):
    dtype, channels = encoding_layout(encoding)
    shape = (height, width, channels) if channels > 1 else (height, width)
    if dtype.kind == 'f':
        # any bit pattern but NaN payloads survive too: compare bits, not values
        return rng.standard_normal(shape).astype(dtype) * 1e3
    return rng.integers(0, np.iinfo(dtype).max, size=shape, endpoint=True).astype(dtype)


@settings(max_examples=60, deadline=None)
@given(encoding=st.sampled_from(LISTED), height=st.integers(1, 9), width=st.integers(1, 9),
       padding=st.integers(0, 7), big_endian=st.booleans(), seed=st.integers(0, 2**31))
def test_round_trip_is_bit_exact_with_padding_and_byte_order(
        encoding, height, width, padding, big_endian, seed):
    rng = np.random.default_rng(seed)
    pixels = random_pixels(rng, encoding, height, width)
    dtype, _ = encoding_layout(encoding)
    stored = pixels.astype(dtype.newbyteorder('>' if big_endian else '<'))
    rows = [stored[r].tobytes() + b'\xaa' * padding for r in range(height)]
    msg = fake_msg(height=height, width=width, encoding=encoding, is_bigendian=int(big_endian),
                   step=len(rows[0]), data=b''.join(rows))
    decoded = image_to_array(msg)
    assert decoded.dtype == dtype
    assert decoded.tobytes() == np.ascontiguousarray(pixels).tobytes()
    # and back into a message, then out again
    again = image_to_array(array_to_image(decoded, encoding, msg=fake_msg(header=None)))
    assert again.tobytes() == decoded.tobytes()


def test_real_message_round_trip_every_listed_encoding():
    rng = np.random.default_rng(1)
    for encoding in LISTED:
        pixels = random_pixels(rng, encoding, 4, 6)
        msg = array_to_image(pixels, encoding)
        assert type(msg).__name__ == 'Image'
        assert msg.step == msg.width * pixels.itemsize * (pixels.shape[2] if pixels.ndim == 3
                                                           else 1)
        assert image_to_array(msg).tobytes() == pixels.tobytes()


def test_reading_is_zero_copy_and_read_only_for_8_bit():
    data = bytearray(range(24))
    msg = fake_msg(height=2, width=4, encoding='rgb8', is_bigendian=0, step=12, data=data)
    view = image_to_array(msg)
    assert not view.flags.writeable
    data[0] = 99
    assert view[0, 0, 0] == 99  # a view into the message's buffer, not a copy


@pytest.mark.parametrize('fields, message', [
    (dict(encoding='yuv422'), 'unsupported image encoding'),
    (dict(height=0), 'zero-size'),
    (dict(width=0), 'zero-size'),
    (dict(step=5), 'smaller than a row'),
    (dict(data=b'\x00' * 10), 'too short'),
])
def test_malformed_messages_raise_the_documented_error(fields, message):
    base = dict(height=2, width=3, encoding='rgb8', is_bigendian=0, step=9, data=b'\x00' * 18)
    base.update(fields)
    with pytest.raises(ImageFormatError, match=message):
        image_to_array(fake_msg(**base))


def test_image_format_error_is_a_value_error():
    assert issubclass(ImageFormatError, ValueError)


@pytest.mark.parametrize('array, encoding', [
    (np.zeros((2, 2, 3), np.uint16), 'rgb8'),
    (np.zeros((2, 2), np.uint8), 'rgb8'),
    (np.zeros((2, 2, 4), np.uint8), 'bgr8'),
    (np.zeros((0, 2), np.uint8), 'mono8'),
    (np.zeros((2, 2), np.float64), '32FC1'),
])
def test_arrays_that_do_not_fit_the_encoding_are_refused(array, encoding):
    with pytest.raises(ImageFormatError):
        array_to_image(array, encoding, msg=fake_msg(header=None))


def test_to_rgb_reorders_channels_and_drops_alpha():
    rgb = np.arange(2 * 2 * 3, dtype=np.uint8).reshape(2, 2, 3)
    bgr = rgb[:, :, ::-1]
    bgra = np.dstack([bgr, np.full((2, 2), 7, np.uint8)])
    rgba = np.dstack([rgb, np.full((2, 2), 7, np.uint8)])
    for array, encoding in [(rgb, 'rgb8'), (bgr, 'bgr8'), (bgra, 'bgra8'), (rgba, 'rgba8')]:
        assert np.array_equal(to_rgb(array, encoding), rgb), encoding
    assert to_rgb(rgb[:, :, 0], 'mono8') is None


def test_every_known_encoding_has_a_layout():
    for encoding in ENCODINGS:
        dtype, channels = encoding_layout(encoding)
        assert channels in (1, 3, 4) and dtype.itemsize in (1, 2, 4)
