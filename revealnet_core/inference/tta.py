"""
Test-time augmentation: the network runs on flipped / rotated copies of a scene and the
detections of all passes are fused.

Training crops are augmented with the 8 symmetries of the square about z (an optional flip of x
followed by quarter turns, :mod:`revealnet_core.geometry.augmentation`), so every such copy of a
scene is in the training distribution; ``n`` passes use the first ``n`` of their list
``AUGMENTATIONS`` (identity, flip, half turn, flipped half turn, then the quarter turns). A pass
augments the network input, the grid and the colour keyframes exactly as training does, detects,
and maps its detections back to the scene's voxels. :func:`fuse_passes` then clusters the
detections of all passes (same class, box IoU at least ``cluster_iou``, one detection per pass
and cluster; weighted box fusion):

- box: score-weighted mean of its members' boxes;
- score: sum of its members' scores / number of passes (a detection missed by half the passes
  keeps half its score);
- completion (``InferenceConfig.completion: per_pass``, each pass completed its own
  detections): mean of its members' occupancy probabilities (0 outside a member's crop),
  occupied where it exceeds 0.5.

With ``completion: fused`` the passes give boxes only and the fused boxes are completed once,
afterwards, on the F5 of the first ``completion_passes`` passes
(:mod:`revealnet_core.model.instance_completion`): fewer runs of the completion head, the
network's most expensive part, at a measured cost in accuracy (the README's results).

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
    world_matrix,
)
from revealnet_core.geometry.boxes import box_iou
from revealnet_core.geometry.grid import Grid
from revealnet_core.model.instance_completion import CompletedDetections, mean_probability
from revealnet_core.model.revealnet import BoxDetections
from revealnet_core.objects import Keyframes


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


def pass_to_scene(boxes: BoxDetections, M_vox: np.ndarray) -> BoxDetections:
    """Map a pass's boxes on an augmented scene (``M_vox``: scene -> augmented) back."""
    return BoxDetections(
        augment_boxes(boxes.boxes_vox, np.linalg.inv(M_vox)),
        np.asarray(boxes.scores, np.float64),
        np.asarray(boxes.classes, np.int64),
    )


def fuse_passes(passes: list, cluster_iou: float = 0.4):
    """
    Fuse the detections of several passes (see the module docstring).

    ``passes``: :class:`BoxDetections` (boxes only), or ``CompletedDetections`` (each pass's
    completed detections): then each fused object's probabilities are the mean of its members'
    (0 outside a member's crop), as ``CompletedDetections``.

    Returns:
        the fused detections by decreasing score, of the passes' type.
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
    scores = np.asarray([c['weight'] / num for c in clusters], np.float64).reshape(-1)
    order = np.argsort(-scores, kind='stable')
    boxes = np.asarray([c['box'] for c in clusters], np.float64).reshape(-1, 6)[order]
    classes = np.asarray([c['class'] for c in clusters], np.int64).reshape(-1)[order]
    if not all(isinstance(p, CompletedDetections) for p in passes):
        return BoxDetections(boxes, scores[order], classes)
    probs, offsets = [], []
    for k in order:
        members = clusters[k]['members']
        prob, lo = mean_probability(
            [passes[n].probs[i] for n, i in members], [passes[n].offsets[i] for n, i in members]
        )
        probs.append(prob)
        offsets.append(lo)
    return CompletedDetections(boxes, scores[order], classes, probs, offsets)
