"""sensor_msgs/Image <-> numpy, without cv_bridge (not on PyPI).

Works on any object with the Image fields (``height``, ``width``, ``encoding``,
``is_bigendian``, ``step``, ``data``), so it is tested without rclpy.  Reading is zero-copy
where the layout allows (a view into ``msg.data``, read-only); writing copies once.

Supported encodings: rgb8, bgr8, rgba8, bgra8, mono8, mono16, 32FC1 (and 8UC1/8UC3/16UC1/
32FC1 aliases of OpenCV-style names).
"""

import numpy as np


class ImageFormatError(ValueError):
    """The message cannot be read as an image: bad encoding, size, step or buffer."""


# encoding -> (numpy dtype char with no byte order, channels)
ENCODINGS = {
    'rgb8': ('u1', 3),
    'bgr8': ('u1', 3),
    'rgba8': ('u1', 4),
    'bgra8': ('u1', 4),
    'mono8': ('u1', 1),
    '8UC1': ('u1', 1),
    '8UC3': ('u1', 3),
    'mono16': ('u2', 1),
    '16UC1': ('u2', 1),
    '32FC1': ('f4', 1),
}

COLOUR_ENCODINGS = ('rgb8', 'bgr8', 'rgba8', 'bgra8', '8UC3')


def encoding_layout(encoding):
    """Return ``(dtype, channels)`` of an encoding; raise ImageFormatError if unknown."""
    try:
        kind, channels = ENCODINGS[encoding]
    except KeyError:
        raise ImageFormatError(
            f'unsupported image encoding {encoding!r}; supported: {", ".join(ENCODINGS)}'
        ) from None
    return np.dtype(kind), channels


def image_to_array(msg):
    """Return the pixels of an Image message as an (H, W) or (H, W, C) ndarray.

    Parameters
    ----------
    msg : sensor_msgs.msg.Image or any object with its fields
        ``step`` may exceed ``width * channels * itemsize`` (row padding); ``is_bigendian``
        is honoured for multi-byte encodings.

    Returns
    -------
    ndarray
        A read-only view into ``msg.data`` when the buffer allows it (native byte order),
        else a converted copy.  Channel order is that of the encoding (rgb8 stays RGB).

    Raises
    ------
    ImageFormatError
        Unknown encoding, zero width or height, ``step`` smaller than a row, or a buffer
        shorter than ``step * height``.
    """
    dtype, channels = encoding_layout(msg.encoding)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if height <= 0 or width <= 0:
        raise ImageFormatError(f'zero-size image ({width}x{height})')
    row_bytes = width * channels * dtype.itemsize
    if step < row_bytes:
        raise ImageFormatError(
            f'step {step} is smaller than a row ({width} px x {channels} ch x '
            f'{dtype.itemsize} B = {row_bytes} B)')
    buffer = memoryview(msg.data).cast('B') if not isinstance(msg.data, (bytes, bytearray)) \
        else memoryview(msg.data)
    needed = step * (height - 1) + row_bytes
    if buffer.nbytes < needed:
        raise ImageFormatError(
            f'buffer of {buffer.nbytes} B is too short for {width}x{height} {msg.encoding} '
            f'with step {step} (needs {needed} B)')
    typed = dtype.newbyteorder('>' if msg.is_bigendian else '<') if dtype.itemsize > 1 \
        else dtype
    shape = (height, width, channels) if channels > 1 else (height, width)
    strides = (step, channels * dtype.itemsize, dtype.itemsize)[:len(shape)]
    array = np.ndarray(shape, dtype=typed, buffer=buffer, strides=strides)
    array.flags.writeable = False
    if not typed.isnative:
        array = array.astype(dtype)  # a copy in native byte order
    return array


def array_to_image(array, encoding, msg=None, header=None):
    """Fill an Image message from an ndarray (copied once), little-endian, no padding.

    Parameters
    ----------
    array : ndarray
        (H, W) or (H, W, C) matching ``encoding`` in channels and dtype.
    encoding : str
        One of ``ENCODINGS``.
    msg : sensor_msgs.msg.Image, optional
        The message to fill; a new one is created when omitted (needs rclpy's messages).
    header : std_msgs.msg.Header, optional
        Copied into the message.

    Raises
    ------
    ImageFormatError
        When the array's shape or dtype does not fit the encoding, or it is empty.
    """
    dtype, channels = encoding_layout(encoding)
    array = np.asarray(array)
    if array.size == 0:
        raise ImageFormatError('empty array')
    if array.ndim == 3 and array.shape[2] == 1 and channels == 1:
        array = array[:, :, 0]
    expected_ndim = 2 if channels == 1 else 3
    if array.ndim != expected_ndim or (channels > 1 and array.shape[2] != channels):
        raise ImageFormatError(
            f'array of shape {array.shape} does not fit encoding {encoding!r} '
            f'({channels} channel(s))')
    if array.dtype.kind != dtype.kind or array.dtype.itemsize != dtype.itemsize:
        raise ImageFormatError(
            f'array dtype {array.dtype} does not fit encoding {encoding!r} (needs {dtype})')
    if msg is None:
        from sensor_msgs.msg import Image
        msg = Image()
    if header is not None:
        msg.header = header
    little = np.ascontiguousarray(array, dtype=dtype.newbyteorder('<'))
    msg.height, msg.width = int(little.shape[0]), int(little.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(msg.width * channels * dtype.itemsize)
    msg.data = little.tobytes()
    return msg


def to_rgb(array, encoding):
    """Return an (H, W, 3) uint8 RGB view or copy of a colour image, or None for grey.

    Alpha is dropped; BGR orders are reversed (a view, no copy).
    """
    if encoding in ('rgb8',):
        return array
    if encoding in ('bgr8', '8UC3'):
        return array[:, :, ::-1]
    if encoding == 'rgba8':
        return array[:, :, :3]
    if encoding == 'bgra8':
        return array[:, :, 2::-1]
    return None
