"""
``sensor_msgs/CompressedImage`` <-> numpy: image_transport's ``compressed`` and
``compressedDepth`` formats, decoded with OpenCV.

The ``format`` field says what the bytes hold (image_transport_plugins' conventions):

- colour, ``compressed`` transport: ``'<encoding>; <jpeg|png> compressed <bgr8|rgb8|...>'``, e.g.
  ``'rgb8; jpeg compressed bgr8'``: the original encoding, the codec and the channel order the
  encoder was given (``bgr``: the file holds true colours; ``rgb``: the channels were handed to
  OpenCV as they were, so the decoded "BGR" buffer is RGB). Older publishers write just ``'jpeg'``
  or ``'png'`` (BGR). ``mono8`` and ``mono16`` images decode to grey.
- depth, ``compressedDepth`` transport: ``'16UC1; compressedDepth png'`` (or ``'...;
  compressedDepth'``; no ``';'`` at all is png too): a 12-byte ``ConfigHeader`` (``int32`` format,
  ``float32 depthParam[2]``, little endian) then a PNG. ``16UC1`` / ``mono16``: the PNG holds the
  millimetres. ``32FC1``: it holds quantised inverse depth, ``depth = depthQuantA / (value -
  depthQuantB)`` for ``value != 0`` (0 = invalid), the two parameters being ``depthParam``.
  The ``rvl`` codec is not supported.
- depth, ``compressed`` transport: ``'16UC1; png compressed '`` or a bare ``'png'``: a 16-bit
  single-channel PNG of millimetres.

The codec is read from the bytes (PNG and JPEG signatures), the size from the PNG ``IHDR`` /
JPEG ``SOF`` header and checked against ``MAX_IMAGE_SIDE_PX`` before anything is decoded
(:mod:`revealnet_core.io.image_codecs`), so a decompression bomb costs nothing.

Errors are ValueErrors mapped to the scan session's drop causes by
:func:`msg_adapters.image.decode_drop_cause`: :class:`CompressedImageSizeError` (an
``ImageSizeError``: a size above the limit) is ``size_mismatch``, every other
:class:`CompressedImageError` (undecodable data, a PNG of the wrong bit depth, a short
compressedDepth header, an unsupported format) is ``bad_encoding``.

Readers are duck-typed (rclpy and rosbags messages; ``data`` as bytes, ``array.array`` or uint8
numpy); builders take a ``types`` family like the other adapters.
"""

from dataclasses import dataclass
import struct

import numpy as np

from msg_adapters.image import depth_m_from_image, ImageSizeError, rgb_from_image
from msg_adapters.types import make_header, rclpy_types
from revealnet_core.io.image_codecs import (
    decode_image,
    encoded_image_info,
    EncodedImageInfo,
    ImageCodecError,
    ImageTooLargeError,
    PNG_SIGNATURE,
)

COMPRESSED_IMAGE = 'sensor_msgs/msg/CompressedImage'
CONFIG_HEADER = struct.Struct('<iff')  # compressed_depth_image_transport::ConfigHeader
INV_DEPTH = 0  # its compressionFormat of every image the publisher writes
DEPTH_INTEGER_ENCODINGS = ('16UC1', 'mono16')
DEPTH_FLOAT_ENCODINGS = ('32FC1',)


class CompressedImageError(ValueError):
    """A CompressedImage that cannot be decoded (``bad_encoding``)."""


class CompressedImageSizeError(ImageSizeError, CompressedImageError):
    """A CompressedImage whose header claims a size above the limit (``size_mismatch``)."""


@dataclass(frozen=True)
class CompressedFormat:
    """A parsed ``CompressedImage.format``."""

    encoding: str  # the original image's encoding ('' when the format does not say)
    transport: str  # 'compressed' or 'compressedDepth'
    codec: str  # 'jpeg', 'png', 'rvl' or '' (unknown: the bytes decide)
    target: str  # the encoding handed to the encoder ('bgr8', 'rgb8', ...; '' when unsaid)


def parse_format(text: str) -> CompressedFormat:
    """
    Parse a ``CompressedImage.format`` string (see the module docstring).

    ``'rgb8; jpeg compressed bgr8'`` -> encoding rgb8, transport compressed, codec jpeg, target
    bgr8; ``'32FC1; compressedDepth png'`` -> encoding 32FC1, transport compressedDepth, codec png;
    ``'jpeg'`` -> codec jpeg, nothing else said.
    """
    text = str(text).strip()
    head, sep, rest = text.partition(';')
    if not sep:  # an old publisher: only the codec (or nothing)
        codec = head.strip().lower()
        if codec == 'compresseddepth':
            return CompressedFormat('', 'compressedDepth', 'png', '')
        if head.strip() in DEPTH_INTEGER_ENCODINGS + DEPTH_FLOAT_ENCODINGS:
            # the first compressedDepth publishers wrote the encoding alone
            return CompressedFormat(head.strip(), 'compressedDepth', 'png', '')
        codec = {'jpg': 'jpeg'}.get(codec, codec)
        return CompressedFormat('', 'compressed', codec if codec in ('jpeg', 'png') else '', '')
    encoding = head.strip()
    words = rest.split()
    if 'compressedDepth' in words:
        after = words[words.index('compressedDepth') + 1 :]
        codec = after[0].lower() if after else 'png'
        return CompressedFormat(encoding, 'compressedDepth', codec, '')
    codec = words[0].lower() if words else ''
    target = ''
    if 'compressed' in words:
        after = words[words.index('compressed') + 1 :]
        target = after[0] if after else ''
    return CompressedFormat(encoding, 'compressed', 'jpeg' if codec == 'jpg' else codec, target)


def _data(msg) -> memoryview | bytes:
    data = msg.data
    if isinstance(data, (bytes, bytearray, memoryview)):
        return data
    if isinstance(data, np.ndarray):
        return memoryview(np.ascontiguousarray(data).view(np.uint8).reshape(-1))
    try:
        return memoryview(data).cast('B')  # array.array('B')
    except TypeError:
        return bytes(np.asarray(data, np.uint8))


def _decode(data, flags: int, info: EncodedImageInfo | None = None) -> np.ndarray:
    try:
        return decode_image(data, flags, info=info)
    except ImageTooLargeError as err:
        raise CompressedImageSizeError(str(err)) from None
    except ImageCodecError as err:
        raise CompressedImageError(str(err)) from None


def _info(data) -> EncodedImageInfo:
    try:
        return encoded_image_info(data)
    except ImageCodecError as err:
        raise CompressedImageError(str(err)) from None


def is_compressed(msg) -> bool:
    """Whether ``msg`` is a CompressedImage (``format`` and ``data``, no ``encoding``)."""
    return hasattr(msg, 'format') and not hasattr(msg, 'encoding')


def rgb_from_compressed(msg) -> np.ndarray:
    """
    ``(H, W, 3)`` uint8 RGB of a colour CompressedImage (JPEG or PNG; grey images repeated,
    alpha dropped, 16-bit colour scaled to 8 bits). Raises :class:`CompressedImageError`.
    """
    import cv2

    fmt = parse_format(msg.format)
    if fmt.transport == 'compressedDepth':
        raise CompressedImageError(f'format {msg.format!r} is a compressedDepth (depth) image')
    if fmt.encoding[:1].isdigit():  # 16UC1, 32FC1, ...: a depth or data image
        raise CompressedImageError(f'format {msg.format!r} is not a colour image')
    data = _data(msg)
    info = _info(data)
    if fmt.target.lower().startswith('rgb'):  # handed to OpenCV as RGB: the "BGR" buffer is RGB
        return _decode(data, cv2.IMREAD_COLOR, info)
    if hasattr(cv2, 'IMREAD_COLOR_RGB'):  # OpenCV >= 4.10 decodes straight to RGB
        return _decode(data, cv2.IMREAD_COLOR_RGB, info)
    return np.ascontiguousarray(_decode(data, cv2.IMREAD_COLOR, info)[..., ::-1])


def compressed_depth_header(msg) -> tuple[int, float, float]:
    """``(format, depthQuantA, depthQuantB)`` of a compressedDepth message's 12-byte header."""
    data = _data(msg)
    if len(data) <= CONFIG_HEADER.size:
        raise CompressedImageError(
            f'compressedDepth data of {len(data)} bytes: shorter than its '
            f'{CONFIG_HEADER.size}-byte header plus an image'
        )
    return CONFIG_HEADER.unpack_from(data, 0)


def _png_of_depth(data, what: str) -> tuple[np.ndarray, EncodedImageInfo]:
    """The uint16 pixels of a single-channel 16-bit PNG; anything else is refused undecoded."""
    import cv2

    info = _info(data)
    if info.codec != 'png' or info.bit_depth != 16 or info.channels != 1:
        raise CompressedImageError(
            f'{what}: a single-channel 16-bit PNG is expected, got a {info.bit_depth}-bit '
            f'{info.channels}-channel {info.codec.upper()}'
        )
    return _decode(data, cv2.IMREAD_UNCHANGED, info), info


def depth_m_from_compressed(msg) -> np.ndarray:
    """
    ``(H, W)`` float32 metres (0 = invalid) of a depth CompressedImage: compressedDepth (16UC1 /
    mono16 millimetres or 32FC1 inverse depth) or a 16-bit PNG of millimetres (the ``compressed``
    transport). Raises :class:`CompressedImageError`.
    """
    fmt = parse_format(msg.format)
    what = f'format {msg.format!r}'
    data = _data(msg)
    if fmt.transport != 'compressedDepth' and bytes(data[12:20]) == PNG_SIGNATURE:
        fmt = CompressedFormat(fmt.encoding, 'compressedDepth', 'png', '')  # said otherwise
    if fmt.transport == 'compressedDepth':
        if fmt.codec != 'png':
            raise CompressedImageError(
                f'{what}: compressedDepth {fmt.codec} is not supported (only png)'
            )
        encoding = fmt.encoding or '16UC1'
        if encoding not in DEPTH_INTEGER_ENCODINGS + DEPTH_FLOAT_ENCODINGS:
            raise CompressedImageError(
                f'{what}: compressedDepth of {encoding}; supported: 16UC1, mono16, 32FC1'
            )
        _, quant_a, quant_b = compressed_depth_header(msg)
        pixels, _ = _png_of_depth(data[CONFIG_HEADER.size :], what)
        if encoding in DEPTH_INTEGER_ENCODINGS:
            return pixels.astype(np.float32) / np.float32(1000.0)
        if not (np.isfinite(quant_a) and np.isfinite(quant_b)):
            raise CompressedImageError(
                f'{what}: depth parameters must be finite, got {quant_a}, {quant_b}'
            )
        value = pixels.astype(np.float32)
        with np.errstate(divide='ignore', invalid='ignore', over='ignore'):
            depth_m = np.float32(quant_a) / (value - np.float32(quant_b))
        depth_m[(pixels == 0) | ~np.isfinite(depth_m) | (depth_m < 0)] = 0.0
        return depth_m.astype(np.float32, copy=False)
    if fmt.codec not in ('png', '') or fmt.encoding not in ('',) + DEPTH_INTEGER_ENCODINGS:
        raise CompressedImageError(
            f'{what}: a depth image must be compressedDepth or a 16-bit PNG (16UC1 / mono16)'
        )
    pixels, _ = _png_of_depth(data, what)
    return pixels.astype(np.float32) / np.float32(1000.0)


def rgb_from_message(msg) -> np.ndarray:
    """RGB of an Image (:func:`~msg_adapters.image.rgb_from_image`) or a CompressedImage."""
    return rgb_from_compressed(msg) if is_compressed(msg) else rgb_from_image(msg)


def depth_m_from_message(msg) -> np.ndarray:
    """Metres of an Image (:func:`~msg_adapters.image.depth_m_from_image`) or a CompressedImage."""
    return depth_m_from_compressed(msg) if is_compressed(msg) else depth_m_from_image(msg)


def _encode(ext: str, image: np.ndarray, params: list) -> bytes:
    import cv2

    ok, buffer = cv2.imencode(ext, image, params)
    if not ok:
        raise ValueError(f'OpenCV could not encode a {image.shape} {image.dtype} image as {ext}')
    return buffer.tobytes()


def _message(data: bytes, format_text: str, frame_id: str, stamp_ns: int, types):
    types = rclpy_types() if types is None else types
    return types.new(
        COMPRESSED_IMAGE,
        header=make_header(types, frame_id, stamp_ns),
        format=format_text,
        data=np.frombuffer(data, np.uint8),
    )


def compressed_from_rgb(
    rgb: np.ndarray,
    codec: str = 'jpeg',
    frame_id: str = '',
    stamp_ns: int = 0,
    jpeg_quality: int = 95,
    png_level: int = 3,
    types=None,
):
    """
    A CompressedImage of ``(H, W, 3)`` uint8 RGB as image_transport's ``compressed`` publisher
    writes it: format ``'rgb8; jpeg compressed bgr8'`` (or ``png``).
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f'rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}')
    import cv2

    if codec == 'jpeg':
        data = _encode('.jpg', rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    elif codec == 'png':
        data = _encode('.png', rgb[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, int(png_level)])
    else:
        raise ValueError(f"codec must be 'jpeg' or 'png', got {codec!r}")
    return _message(data, f'rgb8; {codec} compressed bgr8', frame_id, stamp_ns, types)


def compressed_depth_from_depth_m(
    depth_m: np.ndarray,
    encoding: str = '16UC1',
    frame_id: str = '',
    stamp_ns: int = 0,
    png_level: int = 3,
    depth_max_m: float = 10.0,
    depth_quantization: float = 100.0,
    types=None,
):
    """
    A compressedDepth CompressedImage of ``(H, W)`` metres, as compressed_depth_image_transport
    writes it: ``16UC1`` (millimetres, depths above ``depth_max_m`` -> 0) or ``32FC1`` (inverse
    depth quantised with ``depthQuantA = q (q + 1)``, ``depthQuantB = 1 - depthQuantA /
    depth_max_m`` for ``q = depth_quantization``); invalid depths are 0.
    """
    import cv2

    depth_m = np.asarray(depth_m, np.float32)
    if depth_m.ndim != 2:
        raise ValueError(f'depth_m must have shape (H, W), got {depth_m.shape}')
    valid = np.isfinite(depth_m) & (depth_m > 0) & (depth_m < depth_max_m)
    if encoding in DEPTH_INTEGER_ENCODINGS:
        quant_a = quant_b = 0.0
        mm = np.where(valid, np.round(depth_m * 1000.0), 0.0)
        if mm.max(initial=0.0) > np.iinfo(np.uint16).max:
            raise ValueError(f'depth {float(depth_m[valid].max())} m does not fit 16UC1 mm')
        pixels = mm.astype(np.uint16)
    elif encoding in DEPTH_FLOAT_ENCODINGS:
        quant_a = np.float32(depth_quantization * (depth_quantization + 1.0))
        quant_b = np.float32(1.0 - quant_a / np.float32(depth_max_m))
        with np.errstate(divide='ignore', invalid='ignore'):
            value = quant_a / np.where(valid, depth_m, np.float32(1.0)) + quant_b
        pixels = np.where(valid, np.clip(value, 0, 65535), 0).astype(np.uint16)  # C++ truncates
    else:
        raise ValueError(f'encoding must be 16UC1, mono16 or 32FC1, got {encoding!r}')
    png = _encode('.png', pixels, [cv2.IMWRITE_PNG_COMPRESSION, int(png_level)])
    data = CONFIG_HEADER.pack(INV_DEPTH, float(quant_a), float(quant_b)) + png
    return _message(data, f'{encoding}; compressedDepth png', frame_id, stamp_ns, types)


def compressed_png_from_depth_m(
    depth_m: np.ndarray, frame_id: str = '', stamp_ns: int = 0, png_level: int = 3, types=None
):
    """A 16UC1 millimetre depth as the ``compressed`` transport writes it (``'16UC1; png
    compressed '``: a bare 16-bit PNG)."""
    import cv2

    depth_m = np.asarray(depth_m, np.float32)
    valid = np.isfinite(depth_m) & (depth_m > 0)
    mm = np.where(valid, np.round(depth_m * 1000.0), 0.0)
    if mm.max(initial=0.0) > np.iinfo(np.uint16).max:
        raise ValueError(f'depth {float(depth_m[valid].max())} m does not fit 16UC1 mm')
    png = _encode('.png', mm.astype(np.uint16), [cv2.IMWRITE_PNG_COMPRESSION, int(png_level)])
    return _message(png, '16UC1; png compressed ', frame_id, stamp_ns, types)
