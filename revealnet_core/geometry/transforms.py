"""Rigid transforms as 4 x 4 matrices ``T_a_b`` mapping frame-b points into frame a."""

import torch


def check_rigid(T: torch.Tensor, atol: float = 1e-4) -> torch.Tensor:
    """
    Validate a rigid transform of shape ``(*, 4, 4)``.

    Raises ValueError on a wrong shape, non-finite entries, a last row other than ``0 0 0 1``
    or a rotation block that is not orthonormal with determinant +1.
    """
    T = torch.as_tensor(T)
    if T.ndim < 2 or tuple(T.shape[-2:]) != (4, 4):
        raise ValueError(f'T must have shape (*, 4, 4), got {tuple(T.shape)}')
    T = T if T.is_floating_point() else T.double()
    if not torch.isfinite(T).all():
        raise ValueError('T contains NaN or inf')
    bottom = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=T.dtype, device=T.device)
    if not torch.allclose(T[..., 3, :], bottom.expand_as(T[..., 3, :]), atol=atol):
        raise ValueError(f'T last row must be [0, 0, 0, 1], got {T[..., 3, :].tolist()}')
    R = T[..., :3, :3].double()
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    if not torch.allclose(R @ R.transpose(-1, -2), eye.expand_as(R), atol=atol * 10):
        raise ValueError('T rotation block is not orthonormal (T is not rigid)')
    if (torch.linalg.det(R) <= 0).any():
        raise ValueError('T rotation block has determinant <= 0 (a reflection, not rigid)')
    return T


def invert_rigid(T: torch.Tensor) -> torch.Tensor:
    """Invert ``(*, 4, 4)`` rigid transforms in closed form."""
    R = T[..., :3, :3]
    t = T[..., :3, 3:]
    out = torch.zeros_like(T)
    out[..., :3, :3] = R.transpose(-1, -2)
    out[..., :3, 3:] = -R.transpose(-1, -2) @ t
    out[..., 3, 3] = 1.0
    return out


def transform_points(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Apply ``(*, 4, 4)`` transforms to ``(*, N, 3)`` points."""
    if points.shape[-1] != 3:
        raise ValueError(f'points must have shape (*, N, 3), got {tuple(points.shape)}')
    T = T.to(points)
    return points @ T[..., :3, :3].transpose(-1, -2) + T[..., None, :3, 3]


def matrix_from_quaternion(q_xyzw: torch.Tensor) -> torch.Tensor:
    """
    Rotation matrices ``(*, 3, 3)`` from quaternions ``(*, 4)`` in ROS order ``(x, y, z, w)``.

    The quaternion is normalised; a zero or non-finite quaternion raises ValueError.
    """
    q = torch.as_tensor(q_xyzw, dtype=torch.float64)
    if q.shape[-1] != 4:
        raise ValueError(f'quaternion must have shape (*, 4), got {tuple(q.shape)}')
    norm = q.norm(dim=-1, keepdim=True)
    if not torch.isfinite(q).all() or (norm < 1e-9).any():
        raise ValueError(f'quaternion must be finite and non-zero, got {q.tolist()}')
    x, y, z, w = (q / norm).unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - z * w),
            2 * (x * z + y * w),
            2 * (x * y + z * w),
            1 - 2 * (x * x + z * z),
            2 * (y * z - x * w),
            2 * (x * z - y * w),
            2 * (y * z + x * w),
            1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)


def pose_matrix(translation: torch.Tensor, q_xyzw: torch.Tensor) -> torch.Tensor:
    """Build ``(*, 4, 4)`` float64 poses from translations ``(*, 3)`` and quaternions."""
    t = torch.as_tensor(translation, dtype=torch.float64)
    if t.shape[-1] != 3 or not torch.isfinite(t).all():
        raise ValueError(f'translation must be finite with shape (*, 3), got {t.tolist()}')
    R = matrix_from_quaternion(q_xyzw)
    T = torch.zeros(*R.shape[:-2], 4, 4, dtype=torch.float64)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T
