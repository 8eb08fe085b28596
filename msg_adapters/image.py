"""
``sensor_msgs/Image`` <-> numpy.

Supported encodings: rgb8, bgr8, rgba8, bgra8, mono8 (colour) and 16UC1 / mono16 (depth in
millimetres, 0 = invalid), 32FC1 (depth in metres, NaN / inf / <= 0 = invalid). Rows may be
padded (``step`` > ``width * pixel_bytes``) and multi-byte data may be big-endian. Readers take
rclpy messages or rosbags messages (``data`` as bytes, ``array.array`` or numpy uint8).
"""

import numpy as np

from msg_adapters.types import make_header, rclpy_types
from revealnet_core.geometry.camera_model import MAX_IMAGE_SIDE_PX

# encoding -> (numpy dtype, channels)
ENCODINGS = {
    'rgb8': (np.uint8, 3),
    'bgr8': (np.uint8, 3),
    'rgba8': (np.uint8, 4),
    'bgra8': (np.uint8, 4),
    'mono8': (np.uint8, 1),
    '16UC1': (np.uint16, 1),
    'mono16': (np.uint16, 1),
    '32FC1': (np.float32, 1),
}
COLOR_ENCODINGS = ('rgb8', 'bgr8', 'rgba8', 'bgra8', 'mono8')
DEPTH_ENCODINGS = ('16UC1', 'mono16', '32FC1')


class ImageSizeError(ValueError):
    """An Image whose size fields (height, width, step) do not fit its buffer or the limits."""


def decode_drop_cause(err: ValueError) -> str:
    """The scan session's drop cause of an Image that could not be decoded."""
    return 'size_mismatch' if isinstance(err, ImageSizeError) else 'bad_encoding'


def _check_encoding(encoding: str, allowed) -> None:
    if encoding not in allowed:
        raise ValueError(
            f'unsupported image encoding {encoding!r}; supported: {", ".join(allowed)}'
        )


def array_from_image(msg) -> np.ndarray:
    """
    The pixels of an Image as stored: ``(H, W)`` or ``(H, W, C)`` in the encoding's dtype.

    Honours row padding (``step``) and ``is_bigendian``; the result is native-endian and does
    not alias the message buffer. Raises ValueError for an unsupported encoding and
    :class:`ImageSizeError` (a ValueError) for sizes that do not fit the buffer or
    ``MAX_IMAGE_SIDE_PX``.
    """
    encoding = str(msg.encoding)
    _check_encoding(encoding, tuple(ENCODINGS))
    dtype, channels = ENCODINGS[encoding]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if not (0 < width <= MAX_IMAGE_SIDE_PX and 0 < height <= MAX_IMAGE_SIDE_PX):
        raise ImageSizeError(
            f'{encoding} image of {width} x {height}: each side must be 1 to '
            f'{MAX_IMAGE_SIDE_PX} px'
        )
    itemsize = np.dtype(dtype).itemsize
    row_bytes = width * channels * itemsize
    if step < row_bytes:
        raise ImageSizeError(
            f'{encoding} image step {step} is smaller than width * pixel bytes = {row_bytes}'
        )
    buffer = (
        np.frombuffer(msg.data, np.uint8)
        if not isinstance(msg.data, np.ndarray)
        else (msg.data.view(np.uint8).reshape(-1))
    )
    if buffer.size < step * height:
        raise ImageSizeError(
            f'{encoding} image of {height} x {width} with step {step} needs {step * height} '
            f'bytes, got {buffer.size}'
        )
    rows = buffer[: step * height].reshape(height, step)[:, :row_bytes]
    big = bool(msg.is_bigendian)
    full_dtype = (
        np.dtype(dtype).newbyteorder('>' if big else '<') if itemsize > 1 else (np.dtype(dtype))
    )
    pixels = np.ascontiguousarray(rows).view(full_dtype).reshape(height, width, channels)
    pixels = pixels.astype(np.dtype(dtype), copy=True)  # native order, own buffer
    return pixels[..., 0] if channels == 1 else pixels


def rgb_from_image(msg) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB from an rgb8, bgr8, rgba8, bgra8 or mono8 Image (alpha dropped)."""
    encoding = str(msg.encoding)
    _check_encoding(encoding, COLOR_ENCODINGS)
    pixels = array_from_image(msg)
    if encoding == 'mono8':
        return np.repeat(pixels[..., None], 3, axis=2)
    if encoding.startswith('bgr'):
        pixels = pixels[..., 2::-1]
    return np.ascontiguousarray(pixels[..., :3])


def depth_m_from_image(msg) -> np.ndarray:
    """
    ``(H, W)`` float32 depth in metres from a 16UC1 / mono16 (millimetres) or 32FC1 (metres) Image.

    Invalid pixels (0 mm, NaN, inf, negative) become 0.
    """
    encoding = str(msg.encoding)
    _check_encoding(encoding, DEPTH_ENCODINGS)
    pixels = array_from_image(msg)
    if encoding == '32FC1':
        depth_m = pixels.astype(np.float32, copy=False)
        depth_m[~np.isfinite(depth_m) | (depth_m < 0)] = 0.0
        return depth_m
    return pixels.astype(np.float32) / np.float32(1000.0)


def image_from_array(
    array: np.ndarray,
    encoding: str,
    frame_id: str = '',
    stamp_ns: int = 0,
    step: int | None = None,
    is_bigendian: bool = False,
    types=None,
):
    """
    An Image holding ``array`` as is (no unit or channel conversion).

    Args:
        array: ``(H, W)`` or ``(H, W, C)`` matching the encoding's channels; cast to its dtype.
        encoding: one of :data:`ENCODINGS`.
        step: row length in bytes, at least ``W * pixel_bytes`` (rows are zero padded);
            ``None`` = packed.
        is_bigendian: write multi-byte pixels big-endian.
        types: message family (:func:`msg_adapters.types.rclpy_types` by default).
    """
    _check_encoding(encoding, tuple(ENCODINGS))
    dtype, channels = ENCODINGS[encoding]
    array = np.asarray(array)
    expected = 2 if channels == 1 else 3
    if array.ndim != expected or (channels > 1 and array.shape[2] != channels):
        want = '(H, W)' if channels == 1 else f'(H, W, {channels})'
        raise ValueError(f'{encoding} image must have shape {want}, got {array.shape}')
    height, width = array.shape[:2]
    itemsize = np.dtype(dtype).itemsize
    row_bytes = width * channels * itemsize
    step = row_bytes if step is None else int(step)
    if step < row_bytes:
        raise ValueError(f'step {step} is smaller than width * pixel bytes = {row_bytes}')
    order = '>' if is_bigendian else '<'
    raw = array.astype(np.dtype(dtype).newbyteorder(order) if itemsize > 1 else dtype)
    rows = np.zeros((height, step), np.uint8)
    rows[:, :row_bytes] = raw.reshape(height, row_bytes // itemsize).view(np.uint8)
    types = rclpy_types() if types is None else types
    return types.new(
        'sensor_msgs/msg/Image',
        header=make_header(types, frame_id, stamp_ns),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=int(bool(is_bigendian)),
        step=step,
        data=rows.reshape(-1),
    )


def image_from_depth_m(
    depth_m: np.ndarray, encoding: str = '16UC1', frame_id: str = '', stamp_ns: int = 0, types=None
):
    """
    A depth Image from ``(H, W)`` metres: 16UC1 rounds to millimetres (invalid / <= 0 -> 0),
    32FC1 keeps metres (invalid -> NaN).
    """
    _check_encoding(encoding, ('16UC1', '32FC1'))
    depth_m = np.asarray(depth_m, np.float32)
    if depth_m.ndim != 2:
        raise ValueError(f'depth_m must have shape (H, W), got {depth_m.shape}')
    valid = np.isfinite(depth_m) & (depth_m > 0)
    if encoding == '16UC1':
        mm = np.where(valid, np.round(depth_m * 1000.0), 0.0)
        if mm.max(initial=0.0) > np.iinfo(np.uint16).max:
            raise ValueError(f'depth {float(depth_m[valid].max())} m does not fit 16UC1 mm')
        pixels = mm.astype(np.uint16)
    else:
        pixels = np.where(valid, depth_m, np.float32(np.nan))
    return image_from_array(pixels, encoding, frame_id, stamp_ns, types=types)
