"""Image <-> numpy round trips for every encoding, with step padding and big-endian data."""

import numpy as np
import pytest

from msg_adapters.image import (
    array_from_image,
    depth_m_from_image,
    ENCODINGS,
    image_from_array,
    image_from_depth_m,
    ImageSizeError,
    rgb_from_image,
)
from msg_adapters.types import rclpy_types, rosbags_types

FAMILIES = {'rclpy': rclpy_types, 'rosbags': rosbags_types}


def _pixels(encoding, rng, height=3, width=5):
    dtype, channels = ENCODINGS[encoding]
    shape = (height, width) if channels == 1 else (height, width, channels)
    if dtype == np.float32:
        return rng.uniform(0.2, 5.0, shape).astype(np.float32)
    return rng.integers(0, np.iinfo(dtype).max, shape, endpoint=True).astype(dtype)


@pytest.mark.parametrize('family', FAMILIES)
@pytest.mark.parametrize('encoding', list(ENCODINGS))
@pytest.mark.parametrize('padding', [0, 3])
@pytest.mark.parametrize('big', [False, True])
def test_round_trip(family, encoding, padding, big):
    rng = np.random.default_rng(0)
    types = FAMILIES[family]()
    pixels = _pixels(encoding, rng)
    dtype, channels = ENCODINGS[encoding]
    packed = pixels.shape[1] * channels * np.dtype(dtype).itemsize
    msg = image_from_array(
        pixels,
        encoding,
        'cam',
        1_500_000_001,
        step=packed + padding,
        is_bigendian=big,
        types=types,
    )
    assert msg.step == packed + padding and msg.height == 3 and msg.width == 5
    assert msg.header.stamp.sec == 1 and msg.header.stamp.nanosec == 500_000_001
    assert bytes(msg.data[:packed]) != b'' and len(msg.data) == 3 * (packed + padding)
    out = array_from_image(msg)
    assert out.dtype == np.dtype(dtype) and out.dtype.isnative
    np.testing.assert_array_equal(out, pixels)


def test_big_endian_bytes_are_big_endian():
    msg = image_from_array(
        np.array([[0x0102, 0x0304]], np.uint16),
        '16UC1',
        step=6,
        is_bigendian=True,
        types=rosbags_types(),
    )
    assert bytes(msg.data) == b'\x01\x02\x03\x04\x00\x00'
    np.testing.assert_array_equal(depth_m_from_image(msg), np.array([[0.258, 0.772]], np.float32))


def test_hand_built_padded_rclpy_message():
    from sensor_msgs.msg import Image

    # 2 x 2 bgr8, step 8 (2 padding bytes per row)
    data = bytes([1, 2, 3, 4, 5, 6, 99, 99, 7, 8, 9, 10, 11, 12, 99, 99])
    msg = Image(height=2, width=2, encoding='bgr8', step=8, data=data)
    rgb = rgb_from_image(msg)
    assert rgb.tolist() == [[[3, 2, 1], [6, 5, 4]], [[9, 8, 7], [12, 11, 10]]]


@pytest.mark.parametrize('encoding', ['rgb8', 'bgr8', 'rgba8', 'bgra8', 'mono8'])
def test_rgb_from_color_encodings(encoding):
    rgb = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3) * 7
    if encoding == 'rgb8':
        stored = rgb
    elif encoding == 'bgr8':
        stored = rgb[..., ::-1]
    elif encoding == 'rgba8':
        stored = np.concatenate([rgb, np.full((2, 3, 1), 200, np.uint8)], axis=2)
    elif encoding == 'bgra8':
        stored = np.concatenate([rgb[..., ::-1], np.full((2, 3, 1), 200, np.uint8)], axis=2)
    else:
        stored = rgb[..., 0]
        rgb = np.repeat(stored[..., None], 3, axis=2)
    out = rgb_from_image(image_from_array(stored, encoding, step=None, types=rosbags_types()))
    assert out.dtype == np.uint8 and out.shape == (2, 3, 3)
    np.testing.assert_array_equal(out, rgb)


@pytest.mark.parametrize('encoding', ['16UC1', '32FC1'])
def test_depth_metres(encoding):
    depth_m = np.array([[0.0, 1.2345, np.nan], [4.0, -1.0, 0.5]], np.float32)
    msg = image_from_depth_m(depth_m, encoding, types=rclpy_types())
    out = depth_m_from_image(msg)
    assert out.dtype == np.float32
    expected = [[0.0, 1.234 if encoding == '16UC1' else 1.2345, 0.0], [4.0, 0.0, 0.5]]
    np.testing.assert_allclose(out, expected, atol=1e-6 if encoding == '32FC1' else 5e-4)
    if encoding == '16UC1':
        assert array_from_image(msg).tolist() == [[0, 1234, 0], [4000, 0, 500]]


def test_rosbags_deserialized_message_reads():
    """A message that went through CDR (data is a numpy array view) reads the same."""
    types = rosbags_types()
    pixels = np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000
    msg = image_from_array(pixels, 'mono16', step=10, is_bigendian=True, types=types)
    raw = types.typestore.serialize_cdr(msg, 'sensor_msgs/msg/Image')
    back = types.typestore.deserialize_cdr(raw, 'sensor_msgs/msg/Image')
    assert isinstance(back.data, np.ndarray)
    np.testing.assert_allclose(depth_m_from_image(back), pixels / 1000.0, rtol=1e-6)


def test_errors_name_the_problem():
    types = rosbags_types()
    msg = image_from_array(np.zeros((2, 2), np.uint8), 'mono8', types=types)
    msg.encoding = 'yuv422'
    with pytest.raises(ValueError, match='yuv422'):
        rgb_from_image(msg)
    with pytest.raises(ValueError, match='yuv422'):
        array_from_image(msg)
    msg.encoding = 'rgb8'
    with pytest.raises(ValueError, match='rgb8'):
        depth_m_from_image(msg)
    msg.encoding = 'mono8'
    msg.height = 3
    with pytest.raises(ImageSizeError, match='needs 6 bytes, got 4'):
        array_from_image(msg)
    msg.height, msg.width, msg.step = 100_000, 100_000, 100_000  # sizes, not an encoding
    with pytest.raises(ImageSizeError, match='each side must be 1 to 16384 px'):
        array_from_image(msg)
    msg.encoding = 'yuv422'
    with pytest.raises(ValueError) as info:
        array_from_image(msg)
    assert not isinstance(info.value, ImageSizeError)
    with pytest.raises(ValueError, match=r'\(H, W, 3\)'):
        image_from_array(np.zeros((2, 2)), 'rgb8', types=types)
    with pytest.raises(ValueError, match='8UC3'):
        image_from_array(np.zeros((2, 2, 3)), '8UC3', types=types)
