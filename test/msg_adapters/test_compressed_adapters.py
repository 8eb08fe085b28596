"""CompressedImage -> numpy: JPEG / PNG colour, compressedDepth (16UC1, 32FC1), PNG depth."""

import struct
import zlib

import cv2
import numpy as np
import pytest

from msg_adapters.compressed import (
    compressed_depth_from_depth_m,
    compressed_depth_header,
    compressed_from_rgb,
    compressed_png_from_depth_m,
    CompressedFormat,
    CompressedImageError,
    CompressedImageSizeError,
    depth_m_from_compressed,
    depth_m_from_message,
    is_compressed,
    parse_format,
    rgb_from_compressed,
    rgb_from_message,
)
from msg_adapters.image import decode_drop_cause, image_from_array, image_from_depth_m
from msg_adapters.types import rclpy_types, rosbags_types
from revealnet_core.io.image_codecs import encoded_image_info, ImageCodecError

FAMILIES = {'rclpy': rclpy_types, 'rosbags': rosbags_types}
H, W = 48, 64


def _rgb():
    """Four saturated quadrants (red, green, blue, white) on a gradient: order errors show."""
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[: H // 2, : W // 2] = (220, 20, 20)
    rgb[: H // 2, W // 2 :] = (20, 220, 20)
    rgb[H // 2 :, : W // 2] = (20, 20, 220)
    rgb[H // 2 :, W // 2 :] = (230, 230, 230)
    return rgb


def _depth_m():
    ys, xs = np.mgrid[0:H, 0:W]
    depth = (0.5 + 0.04 * xs + 0.01 * ys).astype(np.float32)  # 0.5 to 3.5 m
    depth[:4, :4] = 0.0  # invalid
    return depth


def _msg(data, fmt, types=None):
    types = rosbags_types() if types is None else types
    return types.new(
        'sensor_msgs/msg/CompressedImage', format=fmt, data=np.frombuffer(data, np.uint8)
    )


def _png(pixels, level=1):
    ok, buf = cv2.imencode('.png', pixels, [cv2.IMWRITE_PNG_COMPRESSION, level])
    assert ok
    return buf.tobytes()


@pytest.mark.parametrize(
    'text, parsed',
    [
        ('rgb8; jpeg compressed bgr8', CompressedFormat('rgb8', 'compressed', 'jpeg', 'bgr8')),
        ('bgr8; png compressed rgb8', CompressedFormat('bgr8', 'compressed', 'png', 'rgb8')),
        ('mono8; jpeg compressed ', CompressedFormat('mono8', 'compressed', 'jpeg', '')),
        ('16UC1; png compressed ', CompressedFormat('16UC1', 'compressed', 'png', '')),
        ('jpeg', CompressedFormat('', 'compressed', 'jpeg', '')),
        ('png', CompressedFormat('', 'compressed', 'png', '')),
        ('16UC1; compressedDepth png', CompressedFormat('16UC1', 'compressedDepth', 'png', '')),
        ('32FC1; compressedDepth', CompressedFormat('32FC1', 'compressedDepth', 'png', '')),
        ('32FC1; compressedDepth rvl', CompressedFormat('32FC1', 'compressedDepth', 'rvl', '')),
        ('16UC1', CompressedFormat('16UC1', 'compressedDepth', 'png', '')),  # the first ones
    ],
)
def test_parse_format(text, parsed):
    assert parse_format(text) == parsed


@pytest.mark.parametrize('family', FAMILIES)
def test_jpeg_colour_keeps_the_channel_order(family):
    rgb = _rgb()
    msg = compressed_from_rgb(rgb, 'jpeg', 'cam', 1_500_000_001, types=FAMILIES[family]())
    assert msg.format == 'rgb8; jpeg compressed bgr8' and is_compressed(msg)
    assert msg.header.stamp.sec == 1 and msg.header.frame_id == 'cam'
    out = rgb_from_compressed(msg)
    assert out.shape == (H, W, 3) and out.dtype == np.uint8 and out.flags.c_contiguous
    assert np.abs(out.astype(int) - rgb).mean() < 4  # lossy, same colours
    assert tuple(out[5, 5]) == pytest.approx((220, 20, 20), abs=12)  # red stays red
    np.testing.assert_array_equal(rgb_from_message(msg), out)


def test_png_colour_is_exact_in_either_stored_order():
    rgb = _rgb()
    np.testing.assert_array_equal(rgb_from_compressed(compressed_from_rgb(rgb, 'png')), rgb)
    # an encoder that handed RGB to OpenCV says so: the decoded "BGR" buffer is RGB
    as_is = _png(rgb)
    np.testing.assert_array_equal(
        rgb_from_compressed(_msg(as_is, 'rgb8; png compressed rgb8')), rgb
    )
    # old publishers: 'png' / 'jpeg' alone, the file holds true colours (BGR in OpenCV)
    np.testing.assert_array_equal(rgb_from_compressed(_msg(_png(rgb[..., ::-1]), 'png')), rgb)


def test_mono_and_alpha_colour():
    grey = np.tile(np.arange(W, dtype=np.uint8)[None] * 3, (H, 1))
    out = rgb_from_compressed(_msg(_png(grey), 'mono8; png compressed '))
    np.testing.assert_array_equal(out, np.repeat(grey[..., None], 3, axis=2))
    bgra = np.dstack([_rgb()[..., ::-1], np.full((H, W), 128, np.uint8)])
    out = rgb_from_compressed(_msg(_png(bgra), 'bgra8; png compressed bgra8'))
    np.testing.assert_array_equal(out, _rgb())


@pytest.mark.parametrize('family', FAMILIES)
def test_compressed_depth_16uc1_round_trip(family):
    depth = _depth_m()
    depth[10, 10] = 12.0  # beyond depth_max_m: the publisher writes 0
    msg = compressed_depth_from_depth_m(depth, '16UC1', 'cam', 5, types=FAMILIES[family]())
    assert msg.format == '16UC1; compressedDepth png'
    assert compressed_depth_header(msg) == (0, 0.0, 0.0)
    out = depth_m_from_compressed(msg)
    assert out.dtype == np.float32 and out.shape == (H, W)
    expected = np.round(depth * 1000) / 1000
    expected[10, 10] = 0.0
    np.testing.assert_allclose(out, expected, atol=1e-6)
    np.testing.assert_array_equal(depth_m_from_message(msg), out)


def test_compressed_depth_32fc1_against_a_hand_built_header():
    # compressed_depth_image_transport: int32 format, float32 depthQuantA, depthQuantB (LE), PNG
    quant_a, quant_b = 100.0 * 101.0, 1.0 - 100.0 * 101.0 / 10.0
    values = np.array([[0, 1, 2021], [5050, 10101, 65535]], np.uint16)
    data = struct.pack('<iff', 0, quant_a, quant_b) + _png(values)
    assert len(data) - len(_png(values)) == 12
    out = depth_m_from_compressed(_msg(data, '32FC1; compressedDepth png'))
    expected = np.float32(quant_a) / (values.astype(np.float32) - np.float32(quant_b))
    expected[0, 0] = 0.0  # value 0: invalid (the codec's NaN)
    np.testing.assert_allclose(out, expected, rtol=1e-6)
    assert out[0, 1] == pytest.approx(10.0, rel=1e-6)  # value 1 is depth_max


def test_compressed_depth_32fc1_round_trip_within_the_quantisation():
    depth = _depth_m()
    msg = compressed_depth_from_depth_m(depth, '32FC1')
    quant_a, quant_b = compressed_depth_header(msg)[1:]
    assert quant_a == pytest.approx(10100.0) and quant_b == pytest.approx(1.0 - 1010.0)
    out = depth_m_from_compressed(msg)
    valid = depth > 0
    assert (out[~valid] == 0).all() and (out[valid] > 0).all()
    # one quantisation step of inverse depth: dz = z^2 / A
    np.testing.assert_array_less(np.abs(out - depth)[valid], (depth**2 / quant_a)[valid] * 1.01)


def test_plain_png_depth_and_the_oldest_compressed_depth_format():
    depth = _depth_m()
    expected = np.round(depth * 1000) / 1000
    msg = compressed_png_from_depth_m(depth)
    assert msg.format == '16UC1; png compressed '
    np.testing.assert_allclose(depth_m_from_compressed(msg), expected, atol=1e-6)
    mm = np.round(depth * 1000).astype(np.uint16)
    np.testing.assert_allclose(depth_m_from_compressed(_msg(_png(mm), 'png')), expected, atol=1e-6)
    headed = struct.pack('<iff', 0, 0.0, 0.0) + _png(mm)
    for fmt in ('16UC1', '16UC1; png compressed '):  # the header is recognised from the bytes
        np.testing.assert_allclose(depth_m_from_compressed(_msg(headed, fmt)), expected, atol=1e-6)


def test_raw_images_go_through_the_same_entry_points():
    rgb, depth = _rgb(), _depth_m()
    np.testing.assert_array_equal(rgb_from_message(image_from_array(rgb, 'rgb8')), rgb)
    raw = image_from_depth_m(depth, '16UC1')
    assert not is_compressed(raw)
    np.testing.assert_allclose(depth_m_from_message(raw), np.round(depth * 1000) / 1000, atol=1e-6)


def _cause(fn, msg, match):
    with pytest.raises(CompressedImageError, match=match) as info:
        fn(msg)
    return decode_drop_cause(info.value)


def test_bad_input_is_refused_with_its_cause():
    jpeg = compressed_from_rgb(_rgb()).data.tobytes()
    # a JPEG whose scan header names a component its frame does not have
    start = jpeg.index(b'\xff\xda')
    broken = jpeg[: start + 5] + b'\x7f' + jpeg[start + 6 :]
    assert _cause(
        rgb_from_compressed, _msg(broken, 'rgb8; jpeg compressed bgr8'), 'not decode'
    ) == ('bad_encoding')
    assert _cause(rgb_from_compressed, _msg(jpeg[: len(jpeg) // 2], 'jpeg'), 'not decode') == (
        'bad_encoding'
    )
    assert _cause(rgb_from_compressed, _msg(b'GIF89a' + b'\0' * 40, 'gif'), 'neither PNG') == (
        'bad_encoding'
    )
    assert _cause(rgb_from_compressed, _msg(b'', 'jpeg'), 'empty') == 'bad_encoding'
    depth_png = compressed_png_from_depth_m(_depth_m())
    assert _cause(rgb_from_compressed, depth_png, 'not a colour image') == 'bad_encoding'
    # depth: a PNG of the wrong bit depth, a short compressedDepth header, rvl, a colour JPEG
    eight_bit = _png(np.zeros((H, W), np.uint8))
    header = struct.pack('<iff', 0, 0.0, 0.0)
    for data, fmt in (
        (eight_bit, '16UC1; png compressed '),
        (header + eight_bit, '16UC1; compressedDepth png'),
    ):
        assert _cause(
            depth_m_from_compressed, _msg(data, fmt), '16-bit PNG is expected, got a 8-bit'
        ) == ('bad_encoding')
    assert _cause(
        depth_m_from_compressed,
        _msg(header[:10], '16UC1; compressedDepth png'),
        'shorter than its 12-byte header',
    ) == ('bad_encoding')
    assert _cause(
        depth_m_from_compressed, _msg(header + b'\x89PNG', '16UC1; compressedDepth'), 'too short'
    ) == ('bad_encoding')
    assert _cause(
        depth_m_from_compressed,
        _msg(header + eight_bit, '32FC1; compressedDepth rvl'),
        'rvl is not supported',
    ) == ('bad_encoding')
    assert _cause(
        depth_m_from_compressed,
        _msg(jpeg, 'rgb8; jpeg compressed bgr8'),
        'must be compressedDepth or a 16-bit PNG',
    ) == ('bad_encoding')
    nan_header = struct.pack('<iff', 0, float('nan'), 1.0)
    mm = _png(np.ones((H, W), np.uint16))
    assert _cause(
        depth_m_from_compressed, _msg(nan_header + mm, '32FC1; compressedDepth png'), 'finite'
    ) == ('bad_encoding')


def _png_claiming(width, height, bit_depth=16, color_type=0):
    ihdr = struct.pack('>IIBBBBB', width, height, bit_depth, color_type, 0, 0, 0)
    chunk = struct.pack('>I', 13) + b'IHDR' + ihdr
    chunk += struct.pack('>I', zlib.crc32(b'IHDR' + ihdr))
    idat = zlib.compress(b'\0' * 1000)
    chunk += (
        struct.pack('>I', len(idat))
        + b'IDAT'
        + idat
        + struct.pack('>I', zlib.crc32(b'IDAT' + idat))
    )
    return b'\x89PNG\r\n\x1a\n' + chunk


def _jpeg_claiming(width, height):
    jpeg = compressed_from_rgb(_rgb()).data.tobytes()
    info = encoded_image_info(jpeg)
    assert (info.width, info.height) == (W, H)
    sof = next(jpeg.index(bytes([0xFF, m])) for m in (0xC0, 0xC2) if bytes([0xFF, m]) in jpeg)
    return jpeg[: sof + 5] + struct.pack('>HH', height, width) + jpeg[sof + 9 :]


def test_decompression_bombs_are_refused_before_decoding(monkeypatch):
    def never(*args):
        raise AssertionError('cv2.imdecode was called')

    monkeypatch.setattr(cv2, 'imdecode', never)
    bomb = _png_claiming(20000, 20000)
    assert encoded_image_info(bomb).width == 20000
    header = struct.pack('<iff', 0, 0.0, 0.0)
    for fn, data, fmt in (
        (depth_m_from_compressed, header + bomb, '16UC1; compressedDepth png'),
        (depth_m_from_compressed, bomb, '16UC1; png compressed '),
        (rgb_from_compressed, _png_claiming(16385, 10, 8, 2), 'rgb8; png compressed bgr8'),
        (rgb_from_compressed, _jpeg_claiming(60000, 60000), 'rgb8; jpeg compressed bgr8'),
    ):
        with pytest.raises(
            CompressedImageSizeError, match='each side must be 1 to 16384 px'
        ) as info:
            fn(_msg(data, fmt))
        assert decode_drop_cause(info.value) == 'size_mismatch'


def test_header_parsing_of_real_files():
    rgb = _rgb()
    ok, jpeg = cv2.imencode('.jpg', rgb, [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])
    info = encoded_image_info(jpeg.tobytes())
    assert (info.codec, info.width, info.height, info.bit_depth, info.channels) == (
        'jpeg',
        W,
        H,
        8,
        3,
    )
    # an APP1 (Exif) segment and fill bytes before the frame header are walked over
    data = jpeg.tobytes()
    exif = b'\xff\xe1' + struct.pack('>H', 2 + 300) + b'E' * 300
    padded = data[:2] + exif + b'\xff' + data[2:]
    assert encoded_image_info(padded) == info
    info = encoded_image_info(_png(np.zeros((5, 7), np.uint16)))
    assert (info.codec, info.width, info.height, info.bit_depth, info.channels) == (
        'png',
        7,
        5,
        16,
        1,
    )
    for bad in (
        b'\xff\xd8\xff\xda\x00\x02',
        b'\xff\xd8\xff\xe0\x00',
        b'\x89PNG\r\n\x1a\n\0\0\0\x0dIHDX' + b'\0' * 13,
    ):
        with pytest.raises(ImageCodecError):
            encoded_image_info(bad)


def test_damaged_bytes_decode_or_raise_compressed_image_errors():
    """Bit flips, truncations and rewritten bytes: a decoded image (of the size its header
    gives), or a CompressedImageError; never another exception."""
    depth = _depth_m()
    messages = [
        (rgb_from_compressed, compressed_from_rgb(_rgb(), 'jpeg')),
        (rgb_from_compressed, compressed_from_rgb(_rgb(), 'png')),
        (depth_m_from_compressed, compressed_depth_from_depth_m(depth, '16UC1')),
        (depth_m_from_compressed, compressed_depth_from_depth_m(depth, '32FC1')),
        (depth_m_from_compressed, compressed_png_from_depth_m(depth)),
    ]
    rng = np.random.default_rng(0)
    for case in range(300):
        decode, msg = messages[case % len(messages)]
        data = bytearray(msg.data.tobytes())
        at = int(rng.integers(0, len(data)))
        what = case % 3
        if what == 0:
            del data[at:]
        elif what == 1:
            data[at] ^= 1 << int(rng.integers(0, 8))
        else:
            data[at : at + 4] = bytes(rng.integers(0, 256, 4, np.uint8))
        try:
            out = decode(_msg(bytes(data), msg.format))
        except CompressedImageError:
            continue
        # a flipped size field may decode to another (header-checked) size
        assert 0 < out.shape[0] <= 16384 and 0 < out.shape[1] <= 16384
        assert out.dtype in (np.uint8, np.float32) and out.ndim == (
            3 if out.dtype == np.uint8 else 2
        )
