"""
3D RoI pooling: boxes in input voxels -> fixed ``(C, S, S, S)`` features.

Each of the ``S^3`` bins of a box is sampled at ``samples^3`` regularly spaced points by
trilinear interpolation of the stride-``s`` feature map (``grid_sample``, so the feature cell
``j`` covers input voxels ``[s j, s (j + 1))``), and the samples of a bin are max-pooled: a
vectorised 3D version of RoIAlign followed by max pooling.
"""

import torch
import torch.nn.functional as F


def roi_pool_3d(
    feature: torch.Tensor,
    boxes_vox: torch.Tensor,
    stride: int,
    output_size: int = 4,
    samples: int = 2,
) -> torch.Tensor:
    """
    Pool a feature map over boxes.

    Args:
        feature: ``(1, C, X, Y, Z)`` feature map of stride ``stride`` (border values extend it).
        boxes_vox: ``(N, 6)`` boxes in input-voxel coordinates ``(min_xyz, max_xyz)``.
        stride: input voxels per feature cell.
        output_size: S, bins per axis.
        samples: sample points per bin and axis.

    Returns:
        ``(N, C, S, S, S)`` pooled features (zeros for N = 0).
    """
    if feature.ndim != 5 or feature.shape[0] != 1:
        raise ValueError(f'feature must be (1, C, X, Y, Z), got {tuple(feature.shape)}')
    if boxes_vox.ndim != 2 or boxes_vox.shape[1] != 6:
        raise ValueError(f'boxes_vox must be (N, 6), got {tuple(boxes_vox.shape)}')
    N, C = boxes_vox.shape[0], feature.shape[1]
    S = output_size * samples
    if N == 0:
        return feature.new_zeros(0, C, output_size, output_size, output_size)
    t = (torch.arange(S, device=feature.device, dtype=feature.dtype) + 0.5) / S  # (S,)
    lo, hi = boxes_vox[:, :3].to(feature.dtype), boxes_vox[:, 3:].to(feature.dtype)
    pts = lo[:, None, :] + (hi - lo)[:, None, :] * t[None, :, None]  # (N, S, 3)
    dims = torch.as_tensor(feature.shape[2:], device=feature.device, dtype=feature.dtype)
    norm = pts / (stride * dims) * 2 - 1  # (N, S, 3)
    gx = norm[:, :, None, None, 0].expand(N, S, S, S)
    gy = norm[:, None, :, None, 1].expand(N, S, S, S)
    gz = norm[:, None, None, :, 2].expand(N, S, S, S)
    # grid_sample's last axis is (W, H, D) = (z, y, x) for a (D, H, W) = (X, Y, Z) volume.
    grid = torch.stack([gz, gy, gx], dim=-1).reshape(1, N * S, S, S, 3)
    sampled = F.grid_sample(
        feature, grid, mode='bilinear', padding_mode='border', align_corners=False
    )  # (1, C, N S, S, S)
    sampled = sampled.reshape(C, N, S, S, S).transpose(0, 1)  # (N, C, S, S, S)
    return F.max_pool3d(sampled, kernel_size=samples)
