"""
Regular voxel grids.

A grid is ``(origin_m, voxel_size_m, dims)``. Index ``i = (x, y, z)`` has its voxel centre at
``origin_m + (i + 0.5) * voxel_size_m`` (world frame, metres, z up).
"""

from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class Grid:
    """An axis-aligned dense grid in the world frame."""

    origin_m: tuple[float, float, float]  # world position of the corner of voxel (0, 0, 0)
    voxel_size_m: float
    dims: tuple[int, int, int]  # (X, Y, Z) voxels

    def __post_init__(self):
        if self.voxel_size_m <= 0:
            raise ValueError(f'voxel_size_m must be positive, got {self.voxel_size_m}')
        if len(self.dims) != 3 or min(self.dims) < 0:
            raise ValueError(f'dims must be three non-negative ints, got {self.dims}')

    @property
    def max_m(self) -> np.ndarray:
        """World position of the far corner of the grid."""
        return np.asarray(self.origin_m) + np.asarray(self.dims) * self.voxel_size_m

    def centers(self, device: torch.device | str = 'cpu') -> torch.Tensor:
        """Voxel centres ``(X, Y, Z, 3)`` float32, metres."""
        return voxel_centers(self.dims, self.origin_m, self.voxel_size_m, device)


def world_to_voxel(points_m: torch.Tensor, origin_m, voxel_size_m: float) -> torch.Tensor:
    """Continuous voxel coordinates ``(*, 3)`` whose integer part is the index of the voxel."""
    origin = torch.as_tensor(origin_m, dtype=points_m.dtype, device=points_m.device)
    return (points_m - origin) / voxel_size_m


def voxel_to_world(index: torch.Tensor, origin_m, voxel_size_m: float) -> torch.Tensor:
    """World position ``(*, 3)`` of voxel centres for integer (or continuous) indices."""
    index = index.to(torch.float32) if not index.is_floating_point() else index
    origin = torch.as_tensor(origin_m, dtype=index.dtype, device=index.device)
    return origin + (index + 0.5) * voxel_size_m


def voxel_centers(
    dims, origin_m, voxel_size_m: float, device: torch.device | str = 'cpu'
) -> torch.Tensor:
    """Voxel centres ``(X, Y, Z, 3)`` float32 of a grid, metres."""
    axes = [torch.arange(int(n), device=device, dtype=torch.float32) for n in dims]
    idx = torch.stack(torch.meshgrid(*axes, indexing='ij'), dim=-1)
    return voxel_to_world(idx, origin_m, voxel_size_m)
