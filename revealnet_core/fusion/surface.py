"""
The observed surface of a fused volume as voxels: where the sensor saw something.

A fused TSDF is projective (distance along the ray, in voxels), so on a surface seen at a
grazing angle a voxel the surface passes through can hold ``|tsdf|`` well above one voxel, and
a plain band ``|tsdf| < 1`` misses it. :func:`observed_surface` adds every voxel whose linearly
interpolated zero crossing towards a known 6-neighbour of the opposite sign lies in its own half
of the step; that ratio does not depend on the projective scale.
"""

import numpy as np


def observed_surface(tsdf_vox: np.ndarray, known: np.ndarray, band_vox: float = 1.0) -> np.ndarray:
    """
    ``(X, Y, Z)`` bool: known voxels with ``|tsdf| < band_vox``, or through which the zero
    crossing to a known, opposite-signed 6-neighbour passes (``d / (d - d_n) <= 0.5``).

    Args:
        tsdf_vox: ``(X, Y, Z)`` truncated signed distance in voxels (any value where unknown).
        known: ``(X, Y, Z)`` bool, voxels observed at least once.
        band_vox: half-width of the band around the surface, in voxels.
    """
    tsdf = np.asarray(tsdf_vox, dtype=np.float32)
    known = np.asarray(known, dtype=bool)
    if tsdf.ndim != 3 or tsdf.shape != known.shape:
        raise ValueError(
            f'tsdf_vox and known must be the same (X, Y, Z), got {tsdf.shape} and {known.shape}'
        )
    surface = known & (np.abs(tsdf) < band_vox)
    for axis in range(3):
        n = tsdf.shape[axis]
        if n < 2:
            continue
        a = [slice(None)] * 3
        b = [slice(None)] * 3
        a[axis], b[axis] = slice(0, n - 1), slice(1, n)
        a, b = tuple(a), tuple(b)
        d_a, d_b = tsdf[a], tsdf[b]
        crossing = known[a] & known[b] & (np.sign(d_a) != np.sign(d_b))
        step = np.where(crossing, d_a - d_b, 1.0)  # != 0 wherever crossing
        t = d_a / step  # crossing at a + t (b - a)
        surface[a] |= crossing & (t <= 0.5)
        surface[b] |= crossing & (t >= 0.5)
    return surface
