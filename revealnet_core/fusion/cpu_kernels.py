"""
Numba kernels of the CPU fusion path: one pass over the pixels, one over the candidate voxels.

They compute the same model as the torch path of ``TSDFVolume`` (used on CUDA; see the module
docstring of ``tsdf.py``) without its per-operation overhead: per frame the torch path runs some
fifty tensor operations over the frustum, these run two loops. Storage arrays are updated in place
(numpy views of the volume's CPU tensors).
"""

import numpy as np

from revealnet_core.fusion.jit import njit


@njit()
def clean_depth(
    depth: np.ndarray,
    min_depth_m: np.float32,
    max_depth_m: np.float32,
    tile_px: int,
    out: np.ndarray,
    tile_max: np.ndarray,
) -> None:
    """
    Valid depth, -inf elsewhere, and the largest valid depth of every image tile.

    Args:
        depth: (H, W) float32 metres; valid iff min_depth_m <= d <= max_depth_m (float32
            compare; NaN is invalid).
        out: (H, W) float32 written with the valid depth or -inf.
        tile_max: (ceil(H / tile_px), ceil(W / tile_px)) float64 written with the maxima,
            -inf for tiles without a valid pixel.
    """
    H, W = depth.shape
    tx = tile_max.shape[1]
    invalid = np.float32(-np.inf)
    for v in range(H):
        for u in range(W):
            d = depth[v, u]
            out[v, u] = d if (d >= min_depth_m and d <= max_depth_m) else invalid
    tile_max[:] = -np.inf
    for v in range(H):
        tv = v // tile_px
        for tu in range(tx):
            m = _segment_max(out[v], tu * tile_px, min(W, (tu + 1) * tile_px))
            if m > tile_max[tv, tu]:
                tile_max[tv, tu] = m


@njit(fastmath={'nnan', 'nsz', 'reassoc'})
def _segment_max(row: np.ndarray, start: int, stop: int) -> np.float32:
    """Largest of ``row[start:stop]`` (float32 without NaN; the flags let it vectorise)."""
    m = np.float32(-np.inf)
    for u in range(start, stop):
        m = max(m, row[u])
    return m


@njit()
def fuse_blocks(
    tsdf: np.ndarray,
    weight: np.ndarray,
    color: np.ndarray,
    rgb: np.ndarray,
    depth: np.ndarray,
    blocks: np.ndarray,
    block_voxels: int,
    M: np.ndarray,
    c: np.ndarray,
    min_depth_m: float,
    truncation_m: float,
    max_weight: float,
) -> tuple[int, int]:
    """
    Curless-Levoy update of the voxels of ``blocks`` from one frame.

    Args:
        tsdf, weight: (X, Y, Z) float32 storage, updated in place.
        color: (X, Y, Z, 3) uint8 storage updated where ``rgb`` is given, else (0, 0, 0, 3).
        rgb: (H, W, 3) uint8 frame colour, or (0, 0, 3) for none.
        depth: (H, W) float32 from ``clean_depth`` (-inf where invalid).
        blocks: (nb, 3) int64 block indices; block ``b`` holds storage voxels
            ``b * block_voxels + [0, block_voxels)^3`` (clipped to the storage).
        M, c: (3, 3), (3,) float64 with ``M @ l + c = (fx x + (cx + 0.5) z, fy y + (cy + 0.5) z,
            z)`` for the optical-frame centre (x, y, z) of storage voxel ``l``: the first two
            over z, floored, are the nearest pixel.
        min_depth_m, truncation_m, max_weight: as in ``TSDFConfig``.

    Returns:
        (voxels projected, voxels updated).
    """
    X, Y, Z = tsdf.shape
    H, W = depth.shape
    with_color = rgb.shape[0] > 0
    B = block_voxels
    n_proc = 0
    n_upd = 0
    for n in range(blocks.shape[0]):
        x0, y0, z0 = blocks[n, 0] * B, blocks[n, 1] * B, blocks[n, 2] * B
        for i in range(x0, min(x0 + B, X)):
            for j in range(y0, min(y0 + B, Y)):
                # The row of voxels (i, j, k), k along z: p = row + k * M[:, 2].
                rx = M[0, 0] * i + M[0, 1] * j + c[0]
                ry = M[1, 0] * i + M[1, 1] * j + c[1]
                rz = M[2, 0] * i + M[2, 1] * j + c[2]
                for k in range(z0, min(z0 + B, Z)):
                    n_proc += 1
                    z = rz + M[2, 2] * k
                    if not z > min_depth_m:
                        continue
                    uf = (rx + M[0, 2] * k) / z
                    vf = (ry + M[1, 2] * k) / z
                    if not (uf >= 0.0 and uf < W and vf >= 0.0 and vf < H):
                        continue
                    u, v = int(uf), int(vf)  # floor: both are non-negative
                    sdf = depth[v, u] - z  # -inf where the pixel is invalid
                    if sdf < -truncation_m:
                        continue
                    n_upd += 1
                    w1 = weight[i, j, k] + 1.0
                    t = tsdf[i, j, k]
                    tsdf[i, j, k] = t + (min(sdf, truncation_m) - t) / w1
                    weight[i, j, k] = min(w1, max_weight)
                    if with_color and sdf < truncation_m:  # observed near the surface
                        for ch in range(3):
                            cur = np.float32(color[i, j, k, ch])
                            new = cur + (np.float32(rgb[v, u, ch]) - cur) / w1
                            color[i, j, k, ch] = np.uint8(min(max(np.rint(new), 0.0), 255.0))
    return n_proc, n_upd


def as_array(tensor) -> np.ndarray:
    """Shared numpy view of a contiguous CPU tensor (the kernels write through it)."""
    array = tensor.numpy()
    if not array.flags.c_contiguous:
        raise ValueError('TSDF storage must be contiguous')
    return array
