"""
Pinhole camera model in the optical frame (x right, y down, z forward), metres.

Pixel ``(u, v)`` is the centre of column ``u`` / row ``v`` at integer values, so
``u = fx * x / z + cx``.
"""

import torch


def check_intrinsics(K: torch.Tensor) -> torch.Tensor:
    """
    Validate intrinsics of shape ``(*, 3, 3)`` and return them as float tensor.

    Raises ValueError if the shape is wrong, an entry is not finite or a focal length is not
    positive.
    """
    K = torch.as_tensor(K)
    if K.ndim < 2 or tuple(K.shape[-2:]) != (3, 3):
        raise ValueError(f'K must have shape (*, 3, 3), got {tuple(K.shape)}')
    if not torch.isfinite(K).all():
        raise ValueError('K contains NaN or inf')
    if (K[..., 0, 0] <= 0).any() or (K[..., 1, 1] <= 0).any():
        raise ValueError(
            f'K must have positive focal lengths, got fx={K[..., 0, 0].tolist()} '
            f'fy={K[..., 1, 1].tolist()}'
        )
    return K if K.is_floating_point() else K.float()


def project(points_cam: torch.Tensor, K: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """
    Project camera-frame points to pixels.

    Args:
        points_cam: ``(*, N, 3)`` metres, optical frame.
        K: ``(*, 3, 3)`` intrinsics, broadcastable against the batch dims of ``points_cam``.

    Returns:
        ``uv`` ``(*, N, 2)`` pixel coordinates (float) and ``z`` ``(*, N)`` depth in metres.
        Points with ``z <= 0`` get ``uv = nan``.
    """
    if points_cam.shape[-1] != 3:
        raise ValueError(f'points_cam must have shape (*, N, 3), got {tuple(points_cam.shape)}')
    K = check_intrinsics(K).to(points_cam)
    z = points_cam[..., 2]
    safe_z = torch.where(z > 0, z, torch.full_like(z, float('nan')))
    fx, fy = K[..., 0, 0, None], K[..., 1, 1, None]
    cx, cy = K[..., 0, 2, None], K[..., 1, 2, None]
    u = fx * points_cam[..., 0] / safe_z + cx
    v = fy * points_cam[..., 1] / safe_z + cy
    return torch.stack([u, v], dim=-1), z


def unproject_depth(depth_m: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """
    Lift a depth image to camera-frame points.

    Args:
        depth_m: ``(*, H, W)`` metres along the optical axis.
        K: ``(*, 3, 3)``.

    Returns:
        ``(*, H, W, 3)`` points in the optical frame; invalid depth yields invalid points.
    """
    if depth_m.ndim < 2:
        raise ValueError(f'depth_m must have shape (*, H, W), got {tuple(depth_m.shape)}')
    K = check_intrinsics(K).to(depth_m)
    H, W = depth_m.shape[-2:]
    v, u = torch.meshgrid(
        torch.arange(H, device=depth_m.device, dtype=depth_m.dtype),
        torch.arange(W, device=depth_m.device, dtype=depth_m.dtype),
        indexing='ij',
    )
    fx, fy = K[..., 0, 0, None, None], K[..., 1, 1, None, None]
    cx, cy = K[..., 0, 2, None, None], K[..., 1, 2, None, None]
    x = (u - cx) / fx * depth_m
    y = (v - cy) / fy * depth_m
    return torch.stack([x, y, depth_m], dim=-1)
