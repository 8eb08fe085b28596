"""
Fuzzed Image, CameraInfo and pose messages: a valid result or a ValueError, nothing else.

Messages come as rosbags dataclasses (what the replay reads) or as plain namespaces whose fields
take values no typed message can hold (negative sizes, ``array.array`` / numpy / bytearray data),
since the readers duck-type on field names. A read either returns what its docstring promises
(shape, dtype, finite values) or raises ValueError with a message; it never raises another type
and never allocates more than a small multiple of its input (``fuzz_helpers.bounded_memory``).
"""

import array
import math
from types import SimpleNamespace

from fuzz_helpers import bounded_memory, examples, SCALE
from hypothesis import event, example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from msg_adapters.camera_info import camera_from_info, DISTORTION_MODELS, undistort_image
from msg_adapters.image import (
    array_from_image,
    decode_drop_cause,
    depth_m_from_image,
    ENCODINGS,
    image_from_array,
    rgb_from_image,
)
from msg_adapters.pose import (
    matrix_from_odometry,
    matrix_from_pose_stamped,
    matrix_from_transform_stamped,
)
from msg_adapters.types import rosbags_types
from revealnet_core.geometry.camera_model import MAX_IMAGE_SIDE_PX
from revealnet_core.geometry.transforms import rigid_error

pytestmark = pytest.mark.timeout(60 * SCALE)  # a hang fails, it does not stall CI

ODD_ENCODINGS = ['', 'RGB8', 'rgb8 ', '8UC3', '16SC1', '32FC3', 'yuv422', 'bayer_rggb8', '\x00']
SIDES = st.one_of(
    st.integers(-3, 12),
    st.sampled_from([0, -1, -(2**31), 2**31 - 1, 2**32 - 1, 10**6, 10**18]),
    st.sampled_from([MAX_IMAGE_SIDE_PX, MAX_IMAGE_SIDE_PX + 1]),
)
SPECIAL_FLOATS = st.sampled_from(
    [0.0, -0.0, math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 1e-300, 1e154, 1e-9]
)
FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), SPECIAL_FLOATS, st.floats(-10, 10)
)


def _container(draw, raw: bytes):
    """``raw`` as one of the buffer types a reader may get (rclpy, rosbags, hand-made)."""
    kind = draw(st.sampled_from(['bytes', 'bytearray', 'uint8', 'array', 'uint16', 'strided']))
    if kind == 'bytes':
        return raw
    if kind == 'bytearray':
        return bytearray(raw)
    if kind == 'array':
        return array.array('B', raw)
    if kind == 'uint16' and len(raw) % 2 == 0:
        return np.frombuffer(raw, np.uint16).copy()
    if kind == 'strided':
        return np.frombuffer(raw + raw, np.uint8)[::2]
    return np.frombuffer(raw, np.uint8).copy()


@st.composite
def images(draw):
    """
    An Image whose sizes, step and buffer may disagree in every way: a consistent Image with
    none, one or several of its fields (encoding, height, width, step, buffer size) broken.
    """
    broken = draw(st.sets(st.sampled_from(['encoding', 'height', 'width', 'step', 'size'])))
    encoding = draw(
        st.sampled_from(ODD_ENCODINGS)
        if 'encoding' in broken
        else st.sampled_from(list(ENCODINGS))
    )
    dtype, channels = ENCODINGS.get(encoding, (np.uint8, 1))
    height = draw(SIDES if 'height' in broken else st.integers(1, 12))
    width = draw(SIDES if 'width' in broken else st.integers(1, 12))
    row_bytes = max(width, 0) * channels * np.dtype(dtype).itemsize
    step = draw(
        st.one_of(
            st.integers(-4, 64),
            st.sampled_from([0, row_bytes - 1, 2**32 - 1, 10**12, -(2**31)]),
        )
        if 'step' in broken
        else st.integers(0, 8).map(lambda pad: row_bytes + pad)
    )
    needed = step * height if 0 < step * height <= 4096 else draw(st.integers(0, 64))
    size = draw(
        st.one_of(st.integers(max(needed - 3, 0), needed + 3), st.integers(0, 600))
        if 'size' in broken
        else st.integers(needed, needed + 8)
    )
    raw = draw(st.binary(min_size=size, max_size=size))
    if encoding == '32FC1' and len(raw) >= 4 and draw(st.booleans()):
        specials = np.array([np.nan, np.inf, -np.inf, -1.0, 0.0, 3.4e38, 1e-45], '<f4')
        pattern = np.resize(specials, len(raw) // 4).tobytes()
        raw = pattern + raw[len(pattern) :]
    is_bigendian = draw(st.one_of(st.booleans(), st.integers(0, 255)))
    data = _container(draw, raw)
    if draw(st.booleans()):
        return SimpleNamespace(
            encoding=encoding,
            height=height,
            width=width,
            step=step,
            is_bigendian=is_bigendian,
            data=data,
        )
    # a typed message (unsigned 32-bit sizes, uint8 data) where the fields allow it
    if not all(0 <= v < 2**32 for v in (height, width, step)):
        height, width, step = (v % 2**32 for v in (height, width, step))
    return rosbags_types().new(
        'sensor_msgs/msg/Image',
        encoding=encoding,
        height=height,
        width=width,
        step=step,
        is_bigendian=int(bool(is_bigendian)),
        data=np.frombuffer(raw, np.uint8),
    )


def _check_error(err: ValueError) -> None:
    assert str(err), f'{type(err).__name__} without a message'
    assert decode_drop_cause(err) in ('size_mismatch', 'bad_encoding')


def _read(reader, msg):
    """``reader(msg)``, or None after a ValueError with a message; any other exception fails."""
    try:
        with bounded_memory():
            result = reader(msg)
    except ValueError as err:
        _check_error(err)
        event(f'{reader.__name__}: {type(err).__name__}')
        return None
    event(f'{reader.__name__}: read')
    return result


@settings(max_examples=examples(800))
@given(images())
@example(SimpleNamespace(encoding='rgb8', height=1, width=1, step=3, is_bigendian=0, data=b''))
@example(
    SimpleNamespace(
        encoding='16UC1', height=2, width=10**6, step=2 * 10**6, is_bigendian=1, data=b'\x00' * 8
    )
)
def test_fuzz_image_readers(msg):
    encoding = str(msg.encoding)
    pixels = _read(array_from_image, msg)
    if pixels is not None:
        dtype, channels = ENCODINGS[encoding]
        H, W = int(msg.height), int(msg.width)
        assert 0 < H <= MAX_IMAGE_SIDE_PX and 0 < W <= MAX_IMAGE_SIDE_PX
        assert pixels.shape == ((H, W) if channels == 1 else (H, W, channels))
        assert pixels.dtype == np.dtype(dtype) and pixels.dtype.isnative
        assert not np.shares_memory(pixels, np.asarray(msg.data))  # a copy, not the message
    rgb = _read(rgb_from_image, msg)
    if rgb is not None:
        assert pixels is not None
        assert rgb.shape == pixels.shape[:2] + (3,) and rgb.dtype == np.uint8
    depth = _read(depth_m_from_image, msg)
    if depth is not None:
        assert pixels is not None
        assert depth.shape == pixels.shape[:2] and depth.dtype == np.float32
        assert np.isfinite(depth).all() and (depth >= 0).all()


@st.composite
def encoded_arrays(draw):
    encoding = draw(st.sampled_from(list(ENCODINGS)))
    dtype, channels = ENCODINGS[encoding]
    height, width = draw(st.integers(1, 6)), draw(st.integers(1, 6))
    shape = (height, width) if channels == 1 else (height, width, channels)
    raw = draw(st.binary(min_size=math.prod(shape) * np.dtype(dtype).itemsize, max_size=4096))
    pixels = np.frombuffer(raw[: math.prod(shape) * np.dtype(dtype).itemsize], dtype)
    return encoding, pixels.reshape(shape), draw(st.integers(0, 7)), draw(st.booleans())


@settings(max_examples=examples(200))
@given(encoded_arrays())
def test_fuzz_image_round_trip(case):
    """Any pixels (NaN payloads included) survive a write and a read bit for bit."""
    encoding, pixels, padding, big = case
    dtype, channels = ENCODINGS[encoding]
    step = pixels.shape[1] * channels * np.dtype(dtype).itemsize + padding
    msg = image_from_array(pixels, encoding, step=step, is_bigendian=big, types=rosbags_types())
    out = array_from_image(msg)
    assert out.tobytes() == pixels.astype(np.dtype(dtype), copy=False).tobytes()


def _float_lists(sizes):
    return st.one_of(
        st.lists(FLOATS, min_size=sizes[0], max_size=sizes[1]),
        st.lists(st.floats(-1.0, 1.0), min_size=sizes[0], max_size=sizes[1]),
    )


@st.composite
def camera_infos(draw):
    """A CameraInfo with random K / D / P, sizes and distortion model."""
    if draw(st.integers(0, 3)):  # plausible intrinsics, sometimes with a few fields broken
        fx, fy = draw(st.floats(0.5, 2000.0)), draw(st.floats(0.5, 2000.0))
        k = [fx, 0.0, draw(st.floats(-50, 50)), 0.0, fy, draw(st.floats(-50, 50)), 0.0, 0.0, 1.0]
        for _ in range(draw(st.sampled_from([0, 0, 1, 2]))):
            k[draw(st.integers(0, 8))] = draw(FLOATS)
    else:
        k = draw(st.one_of(_float_lists((9, 9)), _float_lists((0, 12))))
    d = draw(
        st.one_of(
            st.just([]),
            st.lists(st.just(0.0), min_size=0, max_size=8),
            st.lists(st.floats(-0.5, 0.5), min_size=4, max_size=5),
            st.lists(st.floats(-0.5, 0.5), min_size=8, max_size=8),
            _float_lists((4, 5)),
            _float_lists((8, 8)),
            _float_lists((0, 14)),
        )
    )
    model = draw(
        st.one_of(st.sampled_from(list(DISTORTION_MODELS)), st.sampled_from(['', 'fisheye']))
    )
    p = draw(_float_lists((12, 12)))
    small = st.integers(1, 12)
    width, height = draw(st.one_of(small, SIDES)), draw(st.one_of(small, SIDES))
    if draw(st.booleans()) and len(k) == 9 and 0 <= width < 2**32 and 0 <= height < 2**32:
        return rosbags_types().new(
            'sensor_msgs/msg/CameraInfo',
            width=width,
            height=height,
            k=np.array(k, np.float64),
            d=np.array(d, np.float64),
            p=np.array(p, np.float64),
            distortion_model=model,
        )
    return SimpleNamespace(
        k=k, d=d, p=p, r=[1.0] * 9, width=width, height=height, distortion_model=model
    )


@settings(max_examples=examples(400))
@given(camera_infos())
@example(
    SimpleNamespace(
        k=[500.0, 0, 5, 0, 500.0, 5, 0, 0, 0],  # singular K: K[2, 2] = 0
        d=[0.1, 0, 0, 0, 0],
        p=[0.0] * 12,
        r=[1.0] * 9,
        width=8,
        height=6,
        distortion_model='plumb_bob',
    )
)
def test_fuzz_camera_info(msg):
    try:
        with bounded_memory():
            camera = camera_from_info(msg)
    except ValueError as err:
        assert str(err)
        event('ValueError')
        return
    event('distorted camera' if camera.is_distorted else 'camera')
    assert camera.K.shape == (3, 3) and camera.K.dtype == np.float64
    assert np.isfinite(camera.K).all() and camera.K[0, 0] > 0 and camera.K[1, 1] > 0
    assert camera.distortion.ndim == 1 and np.isfinite(camera.distortion).all()
    assert 0 < camera.width <= MAX_IMAGE_SIDE_PX and 0 < camera.height <= MAX_IMAGE_SIDE_PX
    if camera.is_distorted:
        assert camera.distortion_model in DISTORTION_MODELS
        assert camera.distortion.size in DISTORTION_MODELS[camera.distortion_model]
    if camera.width * camera.height <= 144:  # the session undistorts every frame with it
        image = np.full((camera.height, camera.width), 1.0, np.float32)
        try:
            out = undistort_image(image, camera, interpolation='nearest')
        except ValueError as err:
            assert str(err)
            return
        assert out.shape == image.shape and out.dtype == np.float32


@st.composite
def poses(draw):
    """PoseStamped, TransformStamped or Odometry with any translation and quaternion values."""
    t = draw(st.lists(FLOATS, min_size=3, max_size=3))
    q = draw(
        st.one_of(
            st.lists(FLOATS, min_size=4, max_size=4),
            st.lists(st.floats(-1, 1), min_size=4, max_size=4),
            st.lists(st.floats(-1e300, 1e300), min_size=4, max_size=4),
            st.lists(st.floats(-1e-150, 1e-150), min_size=4, max_size=4),
            st.just([0.0, 0.0, 0.0, 0.0]),
        )
    )
    kind = draw(st.sampled_from(['PoseStamped', 'TransformStamped', 'Odometry']))
    types = rosbags_types()
    vector = 'Vector3' if kind == 'TransformStamped' else 'Point'
    position = types.new(f'geometry_msgs/msg/{vector}', x=t[0], y=t[1], z=t[2])
    rotation = types.new('geometry_msgs/msg/Quaternion', x=q[0], y=q[1], z=q[2], w=q[3])
    if kind == 'TransformStamped':
        transform = types.new(
            'geometry_msgs/msg/Transform', translation=position, rotation=rotation
        )
        msg = types.new('geometry_msgs/msg/TransformStamped', transform=transform)
        return matrix_from_transform_stamped, msg, t, q
    pose = types.new('geometry_msgs/msg/Pose', position=position, orientation=rotation)
    if kind == 'PoseStamped':
        msg = types.new('geometry_msgs/msg/PoseStamped', pose=pose)
        return matrix_from_pose_stamped, msg, t, q
    covariance = types.new('geometry_msgs/msg/PoseWithCovariance', pose=pose)
    return matrix_from_odometry, types.new('nav_msgs/msg/Odometry', pose=covariance), t, q


def _rotation_of(q) -> np.ndarray:
    """Reference rotation of a quaternion, normalised without overflow (numpy, scaled)."""
    q = np.asarray(q, np.float64)
    q = q / np.abs(q).max()
    x, y, z, w = q / np.sqrt(np.sum(q * q))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@settings(max_examples=examples(500))
@given(poses())
def test_fuzz_pose_readers(case):
    reader, msg, t, q = case
    try:
        T = reader(msg)
    except ValueError as err:
        assert str(err)
        event('ValueError')
        assert not (np.isfinite(t).all() and np.isfinite(q).all() and np.abs(q).max() > 1e-9)
        return
    event('pose')
    assert T.shape == (4, 4) and T.dtype == np.float64
    assert rigid_error(T) is None, rigid_error(T)
    np.testing.assert_array_equal(T[:3, 3], t)
    np.testing.assert_allclose(T[:3, :3], _rotation_of(q), atol=1e-9)


# Bugs the fuzz tests found.


def test_regression_huge_quaternion_components_keep_their_rotation():
    """|q|^2 overflowed to inf for components above ~1e154: the rotation became the identity."""
    types = rosbags_types()
    q = types.new('geometry_msgs/msg/Quaternion', x=0.0, y=0.0, z=1.3407807929942597e154, w=0.0)
    pose = types.new('geometry_msgs/msg/Pose', orientation=q)
    T = matrix_from_pose_stamped(types.new('geometry_msgs/msg/PoseStamped', pose=pose))
    np.testing.assert_allclose(T[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-12)


@pytest.mark.parametrize('k22', [0.0, 2.0])
def test_regression_a_camera_matrix_that_is_not_pinhole_is_refused(k22):
    """
    A K whose last row is not (0, 0, 1) was accepted: with K[2, 2] = 0 undistortion raised
    cv2.error, otherwise OpenCV used the whole matrix and the fusion only fx, fy, cx, cy.
    """
    K = np.array([[500.0, 0, 5], [0, 500.0, 5], [0, 0, k22]])
    msg = rosbags_types().new(
        'sensor_msgs/msg/CameraInfo', width=8, height=6, k=K.reshape(-1), d=np.full(5, 0.1)
    )
    with pytest.raises(ValueError, match='k must be a pinhole matrix'):
        camera_from_info(msg)
