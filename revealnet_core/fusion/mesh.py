"""Marching-cubes surface extraction from dense TSDF arrays."""

import numpy as np
import trimesh


def mesh_from_tsdf(
    tsdf_m: np.ndarray,
    known: np.ndarray,
    color: np.ndarray | None,
    origin_m,
    voxel_size_m: float,
    max_step: float | None = None,
) -> trimesh.Trimesh:
    """
    Triangle mesh of the zero crossing of ``tsdf_m`` between observed voxels.

    Args:
        tsdf_m: (X, Y, Z) float32 signed distance (any unit; only the sign and the linear
            interpolation matter), positive in front of surfaces.
        known: (X, Y, Z) bool, voxels observed at least once (weight > 0).
        color: optional (X, Y, Z, 3) uint8 per-voxel RGB, sampled at the nearest voxel.
        origin_m, voxel_size_m: the grid; array index ``p`` maps to ``origin + (p + 0.5) * voxel``.
        max_step: optional, in the unit of ``tsdf_m``: faces with a vertex on a lattice edge whose
            two TSDF values differ by more than this are dropped. A signed distance changes by
            about one voxel per voxel; much larger steps are the false crossings fusion leaves
            behind occluding edges and in narrow gaps, not surfaces.

    Returns:
        World-frame mesh (metres). Faces with a vertex interpolated from an unobserved voxel are
        dropped, so no surface appears at the border of the known space.
    """
    from skimage.measure import marching_cubes

    tsdf_m = np.asarray(tsdf_m, dtype=np.float32)
    known = np.asarray(known, dtype=bool)
    if tsdf_m.ndim != 3 or known.shape != tsdf_m.shape:
        raise ValueError(
            f'tsdf_m must be (X, Y, Z) and known the same shape, got {tsdf_m.shape} and '
            f'{known.shape}'
        )
    if color is not None and color.shape != tsdf_m.shape + (3,):
        raise ValueError(f'color must have shape {tsdf_m.shape + (3,)}, got {color.shape}')
    empty = trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), process=False)
    if min(tsdf_m.shape, default=0) < 2 or not known.any():
        return empty
    # Unobserved voxels get a fill value; faces touching them are removed below.
    vol = np.where(known, tsdf_m, 1.0).astype(np.float32)
    if vol.min() > 0 or vol.max() < 0:
        return empty
    try:
        verts, faces, _, _ = marching_cubes(vol, level=0.0, allow_degenerate=False)
    except (ValueError, RuntimeError):
        return empty
    # Each vertex lies on a lattice edge: both end voxels must be observed.
    lo = np.floor(verts).astype(np.int64)
    hi = np.ceil(verts).astype(np.int64)
    dims = np.asarray(tsdf_m.shape) - 1
    np.clip(lo, 0, dims, out=lo)
    np.clip(hi, 0, dims, out=hi)
    ok_vert = known[lo[:, 0], lo[:, 1], lo[:, 2]] & known[hi[:, 0], hi[:, 1], hi[:, 2]]
    if max_step is not None:
        step = np.abs(vol[lo[:, 0], lo[:, 1], lo[:, 2]] - vol[hi[:, 0], hi[:, 1], hi[:, 2]])
        ok_vert &= step <= max_step
    faces = faces[ok_vert[faces].all(axis=1)]
    used = np.unique(faces)
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    faces = remap[faces]
    verts_idx = verts[used]
    verts_m = np.asarray(origin_m, dtype=np.float64) + (verts_idx + 0.5) * voxel_size_m
    vertex_colors = None
    if color is not None:
        nearest = np.clip(np.rint(verts_idx).astype(np.int64), 0, dims)
        rgb = color[nearest[:, 0], nearest[:, 1], nearest[:, 2]]
        vertex_colors = np.concatenate([rgb, np.full((len(rgb), 1), 255, np.uint8)], axis=1)
    return trimesh.Trimesh(verts_m, faces, vertex_colors=vertex_colors, process=False)


# Crossings between voxels whose TSDF differs by more than this many voxels are dropped.
MESH_MAX_STEP_VOXELS = 2.5


def mesh_from_crop(crop) -> trimesh.Trimesh:
    """
    The fused surface of a ``VolumeCrop`` (world frame, metres; vertex colours when fused).

    The one mesher of the project (``TSDFVolume.extract_mesh``, the node's ``~/scene/mesh``, the
    replay's output bag): faces only between observed voxels, none across TSDF steps larger than
    ``MESH_MAX_STEP_VOXELS`` (false crossings behind occluding edges and in narrow gaps).
    """
    color = crop.color if crop.color.any() else None
    return mesh_from_tsdf(
        crop.tsdf_vox,
        crop.known,
        color,
        crop.grid.origin_m,
        crop.grid.voxel_size_m,
        max_step=MESH_MAX_STEP_VOXELS,
    )


def empty_mesh() -> trimesh.Trimesh:
    """A mesh without vertices or faces (an empty volume)."""
    return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), process=False)
