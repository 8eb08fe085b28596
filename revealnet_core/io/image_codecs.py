"""
PNG and JPEG bytes -> numpy, with the image size checked before anything is decoded.

``cv2.imdecode`` allocates the full image that a file's header claims: a few kilobytes of PNG can
claim 16384 x 16384 pixels (a decompression bomb). :func:`encoded_image_info` reads the size from
the header itself (the PNG ``IHDR`` chunk, the JPEG ``SOF`` segment; a few bytes, no decoding),
and :func:`decode_image` refuses sizes above the limit before calling OpenCV. Only PNG and JPEG are
accepted (``imdecode`` would also take BMP, TIFF, WebP, ...). Errors are :class:`ImageCodecError`
(a ValueError), sizes above the limit :class:`ImageTooLargeError` (one of them).

Used by ``msg_adapters.compressed`` (``sensor_msgs/CompressedImage``) and the ScanNet ``.sens``
reader (its JPEG / PNG colour frames).
"""

from dataclasses import dataclass
import struct

import numpy as np

from revealnet_core.geometry.camera_model import MAX_IMAGE_SIDE_PX

PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'
JPEG_SOI = b'\xff\xd8'
# PNG colour type -> channels as stored (palette images hold one index per pixel)
PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}
# JPEG start-of-frame markers (baseline, extended, progressive, lossless; Huffman or arithmetic)
JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
JPEG_STANDALONE = frozenset(range(0xD0, 0xD8)) | {0x01}  # RSTn and TEM carry no length


class ImageCodecError(ValueError):
    """Bytes that are not a decodable PNG / JPEG image (or not the kind expected)."""


class ImageTooLargeError(ImageCodecError):
    """An encoded image whose header claims a size above the limit (nothing was decoded)."""


@dataclass(frozen=True)
class EncodedImageInfo:
    """What an encoded image's header says."""

    codec: str  # 'png' or 'jpeg'
    width: int
    height: int
    bit_depth: int  # bits per sample: PNG 1, 2, 4, 8, 16; JPEG 8 or 12 (lossless up to 16)
    channels: int  # samples per pixel as stored (PNG palette: 1)


def _as_bytes(data) -> bytes | memoryview:
    if isinstance(data, (bytes, bytearray, memoryview)):
        return data
    if isinstance(data, np.ndarray):
        return memoryview(np.ascontiguousarray(data).view(np.uint8).reshape(-1))
    try:
        return memoryview(data).cast('B')  # array.array('B') and other buffers
    except TypeError:
        return bytes(np.asarray(data, np.uint8))


def _png_info(data) -> EncodedImageInfo:
    # signature (8), IHDR length (4) + type (4), width, height (4 + 4, big endian), bit depth,
    # colour type, compression, filter, interlace (1 each)
    if len(data) < 8 + 8 + 13:
        raise ImageCodecError(f'PNG of {len(data)} bytes is too short for its IHDR header')
    length, kind = struct.unpack_from('>I4s', data, 8)
    if kind != b'IHDR' or length != 13:
        raise ImageCodecError('PNG does not start with an IHDR chunk of 13 bytes')
    width, height, bit_depth, color_type = struct.unpack_from('>IIBB', data, 16)
    if color_type not in PNG_CHANNELS or bit_depth not in (1, 2, 4, 8, 16):
        raise ImageCodecError(f'PNG with colour type {color_type} and bit depth {bit_depth}')
    return EncodedImageInfo('png', width, height, bit_depth, PNG_CHANNELS[color_type])


def _jpeg_info(data) -> EncodedImageInfo:
    """Walk the marker segments up to the first start-of-frame (SOF) segment."""
    pos, n = 2, len(data)
    while pos + 4 <= n:
        if data[pos] != 0xFF:
            raise ImageCodecError(f'JPEG: no marker at byte {pos} before the frame header')
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in JPEG_STANDALONE:
            pos += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image / start of scan before any frame header
            raise ImageCodecError('JPEG has no frame header (SOF) before its scan data')
        (length,) = struct.unpack_from('>H', data, pos + 2)
        if length < 2:
            raise ImageCodecError(f'JPEG segment 0x{marker:02X} at byte {pos} has length {length}')
        if marker in JPEG_SOF:
            if length < 8 or pos + 2 + 8 > n:
                raise ImageCodecError('JPEG frame header (SOF) is truncated')
            precision, height, width, components = struct.unpack_from('>BHHB', data, pos + 4)
            if height == 0:  # the height would come later (DNL); no decoder here supports it
                raise ImageCodecError('JPEG frame header gives height 0 (DNL) ')
            return EncodedImageInfo('jpeg', width, height, precision, components)
        pos += 2 + length
    raise ImageCodecError(f'JPEG of {n} bytes ends before its frame header (SOF)')


def encoded_image_info(data) -> EncodedImageInfo:
    """
    Codec and size of PNG / JPEG bytes, from the header alone (cheap: nothing is decoded).

    Raises :class:`ImageCodecError` for other or damaged data.
    """
    data = _as_bytes(data)
    head = bytes(data[:8])
    if head == PNG_SIGNATURE or (head and PNG_SIGNATURE.startswith(head)):
        return _png_info(data)
    if head[:2] == JPEG_SOI:
        return _jpeg_info(data)
    if not len(data):
        raise ImageCodecError('empty image data')
    raise ImageCodecError(f'neither PNG nor JPEG data (starts with {head[:4].hex()})')


def check_size(info: EncodedImageInfo, max_side_px: int = MAX_IMAGE_SIDE_PX) -> None:
    """Raise :class:`ImageTooLargeError` unless each side is 1 to ``max_side_px`` pixels."""
    if not (0 < info.width <= max_side_px and 0 < info.height <= max_side_px):
        raise ImageTooLargeError(
            f'{info.codec.upper()} header claims {info.width} x {info.height} px: each side '
            f'must be 1 to {max_side_px} px (not decoded)'
        )


def decode_image(
    data, flags: int, max_side_px: int = MAX_IMAGE_SIDE_PX, info: EncodedImageInfo | None = None
) -> np.ndarray:
    """
    ``cv2.imdecode(data, flags)`` of PNG / JPEG bytes whose header size is within the limit.

    Args:
        data: the encoded bytes (bytes, a buffer or a uint8 array).
        flags: ``cv2.IMREAD_*`` flags.
        info: the header already read with :func:`encoded_image_info` (read here when None).

    Returns the decoded array (OpenCV's channel order). Raises :class:`ImageTooLargeError` for a
    size above ``max_side_px`` and :class:`ImageCodecError` when the data does not decode to the
    size its header gives.
    """
    import cv2

    data = _as_bytes(data)
    info = encoded_image_info(data) if info is None else info
    check_size(info, max_side_px)
    buffer = np.frombuffer(data, np.uint8)
    try:
        image = cv2.imdecode(buffer, flags)
    except cv2.error as err:
        raise ImageCodecError(f'{info.codec.upper()} does not decode: {err}') from err
    if image is None or image.size == 0:
        raise ImageCodecError(
            f'{info.codec.upper()} of {info.width} x {info.height} px ({len(buffer)} bytes) does '
            'not decode (damaged or truncated data)'
        )
    if image.shape[:2] != (info.height, info.width):
        raise ImageCodecError(
            f'{info.codec.upper()} decoded to {image.shape[1]} x {image.shape[0]} px, its header '
            f'says {info.width} x {info.height}'
        )
    return image
