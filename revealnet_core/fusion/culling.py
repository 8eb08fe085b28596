"""
Conservative per-frame culling of voxel blocks for projective TSDF fusion.

A frame can only update voxel centres that lie in front of the near plane, project to a pixel of
the image (nearest pixel, centres at integer coordinates) and lie no farther than that pixel's
depth plus the truncation distance. ``select_blocks`` keeps every block of ``B^3`` voxels whose
bounding sphere (around its voxel centres) may contain such a voxel: inside the four side planes
through the image's outer pixel edges, beyond the near plane, and not beyond the largest depth
(plus truncation) of the image tiles its sphere can project to. Culling is conservative only:
the exact per-voxel test still runs on the kept blocks, so results do not depend on it.

The loops are compiled with numba (host code for both the CPU and the CUDA fusion paths).
"""

import math

import numpy as np

from revealnet_core.fusion.jit import njit

TILE_PX = 16  # depth-image tiles whose maxima bound the depth range of a block


@njit()
def pyramid_levels(n_tiles_max: int) -> int:
    """Number of levels ``tile_max_pyramid`` builds for an image of ``n_tiles_max`` tiles."""
    levels, radius = 1, 0
    while radius < n_tiles_max - 1:
        levels += 1
        radius = 2 * radius + 1
    return levels


@njit()
def tile_max_pyramid(tile_max: np.ndarray) -> np.ndarray:
    """
    Maxima of ``tile_max`` over square tile windows of growing radius.

    Args:
        tile_max: (ty, tx) float64 largest valid depth per tile, -inf for tiles without one.

    Returns:
        (L, ty, tx) float64; level ``k`` holds the maximum over the tiles within Chebyshev
        distance ``2^k - 1`` of each tile. The last level is the global maximum everywhere.
    """
    ty, tx = tile_max.shape
    n_levels = pyramid_levels(max(ty, tx))
    out = np.empty((n_levels, ty, tx), dtype=np.float64)
    out[0] = tile_max
    rows = np.empty((ty, tx), dtype=np.float64)
    radius = 0
    for level in range(1, n_levels):
        s = radius + 1  # windows at -s, 0, +s of radius R cover radius 2R + 1
        a = out[level - 1]
        for i in range(ty):
            for j in range(tx):
                m = a[i, j]
                if i >= s and a[i - s, j] > m:
                    m = a[i - s, j]
                if i + s < ty and a[i + s, j] > m:
                    m = a[i + s, j]
                rows[i, j] = m
        b = out[level]
        for i in range(ty):
            for j in range(tx):
                m = rows[i, j]
                if j >= s and rows[i, j - s] > m:
                    m = rows[i, j - s]
                if j + s < tx and rows[i, j + s] > m:
                    m = rows[i, j + s]
                b[i, j] = m
        radius = 2 * radius + 1
    return out


@njit()
def select_blocks(
    b_lo: np.ndarray,
    b_hi: np.ndarray,
    center0_m: np.ndarray,
    step_m: float,
    radius_m: float,
    R: np.ndarray,
    t: np.ndarray,
    K: np.ndarray,
    height: int,
    width: int,
    min_depth_m: float,
    truncation_m: float,
    pyramid: np.ndarray,
) -> np.ndarray:
    """
    The blocks of the index box ``[b_lo, b_hi)`` a frame may update.

    Args:
        b_lo, b_hi: (3,) int64 block index box.
        center0_m: (3,) world centre of block index (0, 0, 0); block ``b`` is centred at
            ``center0_m + b * step_m``.
        step_m: block edge (B voxels), metres.
        radius_m: radius of a sphere around each centre holding all its voxel centres.
        R, t: camera-to-world rotation (3, 3) and translation (3,), optical frame.
        K: (3, 3) intrinsics; height, width: image size in pixels.
        min_depth_m, truncation_m: the fusion's near plane and truncation distance.
        pyramid: (L, ty, tx) from ``tile_max_pyramid`` of the frame's valid-depth tile maxima.

    Returns:
        (nb, 3) int64 block indices, x slowest (a superset of the blocks holding updated voxels).
    """
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    r = radius_m
    # Side planes through the outer pixel edges u = -0.5, u = W - 0.5, v = -0.5, v = H - 0.5:
    # a x + c z >= -r |(a, c)| keeps spheres reaching the inner side.
    a_l, c_l = fx, cx + 0.5
    a_r, c_r = -fx, width - 0.5 - cx
    a_t, c_t = fy, cy + 0.5
    a_b, c_b = -fy, height - 0.5 - cy
    n_l, n_r = math.hypot(a_l, c_l), math.hypot(a_r, c_r)
    n_t, n_b = math.hypot(a_t, c_t), math.hypot(a_b, c_b)
    n_levels, ty, tx = pyramid.shape
    nx, ny, nz = b_hi[0] - b_lo[0], b_hi[1] - b_lo[1], b_hi[2] - b_lo[2]
    out = np.empty((max(nx * ny * nz, 0), 3), dtype=np.int64)
    n = 0
    for bx in range(b_lo[0], b_hi[0]):
        for by in range(b_lo[1], b_hi[1]):
            for bz in range(b_lo[2], b_hi[2]):
                # Camera coordinates of the block centre: R^T (centre - t).
                wx = center0_m[0] + bx * step_m - t[0]
                wy = center0_m[1] + by * step_m - t[1]
                wz = center0_m[2] + bz * step_m - t[2]
                x = R[0, 0] * wx + R[1, 0] * wy + R[2, 0] * wz
                y = R[0, 1] * wx + R[1, 1] * wy + R[2, 1] * wz
                z = R[0, 2] * wx + R[1, 2] * wy + R[2, 2] * wz
                if not z + r > min_depth_m:
                    continue
                if (
                    a_l * x + c_l * z < -r * n_l
                    or a_r * x + c_r * z < -r * n_r
                    or a_t * y + c_t * z < -r * n_t
                    or a_b * y + c_b * z < -r * n_b
                ):
                    continue
                near = z - r
                if near > 1e-3:
                    # A point q within r of centre p (z_q >= near > 0) projects within
                    # f r (1 + |x_p / z_p|) / near of p's projection; +1 pixel for rounding.
                    rho = max(fx * (1 + abs(x / z)), fy * (1 + abs(y / z))) * r / near + 1.0
                    level = int(math.ceil(math.log2(math.ceil(rho / TILE_PX) + 1)))
                    level = min(level, n_levels - 1)
                    # Tile of the nearest pixel to the centre's projection, clamped (floats
                    # until clamped: far off-image projections would overflow integers).
                    u = np.floor((fx * x / z + cx + 0.5) / TILE_PX)
                    v = np.floor((fy * y / z + cy + 0.5) / TILE_PX)
                    tu = int(min(max(u, 0.0), tx - 1.0))
                    tv = int(min(max(v, 0.0), ty - 1.0))
                else:  # the sphere reaches the camera plane
                    level, tu, tv = n_levels - 1, 0, 0
                if near > pyramid[level, tv, tu] + truncation_m:
                    continue
                out[n, 0], out[n, 1], out[n, 2] = bx, by, bz
                n += 1
    return out[:n]


@njit()
def frustum_box(
    tile_max: np.ndarray,
    K: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    height: int,
    width: int,
    truncation_m: float,
    voxel_size_m: float,
) -> np.ndarray:
    """
    Lattice box holding every voxel centre a frame may update.

    Each image tile with valid depth contributes the pyramid from the camera centre to its
    largest depth plus the truncation through its corner rays (outer pixel edges); the box
    bounds their union.

    Args:
        tile_max: (ty, tx) float64 largest valid depth per TILE_PX tile, -inf where none.
        K: (3, 3) intrinsics; R, t: camera-to-world rotation and translation (optical frame).

    Returns:
        (2, 3) int64 ``[lo, hi)`` of lattice indices (voxel ``g`` centred at
        ``(g + 0.5) * voxel_size_m``), or (0, 3) when no tile holds valid depth.
    """
    ty, tx = tile_max.shape
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    lo = t.copy()  # the apex: the camera centre
    hi = t.copy()
    found = False
    for i in range(ty):
        y0 = (i * TILE_PX - 0.5 - cy) / fy
        y1 = (min((i + 1) * TILE_PX, height) - 0.5 - cy) / fy
        for j in range(tx):
            if tile_max[i, j] == -np.inf:
                continue
            found = True
            z = tile_max[i, j] + truncation_m
            x0 = (j * TILE_PX - 0.5 - cx) / fx
            x1 = (min((j + 1) * TILE_PX, width) - 0.5 - cx) / fx
            for xr in (x0, x1):
                for yr in (y0, y1):
                    for a in range(3):
                        w = R[a, 0] * xr * z + R[a, 1] * yr * z + R[a, 2] * z + t[a]
                        lo[a] = min(lo[a], w)
                        hi[a] = max(hi[a], w)
    if not found:
        return np.zeros((0, 3), dtype=np.int64)
    box = np.empty((2, 3), dtype=np.int64)
    for a in range(3):
        box[0, a] = int(np.floor(lo[a] / voxel_size_m - 0.5 - 1e-4))
        box[1, a] = int(np.floor(hi[a] / voxel_size_m - 0.5 + 1e-4)) + 1
    return box
