"""Pose / transform / odometry messages -> 4 x 4 matrices and back."""

import numpy as np
import pytest

from msg_adapters.pose import (
    matrix_from_odometry,
    matrix_from_pose_stamped,
    matrix_from_transform_stamped,
    pose_from_matrix,
    pose_stamped_from_matrix,
    quaternion_from_matrix,
    transform_stamped_from_matrix,
)
from msg_adapters.types import rclpy_types, rosbags_types


def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    x, y, z = axis
    Kx = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * Kx @ Kx


def _T(axis, angle, t):
    T = np.eye(4)
    T[:3, :3] = _rotation(axis, angle)
    T[:3, 3] = t
    return T


def test_quaternion_hand_values():
    np.testing.assert_allclose(quaternion_from_matrix(np.eye(3)), [0, 0, 0, 1])
    s = np.sqrt(0.5)
    np.testing.assert_allclose(
        quaternion_from_matrix(_rotation([0, 0, 1], np.pi / 2)), [0, 0, s, s], atol=1e-12
    )
    np.testing.assert_allclose(
        np.abs(quaternion_from_matrix(_rotation([1, 0, 0], np.pi))), [1, 0, 0, 0], atol=1e-12
    )


@pytest.mark.parametrize('family', [rclpy_types, rosbags_types])
@pytest.mark.parametrize(
    'axis, angle', [([0, 0, 1], 0.3), ([1, 2, 3], 2.9), ([1, 0, 0], np.pi), ([0, 1, 0], -1.2)]
)
def test_round_trips(family, axis, angle):
    types = family()
    T = _T(axis, angle, [1.5, -2.0, 0.25])
    ps = pose_stamped_from_matrix(T, 'map', 3, types=types)
    assert ps.header.frame_id == 'map'
    np.testing.assert_allclose(matrix_from_pose_stamped(ps), T, atol=1e-12)
    ts = transform_stamped_from_matrix(T, 'map', 'camera', 3, types=types)
    assert ts.child_frame_id == 'camera'
    np.testing.assert_allclose(matrix_from_transform_stamped(ts), T, atol=1e-12)
    odom = types.new(
        'nav_msgs/msg/Odometry',
        pose=types.new('geometry_msgs/msg/PoseWithCovariance', pose=pose_from_matrix(T, types)),
    )
    out = matrix_from_odometry(odom)
    assert out.dtype == np.float64 and out.shape == (4, 4)
    np.testing.assert_allclose(out, T, atol=1e-12)


def test_hand_built_rclpy_pose():
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = 1.0, 2.0, 3.0
    msg.pose.orientation.z, msg.pose.orientation.w = 2.0, 2.0  # not normalised: normalised
    T = matrix_from_pose_stamped(msg)
    np.testing.assert_allclose(T, _T([0, 0, 1], np.pi / 2, [1, 2, 3]), atol=1e-12)


def test_bad_poses_raise():
    from geometry_msgs.msg import PoseStamped

    zero = PoseStamped()
    zero.pose.orientation.w = 0.0
    with pytest.raises(ValueError, match='non-zero'):
        matrix_from_pose_stamped(zero)
    nan = PoseStamped()
    nan.pose.orientation.w = 1.0
    nan.pose.position.x = float('nan')
    with pytest.raises(ValueError, match='finite'):
        matrix_from_pose_stamped(nan)
    nan_q = PoseStamped()
    nan_q.pose.orientation.w = float('nan')
    with pytest.raises(ValueError):
        matrix_from_pose_stamped(nan_q)
