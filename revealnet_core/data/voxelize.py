"""
Ground-truth voxelisation of triangle meshes on the global voxel lattice.

A voxel is occupied when the mesh surface passes through it. The surface is sampled on a
barycentric lattice per triangle with a spacing of at most ``voxel_size_m / 3`` along every edge,
and each sample marks the voxel that contains it, so every voxel that holds more than a sliver of
the surface is found (a sliver thinner than the spacing may be missed). ``filled=True`` also marks
the voxels enclosed by the surface (solid interiors; open shapes such as bins stay hollow).
"""

import numpy as np
from scipy import ndimage


def surface_points(vertices: np.ndarray, faces: np.ndarray, spacing_m: float) -> np.ndarray:
    """
    Deterministic dense samples of a triangle mesh surface.

    Args:
        vertices: ``(V, 3)`` metres.
        faces: ``(F, 3)`` int vertex indices.
        spacing_m: the largest distance between neighbouring samples along a triangle edge.

    Returns:
        ``(N, 3)`` float64 points on the surface (every vertex included).
    """
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f'vertices must have shape (V, 3), got {vertices.shape}')
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f'faces must have shape (F, 3), got {faces.shape}')
    if spacing_m <= 0:
        raise ValueError(f'spacing_m must be positive, got {spacing_m}')
    if len(faces) == 0:
        return np.zeros((0, 3))
    tri = vertices[faces]  # (F, 3, 3)
    edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=-1).max(axis=1)
    steps = np.maximum(1, np.ceil(edges / spacing_m).astype(np.int64))  # (F,)
    out = []
    for n in np.unique(steps):
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing='ij')
        keep = i + j <= n
        a = i[keep] / n
        b = j[keep] / n
        bary = np.stack([1 - a - b, a, b], axis=1)  # (M, 3)
        t = tri[steps == n]  # (T, 3, 3)
        out.append(np.einsum('mk,tkd->tmd', bary, t).reshape(-1, 3))
    return np.concatenate(out)


def voxelize_mesh(
    vertices: np.ndarray, faces: np.ndarray, voxel_size_m: float, filled: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """
    Occupancy of a mesh on the lattice of ``voxel_size_m``.

    Returns:
        ``lattice_offset`` ``(3,)`` int64: the global lattice index of the mask's voxel (0, 0, 0),
        i.e. its corner is at ``lattice_offset * voxel_size_m``; ``mask`` ``(dx, dy, dz)`` bool,
        tight around the occupied voxels.
    """
    if voxel_size_m <= 0:
        raise ValueError(f'voxel_size_m must be positive, got {voxel_size_m}')
    points = surface_points(vertices, faces, voxel_size_m / 3.0)
    if len(points) == 0:
        return np.zeros(3, np.int64), np.zeros((0, 0, 0), bool)
    idx = np.floor(points / voxel_size_m).astype(np.int64)
    lo = idx.min(axis=0)
    idx -= lo
    dims = idx.max(axis=0) + 1
    mask = np.zeros(tuple(dims), bool)
    mask[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    if filled:
        padded = np.pad(mask, 1)
        mask = ndimage.binary_fill_holes(padded)[1:-1, 1:-1, 1:-1]
    return lo, mask


def lattice_offset(origin_m, voxel_size_m: float) -> np.ndarray:
    """Global lattice index ``(3,)`` int64 of a lattice-aligned grid origin."""
    o = np.asarray(origin_m, np.float64) / voxel_size_m
    r = np.round(o)
    if np.abs(o - r).max() > 1e-4:
        raise ValueError(
            f'origin_m {list(origin_m)} is not on the lattice of voxel size {voxel_size_m}'
        )
    return r.astype(np.int64)
