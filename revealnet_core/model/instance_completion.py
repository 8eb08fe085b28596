"""
Instance completion of final detections: the completion head run once per object.

The second stage of :meth:`RevealNet.detect` and of the predictor's test-time augmentation: it
takes detections in *scene* voxels (boxes, scores, classes; one network pass, or the passes'
fused boxes) and the F5 feature maps of one or more passes, each on an augmented copy of the
scene (:class:`PassFeatures`), and

1. completes every box on each pass's F5 (the box mapped into that pass's voxels, the
   probabilities mapped back) and averages the probabilities over the passes (0 outside a
   pass's crop);
2. with ``mask_scoring``, multiplies each score by the mean probability of its occupied voxels
   and drops what falls below ``score_threshold``;
3. with ``mask_box_weight > 0``, moves each box that fraction of the way to its mask's box
   (:func:`mask_box_np`); with ``recomplete``, completes the moved boxes once more (a crop whose
   integer bounds did not move reuses its first result: same input, same output) and blends the
   boxes with the new masks.

Boxes are ``(min_xyz, max_xyz)`` in scene voxels, voxel ``i`` spanning ``[i, i + 1)``; a
probability crop ``probs[k]`` ``(dx, dy, dz)`` float32 has its voxel (0, 0, 0) at scene voxel
``offsets[k]`` ``(3,)`` int64.
"""

from dataclasses import dataclass

import numpy as np
import torch

from revealnet_core.geometry.augmentation import augment_boxes, unaugment_array
from revealnet_core.model.detection_config import DetectionConfig
from revealnet_core.model.heads import box_crop_bounds, CompletionHead
from revealnet_core.model.precision import autocast, kernel_shape_multiple


@dataclass(frozen=True)
class PassFeatures:
    """
    F5 of one network pass on an augmented copy of the scene.

    ``f5`` ``(1, C, X', Y', Z')`` (padded to the stride); ``dims`` the augmented, unpadded
    ``(X', Y', Z')`` the crops stay in; ``M_vox`` ``(4, 4)`` scene voxels -> augmented voxels.
    """

    f5: torch.Tensor
    dims: tuple[int, int, int]
    M_vox: np.ndarray
    flip_x: bool = False
    quarter_turns: int = 0

    @classmethod
    def identity(cls, f5: torch.Tensor, dims) -> 'PassFeatures':
        """Features of the scene itself (no augmentation)."""
        return cls(f5, tuple(int(n) for n in dims), np.eye(4))


@dataclass
class CompletedDetections:
    """
    Completed detections in scene voxels: boxes ``(N, 6)`` float64, scores ``(N,)`` float64,
    classes ``(N,)`` int64, and per detection a probability crop and its offset (see the module
    docstring).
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
                f'CompletedDetections of {n} scores needs ({n}, 6) boxes and {n} classes, '
                f'probs and offsets, got {self.boxes_vox.shape}, '
                f'{self.classes.shape}, {len(self.probs)}, {len(self.offsets)}'
            )

    def __len__(self) -> int:
        return int(self.scores.shape[0])


def mask_box_np(mask: np.ndarray, lo: np.ndarray) -> np.ndarray | None:
    """
    ``(6,)`` box of a completed mask (offset ``lo``) in scene voxels, or None if empty.

    It spans the centres of the extreme voxels, not their outer faces: the object's extreme
    surface point lies somewhere inside its boundary voxel, half a voxel in on average.
    """
    idx = np.argwhere(mask)
    if idx.shape[0] == 0:
        return None
    offset = np.asarray(lo, np.float64) + 0.5
    return np.concatenate([idx.min(axis=0) + offset, idx.max(axis=0) + offset])


def blend_mask_boxes(
    boxes_vox: np.ndarray, probs: list[np.ndarray], offsets: list[np.ndarray], weight: float
) -> np.ndarray:
    """``(N, 6)`` boxes each moved ``weight`` of the way to its mask's box (empty: unchanged)."""
    out = np.array(boxes_vox, np.float64, copy=True).reshape(-1, 6)
    for k, (prob, lo) in enumerate(zip(probs, offsets)):
        m_box = mask_box_np(prob > 0.5, lo)
        if m_box is not None:
            out[k] = (1.0 - weight) * out[k] + weight * m_box
    return out


def mean_probability(
    probs: list[np.ndarray], offsets: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Mean of probability crops over their union extent (0 outside a crop), and its offset."""
    if len(probs) == 1:
        return probs[0], np.asarray(offsets[0], np.int64)
    lo = np.min(offsets, axis=0)
    hi = np.max([o + np.asarray(p.shape) for p, o in zip(probs, offsets)], axis=0)
    total = np.zeros(tuple(hi - lo), np.float32)
    for p, o in zip(probs, offsets):
        a = o - lo
        total[a[0] : a[0] + p.shape[0], a[1] : a[1] + p.shape[1], a[2] : a[2] + p.shape[2]] += p
    return total / len(probs), np.asarray(lo, np.int64)


class _CropCache:
    """The completion head's probabilities per (pass, crop bounds, class), in scene voxels."""

    def __init__(self, head: CompletionHead, passes: list[PassFeatures], compute_dtype):
        self.head = head
        self.passes = passes
        self.compute_dtype = compute_dtype
        self._done: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}

    def complete(
        self, boxes_vox: np.ndarray, classes: np.ndarray
    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Probabilities and offsets of ``(N, 6)`` scene boxes, averaged over the passes."""
        per_pass = [self._complete_pass(p, boxes_vox, classes) for p in range(len(self.passes))]
        probs, offsets = [], []
        for k in range(len(boxes_vox)):
            prob, lo = mean_probability(
                [results[k][0] for results in per_pass], [results[k][1] for results in per_pass]
            )
            probs.append(prob)
            offsets.append(lo)
        return probs, offsets

    def _complete_pass(self, index: int, boxes_vox: np.ndarray, classes: np.ndarray) -> list:
        features = self.passes[index]
        boxes_aug = augment_boxes(boxes_vox, features.M_vox)
        keys = []
        for box, cls in zip(boxes_aug, classes):
            lo, hi = box_crop_bounds(
                torch.from_numpy(box), features.dims, margin=self.head.margin_vox
            )
            keys.append((index, tuple(lo), tuple(hi), int(cls)))
        todo = [k for k, key in enumerate(keys) if key not in self._done]
        if todo:
            f5 = features.f5
            multiple = kernel_shape_multiple(self.compute_dtype, f5.device)
            boxes_t = torch.from_numpy(boxes_aug[todo]).float().to(f5.device)
            classes_t = torch.as_tensor(classes[todo], dtype=torch.long)
            with torch.no_grad(), autocast(self.compute_dtype, f5.device):
                outputs = self.head(f5, boxes_t, classes_t, features.dims, multiple)
            M_inv = np.linalg.inv(features.M_vox)
            for k, (logit, lo) in zip(todo, outputs):
                prob = torch.sigmoid(logit.float()).cpu().numpy()
                lo = np.asarray(lo, np.float64)
                crop = np.concatenate([lo, lo + np.asarray(prob.shape)])[None]
                offset = np.rint(augment_boxes(crop, M_inv)[0, :3]).astype(np.int64)
                prob = unaugment_array(prob, features.flip_x, features.quarter_turns)
                self._done[keys[k]] = (prob, offset)
        return [self._done[key] for key in keys]


def complete_detections(
    head: CompletionHead,
    boxes_vox: np.ndarray,
    scores: np.ndarray,
    classes: np.ndarray,
    passes: list[PassFeatures],
    config: DetectionConfig = DetectionConfig(),
    compute_dtype: torch.dtype = torch.float32,
) -> CompletedDetections:
    """
    Complete, score and move the final boxes (steps 1-3 of the module docstring).

    Args:
        head: the completion head.
        boxes_vox: ``(N, 6)`` scene boxes; scores ``(N,)``; classes ``(N,)``.
        passes: the passes whose F5 completes each box (at least one).
        config: the post-processing (``mask_scoring``, ``score_threshold``, ``mask_box_weight``,
            ``recomplete``).
        compute_dtype: the head's convolutions run in it (bf16 under autocast), the sigmoid in
            fp32.

    Returns:
        the detections, sorted by decreasing score when mask scoring re-scored them.
    """
    if not passes:
        raise ValueError('complete_detections needs the features of at least one pass')
    boxes = np.asarray(boxes_vox, np.float64).reshape(-1, 6)
    scores = np.asarray(scores, np.float64).reshape(-1)
    classes = np.asarray(classes, np.int64).reshape(-1)
    if len(boxes) == 0:
        return CompletedDetections(boxes, scores, classes, [], [])
    cache = _CropCache(head, passes, compute_dtype)
    probs, offsets = cache.complete(boxes, classes)
    if config.mask_scoring:
        maskness = np.array([float(p[p > 0.5].mean()) if (p > 0.5).any() else 0.0 for p in probs])
        scores = scores * maskness
        keep = np.nonzero(scores >= config.score_threshold)[0]
        keep = keep[np.argsort(-scores[keep], kind='stable')]
        boxes, scores, classes = boxes[keep], scores[keep], classes[keep]
        probs = [probs[k] for k in keep]
        offsets = [offsets[k] for k in keep]
    if config.mask_box_weight > 0 and len(boxes):
        boxes = blend_mask_boxes(boxes, probs, offsets, config.mask_box_weight)
        if config.recomplete:
            probs, offsets = cache.complete(boxes, classes)
            boxes = blend_mask_boxes(boxes, probs, offsets, config.mask_box_weight)
    return CompletedDetections(boxes, scores, classes, probs, offsets)
