"""
Test-time augmentation: the network runs on flipped / rotated copies of a scene and the
detections of all passes are fused.

Training crops are augmented with the 8 symmetries of the square about z (an optional flip of x
followed by quarter turns, :mod:`revealnet_core.geometry.augmentation`), so every such copy of a
scene is in the training distribution; ``n`` passes use the first ``n`` of their list
``AUGMENTATIONS`` (identity, flip, half turn, flipped half turn, then the quarter turns). A pass
augments the network input, the grid and the colour keyframes exactly as training does, detects,
and maps its boxes and completion probabilities back to the scene's voxels. :func:`fuse_passes`
then clusters the detections of all passes (same class, box IoU at least ``cluster_iou``, one
detection per pass and cluster; weighted box fusion):

- box: score-weighted mean of its members' boxes;
- score: sum of its members' scores / number of passes (a detection missed by half the passes
  keeps half its score);
- completion: mean of its members' occupancy probabilities (0 outside a member's crop),
  occupied where it exceeds 0.5.

Boxes are in scene voxel coordinates ``(min_xyz, max_xyz)``, voxel ``i`` spanning ``[i, i + 1)``.
"""

from dataclasses import dataclass

import numpy as np
import torch

from revealnet_core.geometry.augmentation import (
    augment_array,
    augment_boxes,
    augment_keyframes,
    augmentation_matrix_vox,
    unaugment_array,
    world_matrix,
)
from revealnet_core.geometry.boxes import box_iou
from revealnet_core.geometry.grid import Grid
from revealnet_core.objects import Keyframes


@dataclass
class PassDetections:
    """
    Detections of one pass in scene voxel coordinates.

    boxes_vox ``(N, 6)`` float64, scores ``(N,)``, classes ``(N,)`` int64; probs: per detection
    a float32 ``(dx, dy, dz)`` occupancy probability whose voxel (0, 0, 0) is scene voxel
    ``offsets[k]`` ``(3,)`` int64.
    """

    boxes_vox: np.ndarray
    scores: np.ndarray
    classes: np.ndarray
    probs: list[np.ndarray]
    offsets: list[np.ndarray]

    def __post_init__(self):
        n = self.scores.shape[0]
        if (
            self.boxes_vox.shape != (n, 6)
            or self.classes.shape != (n,)
            or len(self.probs) != n
            or len(self.offsets) != n
        ):
            raise ValueError(
                f'PassDetections of {n} scores needs ({n}, 6) boxes and {n} classes, '
                f'probs and offsets, got {self.boxes_vox.shape}, '
                f'{self.classes.shape}, {len(self.probs)}, {len(self.offsets)}'
            )

    def __len__(self) -> int:
        return int(self.scores.shape[0])


@dataclass(frozen=True)
class AugmentedScene:
    """A scene seen through one augmentation: its network input, grid and keyframes."""

    input: np.ndarray  # (2, X', Y', Z') network input
    grid: Grid  # same origin, augmented dims
    keyframes: Keyframes | None
    M_vox: np.ndarray  # (4, 4) scene voxels -> augmented voxels


def augment_scene(
    x: np.ndarray, grid: Grid, keyframes: Keyframes | None, flip_x: bool, quarter_turns: int
) -> AugmentedScene:
    """Augment a ``(2, X, Y, Z)`` network input with its grid and keyframes (as training does)."""
    M, dims = augmentation_matrix_vox(grid.dims, flip_x, quarter_turns)
    if keyframes is not None and len(keyframes) > 0:
        keyframes = augment_keyframes(keyframes, world_matrix(M, grid))
    return AugmentedScene(
        augment_array(x, flip_x, quarter_turns),
        Grid(tuple(grid.origin_m), grid.voxel_size_m, dims),
        keyframes,
        M,
    )


def pass_to_scene(
    boxes_vox: np.ndarray,
    scores: np.ndarray,
    classes: np.ndarray,
    probs: list[np.ndarray],
    offsets: list,
    M_vox: np.ndarray,
    flip_x: bool,
    quarter_turns: int,
) -> PassDetections:
    """Map detections made on an augmented scene (``M_vox``: scene -> augmented) back."""
    M_inv = np.linalg.inv(M_vox)
    back_probs, back_offsets = [], []
    for prob, lo in zip(probs, offsets):
        lo = np.asarray(lo, np.float64)
        crop = np.concatenate([lo, lo + np.asarray(prob.shape)])[None]
        back_offsets.append(np.rint(augment_boxes(crop, M_inv)[0, :3]).astype(np.int64))
        back_probs.append(unaugment_array(np.asarray(prob, np.float32), flip_x, quarter_turns))
    return PassDetections(
        augment_boxes(boxes_vox, M_inv),
        np.asarray(scores, np.float64),
        np.asarray(classes, np.int64),
        back_probs,
        back_offsets,
    )


def _mean_probability(
    probs: list[np.ndarray], offsets: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Mean of crops of probabilities over their union extent (0 outside a crop)."""
    lo = np.min(offsets, axis=0)
    hi = np.max([o + np.asarray(p.shape) for p, o in zip(probs, offsets)], axis=0)
    total = np.zeros(tuple(hi - lo), np.float32)
    for p, o in zip(probs, offsets):
        a = o - lo
        total[a[0] : a[0] + p.shape[0], a[1] : a[1] + p.shape[1], a[2] : a[2] + p.shape[2]] += p
    return total / len(probs), lo


def fuse_passes(passes: list[PassDetections], cluster_iou: float = 0.4) -> PassDetections:
    """
    Fuse the detections of several passes (see the module docstring).

    Returns:
        the fused detections by decreasing score; ``probs`` are the mean probabilities.
    """
    if not passes:
        raise ValueError('fuse_passes needs at least one pass')
    entries = [(float(p.scores[i]), n, i) for n, p in enumerate(passes) for i in range(len(p))]
    entries.sort(key=lambda e: -e[0])
    clusters: list[dict] = []
    for score, n, i in entries:
        box, cls = passes[n].boxes_vox[i], int(passes[n].classes[i])
        best = None
        if clusters:
            iou = box_iou(
                torch.from_numpy(box[None]),
                torch.from_numpy(np.stack([c['box'] for c in clusters])),
            )[0].numpy()
            free = np.array([c['class'] == cls and n not in c['passes'] for c in clusters])
            iou = np.where(free, iou, -1.0)
            if iou.max() >= cluster_iou:
                best = clusters[int(iou.argmax())]
        if best is None:
            best = {
                'class': cls,
                'passes': set(),
                'members': [],
                'weight': 0.0,
                'sum_box': np.zeros(6),
            }
            clusters.append(best)
        best['passes'].add(n)
        best['members'].append((n, i))
        best['weight'] += score
        best['sum_box'] += score * box
        best['box'] = best['sum_box'] / max(best['weight'], 1e-12)
    num = len(passes)
    boxes, scores, classes, probs, offsets = [], [], [], [], []
    for c in clusters:
        boxes.append(c['box'])
        scores.append(c['weight'] / num)
        classes.append(c['class'])
        prob, lo = _mean_probability(
            [passes[n].probs[i] for n, i in c['members']],
            [passes[n].offsets[i] for n, i in c['members']],
        )
        probs.append(prob)
        offsets.append(lo)
    order = np.argsort(-np.asarray(scores), kind='stable')
    return PassDetections(
        np.asarray(boxes, np.float64).reshape(-1, 6)[order],
        np.asarray(scores, np.float64).reshape(-1)[order],
        np.asarray(classes, np.int64).reshape(-1)[order],
        [probs[k] for k in order],
        [offsets[k] for k in order],
    )
