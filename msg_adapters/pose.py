"""
Poses and transforms -> 4 x 4 float64 ``T_world_cam`` (camera-to-world) and back.

``PoseStamped`` / ``Odometry`` give the pose of the camera (child) in the header frame; a
``TransformStamped`` from ``header.frame_id`` to ``child_frame_id`` is the same matrix. NaN
values or a zero quaternion raise ValueError (via ``revealnet_core.geometry.pose_matrix``).
"""

import numpy as np

from msg_adapters.types import make_header, rclpy_types
from revealnet_core.geometry.transforms import pose_matrix


def matrix_from_translation_quaternion(translation, q_xyzw) -> np.ndarray:
    """``(4, 4)`` float64 from a translation ``(3,)`` and a quaternion ``(4,)`` (x, y, z, w)."""
    t = np.asarray(translation, np.float64).reshape(-1)
    q = np.asarray(q_xyzw, np.float64).reshape(-1)
    if t.shape != (3,) or q.shape != (4,):
        raise ValueError(f'need translation (3,) and quaternion (4,), got {t.shape} and {q.shape}')
    scale = np.abs(q).max()
    if np.isfinite(scale) and scale > 1.0:
        q = q / scale  # the norm of components above ~1e154 overflows to inf (identity rotation)
    return pose_matrix(t, q).numpy()


def matrix_from_pose(pose) -> np.ndarray:
    """``(4, 4)`` float64 from a ``geometry_msgs/Pose``."""
    p, q = pose.position, pose.orientation
    return matrix_from_translation_quaternion((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))


def matrix_from_pose_stamped(msg) -> np.ndarray:
    """``T_frame_child`` (4, 4) float64 from a ``geometry_msgs/PoseStamped``."""
    return matrix_from_pose(msg.pose)


def matrix_from_transform_stamped(msg) -> np.ndarray:
    """``T_parent_child`` (4, 4) float64 from a ``geometry_msgs/TransformStamped``."""
    t, q = msg.transform.translation, msg.transform.rotation
    return matrix_from_translation_quaternion((t.x, t.y, t.z), (q.x, q.y, q.z, q.w))


def matrix_from_odometry(msg) -> np.ndarray:
    """``T_frame_child`` (4, 4) float64 from a ``nav_msgs/Odometry`` (the pose part)."""
    return matrix_from_pose(msg.pose.pose)


# message type -> reader; the replay and the node pick the reader by type
POSE_READERS = {
    'geometry_msgs/msg/PoseStamped': matrix_from_pose_stamped,
    'geometry_msgs/msg/TransformStamped': matrix_from_transform_stamped,
    'nav_msgs/msg/Odometry': matrix_from_odometry,
}


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(4,)`` (x, y, z, w) with w >= 0 of a ``(3, 3)`` rotation (Shepperd)."""
    R = np.asarray(R, np.float64)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        raise ValueError(f'R must be a finite (3, 3) rotation, got shape {R.shape}')
    trace = np.trace(R)
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-300))
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = s / 4
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q, np.float64)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def _pose_fields(types, T: np.ndarray):
    T = np.asarray(T, np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f'T must be a finite (4, 4) matrix, got shape {T.shape}')
    q = quaternion_from_matrix(T[:3, :3])
    x, y, z = (float(v) for v in T[:3, 3])
    qx, qy, qz, qw = (float(v) for v in q)
    return (x, y, z), (qx, qy, qz, qw)


def pose_from_matrix(T: np.ndarray, types=None):
    """A ``geometry_msgs/Pose`` from a ``(4, 4)`` rigid transform."""
    types = rclpy_types() if types is None else types
    (x, y, z), (qx, qy, qz, qw) = _pose_fields(types, T)
    return types.new(
        'geometry_msgs/msg/Pose',
        position=types.new('geometry_msgs/msg/Point', x=x, y=y, z=z),
        orientation=types.new('geometry_msgs/msg/Quaternion', x=qx, y=qy, z=qz, w=qw),
    )


def pose_stamped_from_matrix(T: np.ndarray, frame_id: str = '', stamp_ns: int = 0, types=None):
    """A ``geometry_msgs/PoseStamped`` from ``T_frame_child`` (4, 4)."""
    types = rclpy_types() if types is None else types
    return types.new(
        'geometry_msgs/msg/PoseStamped',
        header=make_header(types, frame_id, stamp_ns),
        pose=pose_from_matrix(T, types),
    )


def transform_stamped_from_matrix(
    T: np.ndarray, frame_id: str = '', child_frame_id: str = '', stamp_ns: int = 0, types=None
):
    """A ``geometry_msgs/TransformStamped`` from ``T_parent_child`` (4, 4)."""
    types = rclpy_types() if types is None else types
    (x, y, z), (qx, qy, qz, qw) = _pose_fields(types, T)
    transform = types.new(
        'geometry_msgs/msg/Transform',
        translation=types.new('geometry_msgs/msg/Vector3', x=x, y=y, z=z),
        rotation=types.new('geometry_msgs/msg/Quaternion', x=qx, y=qy, z=qz, w=qw),
    )
    return types.new(
        'geometry_msgs/msg/TransformStamped',
        header=make_header(types, frame_id, stamp_ns),
        child_frame_id=child_frame_id,
        transform=transform,
    )
