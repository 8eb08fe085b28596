"""
Colour stream: a small 2D CNN encoder and the differentiable back-projection of its features.

Back-projection (vectorised over all voxels and views at once): every voxel near the observed
surface (known, ``|tsdf| < surface_band_vox``) is transformed into every keyframe, projected to
the nearest pixel ``(round(u), round(v))``, and accepted when that pixel's depth is valid
(> 0) and matches the voxel's camera depth within ``depth_tolerance_vox * voxel_size_m``. The
accepted views' features (nearest feature-map cell ``(u * w // W, v * h // H)``) are max-pooled
element-wise; voxels without an accepted view get zeros.
"""

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from revealnet_core.objects import Keyframes

# Upper bound on (view, voxel) pairs processed per chunk (bounds peak memory, ~50 MB).
_MAX_PAIRS_PER_CHUNK = 2_000_000


@dataclass
class ColorViews:
    """
    Keyframes as tensors, with the grid the network input lives on.

    images: (V, 3, H, W) float32 RGB in [0, 1]; depths_m: (V, H, W) float32, 0 = invalid;
    K: (V, 3, 3) float32 at (H, W); T_world_cam: (V, 4, 4) float64 camera-to-world;
    origin_m: world corner of input voxel (0, 0, 0); voxel_size_m: metres;
    image_features: the 2D encoder's (V, C, H / 4, W / 4) fp32 output of ``images`` when
    already computed (test-time augmentation passes share it), else None.
    """

    images: torch.Tensor
    depths_m: torch.Tensor
    K: torch.Tensor
    T_world_cam: torch.Tensor
    origin_m: tuple[float, float, float]
    voxel_size_m: float
    image_features: torch.Tensor | None = None

    def __len__(self) -> int:
        return int(self.images.shape[0])

    @classmethod
    def from_keyframes(
        cls, keyframes: Keyframes, origin_m, voxel_size_m: float, device='cpu'
    ) -> 'ColorViews':
        images = torch.from_numpy(np.ascontiguousarray(keyframes.images)).to(device)
        return cls(
            images=images.permute(0, 3, 1, 2).float() / 255.0,
            depths_m=torch.from_numpy(np.ascontiguousarray(keyframes.depths_m)).float().to(device),
            K=torch.from_numpy(np.ascontiguousarray(keyframes.K)).float().to(device),
            T_world_cam=torch.from_numpy(np.ascontiguousarray(keyframes.T_world_cam))
            .double()
            .to(device),
            origin_m=tuple(float(v) for v in origin_m),
            voxel_size_m=float(voxel_size_m),
        )


class ColorEncoder(nn.Module):
    """
    2D CNN: ``(V, 3, H, W)`` RGB in [0, 1] -> ``(V, C, H / 4, W / 4)`` non-negative features.

    Two stride-2 3x3 convolutions then a 3x3 convolution, each followed by ReLU (trained from
    scratch; the paper used ENet features pretrained for segmentation, which do not exist here).
    """

    def __init__(self, hidden_channels: tuple[int, ...], out_channels: int):
        super().__init__()
        if len(hidden_channels) != 2:
            raise ValueError(f'hidden_channels must have 2 entries, got {hidden_channels}')
        c0, c1 = hidden_channels
        self.layers = nn.Sequential(
            nn.Conv2d(3, c0, 3, stride=2, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(c0, c1, 3, stride=2, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(c1, out_channels, 3, padding=1),
            nn.ReLU(inplace=True),
        )
        self.out_channels = out_channels
        self.stride = 4

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f'images must be (V, 3, H, W), got {tuple(images.shape)}')
        return self.layers((images - 0.45) / 0.25)  # (V, C, H/4, W/4)


def surface_candidates(
    tsdf_vox: torch.Tensor, known: torch.Tensor, band_vox: float
) -> torch.Tensor:
    """Voxels that can receive colour: ``(X, Y, Z)`` bool, known and ``|tsdf| < band_vox``."""
    if tsdf_vox.shape != known.shape or tsdf_vox.ndim != 3:
        raise ValueError(
            f'tsdf_vox and known must be the same (X, Y, Z), got {tuple(tsdf_vox.shape)} and '
            f'{tuple(known.shape)}'
        )
    return known.bool() & (tsdf_vox.abs() < band_vox)


def back_project(
    features: torch.Tensor,
    views: ColorViews,
    candidates: torch.Tensor,
    depth_tolerance_vox: float = 1.0,
) -> torch.Tensor:
    """
    Max-pool 2D features of all views into the voxels of a grid.

    Args:
        features: ``(V, C, h, w)`` feature maps of the views' images.
        views: the views (depth ``(V, H, W)`` and ``K`` at the image resolution, poses) and the
            grid origin / voxel size.
        candidates: ``(X, Y, Z)`` bool, the voxels to project (see :func:`surface_candidates`).
        depth_tolerance_vox: depth-consistency tolerance in voxels.

    Returns:
        ``(C, X, Y, Z)`` features (zeros where no view passes the depth test); differentiable
        with respect to ``features``.
    """
    V, C, h, w = features.shape
    if V != len(views):
        raise ValueError(f'{V} feature maps for {len(views)} views')
    if candidates.ndim != 3:
        raise ValueError(f'candidates must be (X, Y, Z), got {tuple(candidates.shape)}')
    device = features.device
    X, Y, Z = candidates.shape
    H, W = views.depths_m.shape[-2:]
    out = features.new_zeros(C, X * Y * Z)
    lin = torch.nonzero(candidates.reshape(-1), as_tuple=False)[:, 0]  # (M,)
    M = lin.numel()
    if V == 0 or M == 0:
        return out.reshape(C, X, Y, Z)
    ix = lin // (Y * Z)
    iy = (lin // Z) % Y
    iz = lin % Z
    vs = views.voxel_size_m
    origin = torch.as_tensor(views.origin_m, dtype=torch.float64, device=device)
    # Camera-frame coordinates relative to the grid origin (float32 keeps precision: the origin
    # offset is folded into the translation in float64).
    T_cam_world = torch.linalg.inv(views.T_world_cam.to(device).double())  # (V, 4, 4)
    R = T_cam_world[:, :3, :3]
    t = T_cam_world[:, :3, 3] + (R @ origin[:, None])[..., 0]  # (V, 3)
    # Projection matrices P = K [R | t] (grid-relative), so one product gives (u z, v z, z).
    K = views.K.to(device).double()
    P_rot = (K @ R).float()  # (V, 3, 3)
    P_t = (K @ t[..., None])[..., 0].float()  # (V, 3)
    centers = (torch.stack([ix, iy, iz], dim=-1).float() + 0.5) * vs  # (M, 3)
    depth_flat = views.depths_m.to(device).float().reshape(-1)
    tol_m = depth_tolerance_vox * vs
    pair_voxel, pair_cell = [], []
    chunk = max(1, _MAX_PAIRS_PER_CHUNK // V)
    for m0 in range(0, M, chunk):
        m1 = min(M, m0 + chunk)
        Mc = m1 - m0
        # (Mc, 3 V): for each voxel and view (u z, v z, z), one matrix product.
        uvz = torch.addmm(P_t.reshape(1, 3 * V), centers[m0:m1], P_rot.reshape(3 * V, 3).t())
        uvz = uvz.reshape(Mc, V, 3)
        z = uvz[..., 2]
        front = z > 1e-6
        inv_z = torch.where(front, z, torch.ones_like(z)).reciprocal_()
        ui = torch.floor(uvz[..., 0] * inv_z + 0.5)
        vi = torch.floor(uvz[..., 1] * inv_z + 0.5)
        ok = front & (ui >= 0) & (ui <= W - 1) & (vi >= 0) & (vi <= H - 1)
        flat = torch.nonzero(ok.reshape(-1), as_tuple=False)[:, 0]  # in-image pairs
        mm, view = flat // V, flat % V
        uu, vvi, zz = ui.reshape(-1)[flat].long(), vi.reshape(-1)[flat].long(), z.reshape(-1)[flat]
        d = depth_flat[(view * H + vvi) * W + uu]
        good = (d > 0) & ((zz - d).abs() <= tol_m)
        mm, uu, vvi, view = mm[good] + m0, uu[good], vvi[good], view[good]
        pair_voxel.append(mm)
        pair_cell.append((view * h + vvi * h // H) * w + uu * w // W)
    pair_voxel = torch.cat(pair_voxel)
    pair_cell = torch.cat(pair_cell)
    if pair_voxel.numel() == 0:
        return out.reshape(C, X, Y, Z)
    flat = features.permute(0, 2, 3, 1).reshape(V * h * w, C)
    gathered = flat[pair_cell]  # (P, C)
    pooled = features.new_zeros(M, C).scatter_reduce(
        0, pair_voxel[:, None].expand(-1, C), gathered, reduce='amax', include_self=False
    )
    out = out.index_copy(1, lin, pooled.t())
    return out.reshape(C, X, Y, Z)
