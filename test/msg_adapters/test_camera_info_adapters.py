"""CameraInfo <-> intrinsics and undistortion against OpenCV's reference functions."""

import cv2
import numpy as np
import pytest

from msg_adapters.camera_info import (
    camera_info_from_intrinsics,
    intrinsics_from_camera_info,
    undistort_image,
)
from msg_adapters.types import rclpy_types, rosbags_types
from revealnet_core.geometry.camera_model import _cached_maps

K = np.array([[80.0, 0.0, 39.5], [0.0, 82.0, 29.5], [0.0, 0.0, 1.0]])
W, H = 80, 60


def _checkerboard():
    v, u = np.mgrid[0:H, 0:W]
    board = (((u // 8) + (v // 8)) % 2 * 200 + 30).astype(np.uint8)
    return np.stack([board, np.flipud(board), np.fliplr(board)], axis=2)


@pytest.mark.parametrize('family', [rclpy_types, rosbags_types])
def test_round_trip(family):
    D = np.array([0.1, -0.05, 0.001, 0.002, 0.01])
    msg = camera_info_from_intrinsics(K, W, H, D, 'plumb_bob', 'cam', 7, types=family())
    assert list(msg.p) == [80.0, 0.0, 39.5, 0.0, 0.0, 82.0, 29.5, 0.0, 0.0, 0.0, 1.0, 0.0]
    camera = intrinsics_from_camera_info(msg)
    np.testing.assert_array_equal(camera.K, K)
    np.testing.assert_array_equal(camera.distortion, D)
    assert (camera.distortion_model, camera.width, camera.height) == ('plumb_bob', W, H)
    assert camera.is_distorted


def test_zero_coefficients_pass_through():
    image = _checkerboard()
    for model in ('plumb_bob', 'rational_polynomial', 'made_up', ''):
        camera = intrinsics_from_camera_info(
            camera_info_from_intrinsics(K, W, H, np.zeros(5), model, types=rosbags_types())
        )
        assert undistort_image(image, camera) is image


@pytest.mark.parametrize(
    'model, D',
    [
        ('plumb_bob', [-0.25, 0.08, 0.001, -0.002, 0.0]),
        ('rational_polynomial', [-0.2, 0.05, 0.001, 0.001, 0.01, 0.02, -0.01, 0.005]),
    ],
)
def test_matches_cv2_undistort(model, D):
    image = _checkerboard()
    camera = intrinsics_from_camera_info(
        camera_info_from_intrinsics(K, W, H, np.array(D), model, types=rosbags_types())
    )
    ours = undistort_image(image, camera)
    reference = cv2.undistort(image, K, np.array(D))
    assert ours.shape == image.shape and ours.dtype == np.uint8
    diff = np.abs(ours.astype(int) - reference.astype(int))
    assert diff.mean() < 1.0 and np.percentile(diff, 99) <= 8
    assert np.abs(ours.astype(int) - image.astype(int)).mean() > 5  # it did change the image


def test_equidistant_matches_cv2_fisheye():
    image = _checkerboard()
    D = np.array([0.05, -0.02, 0.01, -0.003])
    camera = intrinsics_from_camera_info(
        camera_info_from_intrinsics(K, W, H, D, 'equidistant', types=rosbags_types())
    )
    ours = undistort_image(image, camera)
    reference = cv2.fisheye.undistortImage(image, K, D, Knew=K)
    diff = np.abs(ours.astype(int) - reference.astype(int))
    assert diff.mean() < 1.0


def test_depth_nearest_keeps_values_and_maps_are_cached():
    depth = np.where(_checkerboard()[..., 0] > 100, 2.0, 1.0).astype(np.float32)
    D = np.array([-0.2, 0.05, 0.0, 0.0, 0.0])
    camera = intrinsics_from_camera_info(
        camera_info_from_intrinsics(K, W, H, D, types=rosbags_types())
    )
    _cached_maps.cache_clear()
    out = undistort_image(depth, camera, interpolation='nearest')
    assert set(np.unique(out).tolist()) <= {0.0, 1.0, 2.0}
    undistort_image(depth, camera, interpolation='nearest')
    info = _cached_maps.cache_info()
    assert (info.misses, info.hits) == (1, 1)


def test_errors():
    types = rosbags_types()
    unknown = intrinsics_from_camera_info(
        camera_info_from_intrinsics(K, W, H, np.array([0.1, 0, 0, 0, 0]), 'kannala', types=types)
    )
    with pytest.raises(ValueError, match="unknown distortion model 'kannala'"):
        undistort_image(_checkerboard(), unknown)
    wrong_count = intrinsics_from_camera_info(
        camera_info_from_intrinsics(K, W, H, np.array([0.1, 0, 0]), 'plumb_bob', types=types)
    )
    with pytest.raises(ValueError, match='plumb_bob needs 4 or 5 coefficients, got 3'):
        undistort_image(_checkerboard(), wrong_count)
    good = intrinsics_from_camera_info(camera_info_from_intrinsics(K, W, H, types=types))
    with pytest.raises(ValueError, match='does not match the camera size 60 x 80'):
        undistort_image(np.zeros((10, 10), np.uint8), good)
    bad_k = camera_info_from_intrinsics(K * np.array([[-1], [1], [1]]), W, H, types=types)
    with pytest.raises(ValueError, match='positive focal lengths'):
        intrinsics_from_camera_info(bad_k)
    empty = camera_info_from_intrinsics(K, 0, 0, types=types)
    with pytest.raises(ValueError, match='size must be positive'):
        intrinsics_from_camera_info(empty)
