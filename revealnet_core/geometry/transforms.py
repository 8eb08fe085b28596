"""Rigid transforms as 4 x 4 matrices ``T_a_b`` mapping frame-b points into frame a."""

import numpy as np
import torch

# The one tolerance of every rigid-transform check (fusion, keyframes, the node's poses):
# element-wise |R R^T - I| and |last row - (0, 0, 0, 1)|. 1e-3 admits poses stored in float32 or
# built from float32 quaternions (errors ~1e-7) and rejects a scale error of 0.05 % or more.
RIGID_ATOL = 1e-3

_BOTTOM_ROW = np.array([0.0, 0.0, 0.0, 1.0])
_EYE3 = np.eye(3)


def rigid_error(T) -> str | None:
    """
    Why ``T`` (``(*, 4, 4)``, numpy or torch) is not a rigid transform, or None when it is.

    Checks the shape, finiteness, the last row ``0 0 0 1`` and an orthonormal rotation block with
    determinant +1, all within :data:`RIGID_ATOL`.
    """
    if isinstance(T, torch.Tensor):
        T = T.detach().cpu().double().numpy()
    try:
        T = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError):
        return f'T must be a numeric array, got {type(T).__name__}'
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        return f'T must have shape (*, 4, 4), got {T.shape}'
    if not np.isfinite(T).all():
        return 'T contains NaN or inf'
    if (np.abs(T[..., 3, :] - _BOTTOM_ROW) > RIGID_ATOL).any():
        return f'T last row must be [0, 0, 0, 1], got {T[..., 3, :].tolist()}'
    R = T[..., :3, :3]
    if (np.abs(R @ np.swapaxes(R, -1, -2) - _EYE3) > RIGID_ATOL).any():
        return 'T rotation block is not orthonormal (T is not rigid)'
    if (np.linalg.det(R) <= 0).any():
        return 'T rotation block has determinant <= 0 (a reflection, not rigid)'
    return None


def is_rigid(T) -> bool:
    """True when ``T`` is a finite rigid transform (see :func:`rigid_error`)."""
    return rigid_error(T) is None


def check_rigid(T):
    """Raise ValueError with the reason when ``T`` is not rigid (:func:`rigid_error`); return T."""
    reason = rigid_error(T)
    if reason is not None:
        raise ValueError(reason)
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
