"""
The network's input encoding, the one definition that training, evaluation and inference share.

Channel 0 is the TSDF in voxel units clipped to ``[-TSDF_CLIP_VOX, TSDF_CLIP_VOX]``, with
``-TSDF_CLIP_VOX`` where the voxel was never observed; channel 1 is the known flag (1 observed,
0 not). Both are float32, shape ``(2, X, Y, Z)``.
"""

import numpy as np

TSDF_CLIP_VOX = 3.0  # the fusion's default truncation (3 voxels), as in the paper


def scene_arrays(tsdf_vox: np.ndarray, known: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(tsdf_vox float32, known bool)``, both ``(X, Y, Z)``; ValueError when they are not."""
    tsdf_vox = np.asarray(tsdf_vox, dtype=np.float32)
    known = np.asarray(known, dtype=bool)
    if tsdf_vox.ndim != 3 or tsdf_vox.shape != known.shape:
        raise ValueError(
            f'tsdf_vox and known must be the same (X, Y, Z), got {tsdf_vox.shape} '
            f'and {known.shape}'
        )
    return tsdf_vox, known


def network_input(tsdf_vox: np.ndarray, known: np.ndarray) -> np.ndarray:
    """``(2, X, Y, Z)`` float32 from a TSDF ``(X, Y, Z)`` in voxel units and its known flags."""
    tsdf_vox, known = scene_arrays(tsdf_vox, known)
    tsdf = np.where(known, np.clip(tsdf_vox, -TSDF_CLIP_VOX, TSDF_CLIP_VOX), -TSDF_CLIP_VOX)
    return np.stack([tsdf, known.astype(np.float32)]).astype(np.float32)
