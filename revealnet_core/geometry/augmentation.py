"""
The 8 symmetries of the square about z (gravity) on a voxel grid: an optional flip of x followed
by quarter turns about z, applied to voxel arrays, boxes and colour keyframes.

Training crops are augmented with them (:mod:`revealnet_core.data.crops`) and test-time
augmentation runs the network on them (:mod:`revealnet_core.inference.tta`). The
augmented world is ``p' = A p`` with ``A`` the same motion in metres about the grid, whose origin
is kept; a keyframe pose becomes ``A @ T_world_cam``. A flip is a reflection, so its cameras are
also mirrored (``A @ T_world_cam @ diag(-1, 1, 1, 1)``), which keeps poses rigid; their images and
depths are flipped left-right and ``cx' = W - 1 - cx``. Every augmented voxel then projects to the
pixel showing the same surface as before.
"""

import numpy as np

from revealnet_core.geometry.grid import Grid
from revealnet_core.objects import Keyframes

# (flip_x, quarter turns): all 8 symmetries.
AUGMENTATIONS = (
    (False, 0),
    (True, 0),
    (False, 2),
    (True, 2),
    (False, 1),
    (True, 1),
    (False, 3),
    (True, 3),
)

# The valid numbers of test-time augmentation passes: a pass count n runs the first n of
# AUGMENTATIONS, each rotation it uses both plain and flipped (n > 1).
AUGMENTATION_COUNTS = (1, 2, 4, 8)


def augmentation_matrix_vox(dims, flip_x: bool, quarter_turns: int) -> tuple[np.ndarray, tuple]:
    """
    The augmentation as a 4x4 map of continuous crop voxel coordinates (voxel ``i`` spans
    ``[i, i + 1)``): optional ``x -> X - x``, then ``quarter_turns`` times
    ``(x, y) -> (Y - y, x)``.

    Returns:
        ``M`` ``(4, 4)`` and the augmented dims.
    """
    X, Y, Z = (int(d) for d in dims)
    M = np.eye(4)
    if flip_x:
        F = np.eye(4)
        F[0, 0], F[0, 3] = -1.0, X
        M = F @ M
    for _ in range(int(quarter_turns) % 4):
        Rq = np.array([[0.0, -1, 0, Y], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
        M = Rq @ M
        X, Y = Y, X
    return M, (X, Y, Z)


def augment_array(array: np.ndarray, flip_x: bool, quarter_turns: int) -> np.ndarray:
    """Apply the augmentation to the last three (x, y, z) axes of ``array``."""
    x_axis, y_axis = array.ndim - 3, array.ndim - 2
    if flip_x:
        array = np.flip(array, axis=x_axis)
    # np.rot90 over (x, y): new[i, j] = old[j, Y - 1 - i], i.e. (x, y) -> (Y - y, x).
    array = np.rot90(array, k=int(quarter_turns) % 4, axes=(x_axis, y_axis))
    return np.ascontiguousarray(array)


def augment_boxes(boxes_vox: np.ndarray, M: np.ndarray) -> np.ndarray:
    """Map ``(N, 6)`` axis-aligned boxes through ``M`` (axis permutations and flips only)."""
    boxes_vox = np.asarray(boxes_vox, np.float64).reshape(-1, 6)
    a = boxes_vox[:, :3] @ M[:3, :3].T + M[:3, 3]
    b = boxes_vox[:, 3:] @ M[:3, :3].T + M[:3, 3]
    return np.concatenate([np.minimum(a, b), np.maximum(a, b)], axis=1)


def world_matrix(M_vox: np.ndarray, grid: Grid) -> np.ndarray:
    """The augmentation in metres (``p' = A p``) for a crop on ``grid`` that keeps its origin."""
    o = np.asarray(grid.origin_m, np.float64)
    v = grid.voxel_size_m
    R = M_vox[:3, :3]
    A = np.eye(4)
    A[:3, :3] = R
    A[:3, 3] = o + v * M_vox[:3, 3] - R @ o
    return A


def augment_cameras(
    K: np.ndarray, T_world_cam: np.ndarray, width: int, A: np.ndarray
) -> tuple[np.ndarray, np.ndarray, bool]:
    """
    Move ``(V, 3, 3)`` intrinsics and ``(V, 4, 4)`` camera-to-world poses into the augmented
    world ``p' = A p``.

    Returns:
        ``(K', T', mirrored)``; when ``mirrored`` (``A`` is a reflection) the cameras are
        mirrored too and their images of ``width`` pixels must be flipped left-right.
    """
    T = np.einsum('ij,vjk->vik', A, T_world_cam)
    K = np.array(K, dtype=np.float32)
    mirrored = bool(np.linalg.det(A[:3, :3]) < 0)
    if mirrored:
        T = T @ np.diag([-1.0, 1.0, 1.0, 1.0])
        K[:, 0, 2] = (width - 1) - K[:, 0, 2]
    return K, T, mirrored


def augment_keyframes(keyframes: Keyframes, A: np.ndarray) -> Keyframes:
    """Move keyframe poses into the augmented world ``p' = A p`` (mirroring them if needed)."""
    images, depths = keyframes.images, keyframes.depths_m
    K, T, mirrored = augment_cameras(keyframes.K, keyframes.T_world_cam, images.shape[2], A)
    if mirrored:
        images = images[:, :, ::-1]
        depths = depths[:, :, ::-1]
    return Keyframes(np.ascontiguousarray(images), np.ascontiguousarray(depths), K, T)


def unaugment_array(array: np.ndarray, flip_x: bool, quarter_turns: int) -> np.ndarray:
    """The inverse of :func:`augment_array` over the last three (x, y, z) axes."""
    x_axis, y_axis = array.ndim - 3, array.ndim - 2
    array = np.rot90(array, k=-(int(quarter_turns) % 4), axes=(x_axis, y_axis))
    if flip_x:
        array = np.flip(array, axis=x_axis)
    return np.ascontiguousarray(array)
