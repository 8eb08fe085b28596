"""
``sensor_msgs/CameraInfo`` <-> :class:`revealnet_core.geometry.camera_model.CameraModel`.

The camera model and the undistortion of images live in the core
(:mod:`revealnet_core.geometry.camera_model`); they are re-exported here for the adapters' users.
"""

import numpy as np

from msg_adapters.types import make_header, rclpy_types
from revealnet_core.geometry.camera_model import (
    CameraModel,
    check_distortion,
    DISTORTION_MODELS,
    MAX_IMAGE_SIDE_PX,
    undistort_image,
    undistortion_maps,
)

__all__ = [
    'CameraModel',
    'camera_from_info',
    'DISTORTION_MODELS',
    'camera_info_from_intrinsics',
    'intrinsics_from_camera_info',
    'undistort_image',
    'undistortion_maps',
]


def _field(msg, name: str):
    """A CameraInfo matrix field: ROS 2 names it ``k`` / ``d``, ROS 1 ``K`` / ``D``."""
    value = getattr(msg, name, None)
    return getattr(msg, name.upper()) if value is None else value


def intrinsics_from_camera_info(msg) -> CameraModel:
    """
    The camera model of a CameraInfo (rclpy or rosbags; ROS 2 or ROS 1 field names).

    Raises ValueError when K is not finite, a focal length is not positive, K is not a pinhole
    matrix ``[fx s cx; 0 fy cy; 0 0 1]``, or the size is zero.
    """
    K = np.array(_field(msg, 'k'), np.float64).reshape(-1)  # own, writable copy
    if K.size != 9:
        raise ValueError(f'CameraInfo k must have 9 values, got {K.size}')
    K = K.reshape(3, 3)
    if not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(
            f'CameraInfo k must be finite with positive focal lengths, got {K.tolist()}'
        )
    # The fusion reads fx, fy, cx, cy only, OpenCV's undistortion all of K (failing if singular).
    if not np.allclose([K[1, 0], K[2, 0], K[2, 1], K[2, 2]], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        raise ValueError(
            f'CameraInfo k must be a pinhole matrix [fx s cx; 0 fy cy; 0 0 1], got {K.tolist()}'
        )
    width, height = int(msg.width), int(msg.height)
    if not (0 < width <= MAX_IMAGE_SIDE_PX and 0 < height <= MAX_IMAGE_SIDE_PX):
        raise ValueError(
            f'CameraInfo size must be positive and at most {MAX_IMAGE_SIDE_PX} px per side, '
            f'got {width} x {height}'
        )
    distortion = np.array(_field(msg, 'd'), np.float64).reshape(-1)
    if not np.isfinite(distortion).all():
        raise ValueError(f'CameraInfo d must be finite, got {distortion.tolist()}')
    return CameraModel(K, distortion, str(msg.distortion_model), width, height)


def camera_from_info(msg) -> CameraModel:
    """
    The camera of a CameraInfo as the scan session uses it: :func:`intrinsics_from_camera_info`
    plus, when distorted, a distortion model and coefficient count it can undistort (ValueError
    otherwise). The node and the replay read camera infos with this one function.
    """
    camera = intrinsics_from_camera_info(msg)
    if camera.is_distorted:
        check_distortion(camera)
    return camera


def camera_info_from_intrinsics(
    K: np.ndarray,
    width: int,
    height: int,
    distortion: np.ndarray | None = None,
    distortion_model: str = 'plumb_bob',
    frame_id: str = '',
    stamp_ns: int = 0,
    types=None,
):
    """A CameraInfo for ``K`` (3, 3), identity rectification, ``P = [K | 0]``."""
    K = np.asarray(K, np.float64)
    if K.shape != (3, 3):
        raise ValueError(f'K must have shape (3, 3), got {K.shape}')
    distortion = np.zeros(5) if distortion is None else np.asarray(distortion, np.float64)
    P = np.zeros((3, 4))
    P[:, :3] = K
    types = rclpy_types() if types is None else types
    return types.new(
        'sensor_msgs/msg/CameraInfo',
        header=make_header(types, frame_id, stamp_ns),
        height=int(height),
        width=int(width),
        distortion_model=distortion_model,
        d=distortion.reshape(-1),
        k=K.reshape(-1),
        r=np.eye(3).reshape(-1),
        p=P.reshape(-1),
    )
