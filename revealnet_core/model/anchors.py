"""
Anchor sizes: k-means over the sizes of training boxes, split into small and large anchors.

Sizes are ``(dx, dy, dz)`` in voxels (x, y, z order, z up). The clustering uses the ``1 - IoU``
distance between boxes sharing a centre (the YOLO rule), with k-means++ seeding. An anchor is
'large' (predicted from F3) when any axis exceeds ``large_anchor_m`` (paper: 1.125 m).
"""

import json
import os

import numpy as np

# Paper appendix, ScanNet anchors (voxels), permuted to (x, y, z) with z up: the paper's tables
# list (x, height, y)-ordered sizes of its (96, 48, 96) crops.
DEFAULT_ANCHORS_VOX = np.array(
    [
        [9, 9, 10],
        [17, 17, 21],
        [12, 13, 19],
        [16, 15, 12],
        [47, 23, 20],
        [23, 47, 20],
        [16, 30, 18],
        [17, 17, 38],
        [30, 16, 18],
    ],
    dtype=np.float32,
)


def _centered_iou(sizes: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """IoU ``(N, K)`` of boxes with sizes ``(N, 3)`` and ``(K, 3)`` sharing one centre."""
    inter = np.minimum(sizes[:, None, :], centers[None, :, :]).prod(-1)
    union = sizes.prod(-1)[:, None] + centers.prod(-1)[None, :] - inter
    return inter / np.maximum(union, 1e-12)


def kmeans_anchors(
    sizes_vox: np.ndarray, k: int = 9, seed: int = 0, iterations: int = 100
) -> np.ndarray:
    """
    Cluster box sizes into ``k`` anchors.

    Args:
        sizes_vox: ``(N, 3)`` positive box sizes in voxels, N >= k.
        k: number of anchors.
        seed: seed of the k-means++ initialisation.
        iterations: at most this many Lloyd iterations (stops when assignments settle).

    Returns:
        ``(k, 3)`` float32 anchor sizes (cluster means), sorted by volume.
    """
    sizes = np.asarray(sizes_vox, dtype=np.float64)
    if sizes.ndim != 2 or sizes.shape[1] != 3:
        raise ValueError(f'sizes_vox must be (N, 3), got {sizes.shape}')
    if not np.all(sizes > 0):
        raise ValueError('box sizes must be positive')
    if sizes.shape[0] < k:
        raise ValueError(f'need at least k={k} boxes to cluster, got {sizes.shape[0]}')
    rng = np.random.default_rng(seed)
    centers = [sizes[rng.integers(len(sizes))]]
    for _ in range(1, k):
        dist = 1.0 - _centered_iou(sizes, np.asarray(centers)).max(axis=1)
        prob = dist**2
        total = prob.sum()
        idx = rng.choice(len(sizes), p=prob / total) if total > 0 else rng.integers(len(sizes))
        centers.append(sizes[idx])
    centers = np.asarray(centers)
    assign = None
    for _ in range(iterations):
        new_assign = _centered_iou(sizes, centers).argmax(axis=1)
        if assign is not None and np.array_equal(new_assign, assign):
            break
        assign = new_assign
        for j in range(k):
            members = sizes[assign == j]
            if len(members):
                centers[j] = members.mean(axis=0)
    order = np.argsort(centers.prod(-1), kind='stable')
    return centers[order].astype(np.float32)


def split_anchors(
    anchors_vox: np.ndarray, voxel_size_m: float, large_anchor_m: float = 1.125
) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks ``(small, large)`` over ``(A, 3)`` anchors: large if any axis > limit."""
    anchors = np.asarray(anchors_vox, dtype=np.float32)
    if anchors.ndim != 2 or anchors.shape[1] != 3:
        raise ValueError(f'anchors must be (A, 3), got {anchors.shape}')
    large = (anchors * voxel_size_m > large_anchor_m).any(axis=1)
    return ~large, large


def box_sizes_from_samples(paths: list[str]) -> np.ndarray:
    """Sizes ``(N, 3)`` in voxels of every annotated object in the given scene ``.npz`` files."""
    from revealnet_core.data.sample import load_sample

    sizes = []
    for path in paths:
        sample = load_sample(path)
        for obj in sample.objects:
            box = np.asarray(obj.box_m, dtype=np.float64)
            sizes.append((box[3:] - box[:3]) / sample.grid.voxel_size_m)
    if not sizes:
        raise ValueError(f'no annotated objects in {len(paths)} scene files')
    return np.maximum(np.asarray(sizes, dtype=np.float32), 1.0)


def save_anchors(path: str, anchors_vox: np.ndarray, voxel_size_m: float) -> None:
    """Write anchors as JSON: ``{'anchors_vox': [[dx, dy, dz], ...], 'voxel_size_m': v}``."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, 'w') as f:
        json.dump(
            {
                'anchors_vox': np.asarray(anchors_vox).round(3).tolist(),
                'voxel_size_m': float(voxel_size_m),
            },
            f,
            indent=1,
        )


def load_anchors(path: str) -> np.ndarray:
    """Read anchors written by :func:`save_anchors`; a malformed file raises ValueError."""
    try:
        with open(path) as f:
            values = json.load(f)
        anchors = np.asarray(values['anchors_vox'], dtype=np.float32)
    except FileNotFoundError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f'{path} is not an anchors file: {e}') from e
    if anchors.ndim != 2 or anchors.shape[1] != 3 or not np.all(anchors > 0):
        raise ValueError(f'{path}: anchors must be positive (A, 3), got shape {anchors.shape}')
    return anchors
