"""
Conservative per-frame culling of voxel blocks for projective TSDF fusion.

A frame can only update voxel centres that lie in front of the near plane, project to a pixel of
the image (nearest pixel, centres at integer coordinates) and lie no farther than that pixel's
depth plus the truncation distance. ``select_blocks`` keeps every block of ``B^3`` voxels whose
bounding sphere (around its voxel centres) may contain such a voxel: inside the four side planes
through the image's outer pixel edges, beyond the near plane, and not beyond the largest depth
(plus truncation) of the image tiles its sphere can project to. Culling is conservative only:
the exact per-voxel test still runs on the kept blocks, so results do not depend on it.
"""

import math

import numpy as np

TILE_PX = 16        # depth-image tiles whose maxima bound the depth range of a block


def tile_max_pyramid(tile_max: np.ndarray) -> np.ndarray:
    """
    Maxima of ``tile_max`` over square tile windows of growing radius.

    Args:
        tile_max: (ty, tx) float64 largest valid depth per tile, -inf for tiles without one.

    Returns:
        (L, ty, tx) float64; level ``k`` holds the maximum over the tiles within Chebyshev
        distance ``2^k - 1`` of each tile. The last level is the global maximum everywhere.
    """
    levels = [tile_max]
    radius = 0
    while radius < max(tile_max.shape) - 1:
        shift = radius + 1                       # windows at -s, 0, +s of radius R: 2R + 1
        a = levels[-1]
        for axis in (0, 1):
            b = a.copy()
            n = a.shape[axis]
            if shift < n:
                lo = [slice(None)] * 2
                hi = [slice(None)] * 2
                lo[axis], hi[axis] = slice(0, n - shift), slice(shift, n)
                np.maximum(b[tuple(lo)], a[tuple(hi)], out=b[tuple(lo)])
                np.maximum(b[tuple(hi)], a[tuple(lo)], out=b[tuple(hi)])
            a = b
        levels.append(a)
        radius = 2 * radius + 1
    return np.stack(levels)


def select_blocks(cam_center_m: np.ndarray, radius_m: float, K: np.ndarray, height: int,
                  width: int, min_depth_m: float, truncation_m: float,
                  pyramid: np.ndarray) -> np.ndarray:
    """
    Mask of the blocks a frame may update.

    Args:
        cam_center_m: (N, 3) float64 block centres in the camera optical frame.
        radius_m: radius of a sphere around each centre holding all its voxel centres.
        K: (3, 3) intrinsics; height, width: image size in pixels.
        min_depth_m, truncation_m: the fusion's near plane and truncation distance.
        pyramid: (L, ty, tx) from ``tile_max_pyramid`` of the frame's valid-depth tile maxima.

    Returns:
        (N,) bool, True for blocks to process (a superset of those holding updated voxels).
    """
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    x, y, z = cam_center_m[:, 0], cam_center_m[:, 1], cam_center_m[:, 2]
    r = radius_m
    keep = z + r > min_depth_m
    # Side planes through the outer pixel edges u = -0.5, u = W - 0.5, v = -0.5, v = H - 0.5.
    for a, c in ((fx, cx + 0.5), (-fx, width - 0.5 - cx)):
        keep &= (a * x + c * z) >= -r * math.hypot(a, c)
    for a, c in ((fy, cy + 0.5), (-fy, height - 0.5 - cy)):
        keep &= (a * y + c * z) >= -r * math.hypot(a, c)
    idx = np.flatnonzero(keep)
    x, y, z = x[idx], y[idx], z[idx]
    near = z - r
    n_levels, ty, tx = pyramid.shape
    # Footprint radius in pixels: a point q within r of centre p (z_q >= near > 0) projects
    # within f r (1 + |x_p / z_p|) / near of p's projection; +1 pixel for nearest rounding.
    bounded = near > 1e-3
    safe_near = np.where(bounded, near, 1.0)
    safe_z = np.where(bounded, z, 1.0)
    rho = np.maximum(fx * (1 + np.abs(x / safe_z)), fy * (1 + np.abs(y / safe_z))) * r
    rho = rho / safe_near + 1.0
    radius_tiles = np.ceil(rho / TILE_PX)
    level = np.ceil(np.log2(radius_tiles + 1)).astype(np.int64)
    level = np.where(bounded, np.minimum(level, n_levels - 1), n_levels - 1)
    u = np.floor(fx * x / safe_z + cx + 0.5)
    v = np.floor(fy * y / safe_z + cy + 0.5)
    tu = np.clip(np.floor_divide(np.nan_to_num(u), TILE_PX), 0, tx - 1).astype(np.int64)
    tv = np.clip(np.floor_divide(np.nan_to_num(v), TILE_PX), 0, ty - 1).astype(np.int64)
    far = pyramid[level, tv, tu]
    ok = near <= far + truncation_m
    keep[idx[~ok]] = False
    return keep
