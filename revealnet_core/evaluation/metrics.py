"""
Pure metric functions for semantic instance completion, 3D detection and instance segmentation.

The paper's metric (section 6; docs/DESIGN.md "Evaluation"): mAP at IoU 0.5, per class and averaged
over the classes that have ground truth, for three tasks that differ only in the IoU used:

- ``completion``: 3D IoU of the predicted complete mask vs the ground-truth complete mask;
- ``detection``: IoU of the axis-aligned boxes (world frame, metres);
- ``segmentation``: IoU of the predicted complete mask restricted to the observed surface
  (``CompletedObject.occupancy & CompletedObject.observed``) vs the ground-truth instance's
  observed part (``ObjectAnnotation.observed``). Ground-truth objects with no observed voxel are
  not instances of the scan and are left out of this task only.

Matching is greedy by confidence, per scene and per class: predictions are visited by decreasing
score (stable sort, so ties keep their input order), and each matches the still unmatched
ground-truth object with the highest IoU >= threshold; a prediction that finds none (a duplicate
included) is a false positive. AP is the area under the interpolated precision-recall curve with
the VOC 2010+ rule (precision made monotone, summed over the recall steps; not the 11-point rule).
A class with ground truth but no prediction has AP 0; a class without ground truth has AP nan and
is left out of the mean.

Masks are compared on the global voxel lattice: a mask is a :class:`LatticeMask`, a local boolean
grid plus the global lattice index of its voxel ``(0, 0, 0)``, i.e. ``round(origin_m /
voxel_size_m)`` (every grid is lattice aligned: docs/DESIGN.md "Frames, grids and units"). IoU
counts overlap with dense slices of the two masks' common bounding region, never a Python loop
over voxels.

Functions return plain numbers and numpy arrays; metric dictionaries are ``dict[str, float]``
with values in [0, 1] (tables print percent).
"""

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np
import torch

from revealnet_core.classes import CLASS_NAMES, NUM_CLASSES
from revealnet_core.geometry.boxes import box_iou
from revealnet_core.geometry.grid import Grid

TASKS = ('completion', 'detection', 'segmentation')
DEFAULT_OBSERVED_FRACTION_EDGES = (0.0, 0.25, 0.5, 0.75, 1.0)

# A grid origin may be off the lattice by this many voxels (float noise) before it is an error.
_LATTICE_TOLERANCE_VOX = 0.05


@dataclass(frozen=True)
class LatticeMask:
    """
    A boolean voxel mask placed on the global lattice of its voxel size.

    Voxel ``(i, j, k)`` of ``mask`` is global lattice voxel ``offset_vox + (i, j, k)``, whose
    centre is at ``(offset_vox + (i, j, k) + 0.5) * voxel_size_m`` in the world frame.
    """

    offset_vox: np.ndarray  # (3,) int64 global lattice index of mask voxel (0, 0, 0)
    mask: np.ndarray  # (dx, dy, dz) bool

    def __post_init__(self):
        offset = np.asarray(self.offset_vox)
        if offset.shape != (3,) or not np.issubdtype(offset.dtype, np.integer):
            raise ValueError(
                f'offset_vox must be (3,) integers, got {offset.shape} {offset.dtype}'
            )
        if self.mask.ndim != 3 or self.mask.dtype != np.bool_:
            raise ValueError(
                f'mask must be a (dx, dy, dz) bool array, got {self.mask.shape} {self.mask.dtype}'
            )


def lattice_offset_vox(origin_m, voxel_size_m: float) -> np.ndarray:
    """
    Global lattice index ``(3,)`` int64 of the voxel whose corner is ``origin_m``.

    Raises:
        ValueError: if ``origin_m`` is not (within float noise) a multiple of ``voxel_size_m``.
    """
    if not voxel_size_m > 0:
        raise ValueError(f'voxel_size_m must be positive, got {voxel_size_m}')
    origin_m = np.asarray(origin_m, dtype=np.float64)
    if origin_m.shape != (3,):
        raise ValueError(f'origin_m must have shape (3,), got {origin_m.shape}')
    continuous = origin_m / voxel_size_m
    offset = np.round(continuous)
    if np.max(np.abs(continuous - offset)) > _LATTICE_TOLERANCE_VOX:
        raise ValueError(
            f'origin_m {origin_m.tolist()} is not on the lattice of voxel size {voxel_size_m}'
        )
    return offset.astype(np.int64)


def _check_voxel_size(voxel_size_m: float, grid: Grid) -> None:
    if abs(voxel_size_m - grid.voxel_size_m) > 1e-6 * grid.voxel_size_m:
        raise ValueError(
            f'prediction voxel_size_m {voxel_size_m} differs from the scene grid voxel size '
            f'{grid.voxel_size_m}'
        )


def prediction_masks(prediction, grid: Grid) -> tuple[LatticeMask, LatticeMask]:
    """
    Completion and segmentation masks of one ``CompletedObject`` on the global lattice.

    Returns:
        ``(complete, segmentation)``: the predicted occupancy, and the occupancy restricted to the
        voxels the model marks as observed (the predicted instance segmentation mask).
    """
    _check_voxel_size(prediction.voxel_size_m, grid)
    offset = lattice_offset_vox(prediction.origin_m, prediction.voxel_size_m)
    occupancy = np.asarray(prediction.occupancy, dtype=bool)
    observed = np.asarray(prediction.observed, dtype=bool)
    if observed.shape != occupancy.shape:
        raise ValueError(
            f'observed {observed.shape} and occupancy {occupancy.shape} shapes differ'
        )
    return LatticeMask(offset, occupancy), LatticeMask(offset, occupancy & observed)


def annotation_masks(annotation, grid: Grid) -> tuple[LatticeMask, LatticeMask]:
    """Complete and observed masks ``(complete, observed)`` of one ``ObjectAnnotation``."""
    offset = lattice_offset_vox(grid.origin_m, grid.voxel_size_m) + np.asarray(
        annotation.offset_vox, dtype=np.int64
    )
    complete = np.asarray(annotation.complete, dtype=bool)
    observed = np.asarray(annotation.observed, dtype=bool)
    if observed.shape != complete.shape:
        raise ValueError(
            f'annotation observed {observed.shape} and complete {complete.shape} shapes differ'
        )
    return LatticeMask(offset, complete), LatticeMask(offset, observed)


def mask_iou(masks_a: Sequence[LatticeMask], masks_b: Sequence[LatticeMask]) -> np.ndarray:
    """
    Pairwise voxel IoU ``(N, M)`` float64 of lattice masks; pairs with an empty union get 0.

    Only pairs whose bounding regions overlap are intersected, with dense slices of that region.
    """
    n, m = len(masks_a), len(masks_b)
    iou = np.zeros((n, m), np.float64)
    if n == 0 or m == 0:
        return iou
    lo_a = np.stack([np.asarray(a.offset_vox, np.int64) for a in masks_a])  # (N, 3)
    lo_b = np.stack([np.asarray(b.offset_vox, np.int64) for b in masks_b])  # (M, 3)
    hi_a = lo_a + np.array([a.mask.shape for a in masks_a], np.int64).reshape(n, 3)
    hi_b = lo_b + np.array([b.mask.shape for b in masks_b], np.int64).reshape(m, 3)
    count_a = np.array([np.count_nonzero(a.mask) for a in masks_a], np.float64)  # (N,)
    count_b = np.array([np.count_nonzero(b.mask) for b in masks_b], np.float64)  # (M,)
    lo = np.maximum(lo_a[:, None], lo_b[None])  # (N, M, 3)
    hi = np.minimum(hi_a[:, None], hi_b[None])
    overlapping = np.all(hi > lo, axis=-1) & (count_a[:, None] > 0) & (count_b[None] > 0)
    inter = np.zeros((n, m), np.float64)
    for i, j in np.argwhere(overlapping):
        region_lo, region_hi = lo[i, j], hi[i, j]
        slice_a = tuple(slice(s, e) for s, e in zip(region_lo - lo_a[i], region_hi - lo_a[i]))
        slice_b = tuple(slice(s, e) for s, e in zip(region_lo - lo_b[j], region_hi - lo_b[j]))
        inter[i, j] = np.count_nonzero(masks_a[i].mask[slice_a] & masks_b[j].mask[slice_b])
    union = count_a[:, None] + count_b[None] - inter
    np.divide(inter, union, out=iou, where=union > 0)
    return iou


def box_iou_m(boxes_a_m: np.ndarray, boxes_b_m: np.ndarray) -> np.ndarray:
    """
    Pairwise IoU ``(N, M)`` float64 of axis-aligned boxes ``(N, 6)`` and ``(M, 6)``.

    Boxes are ``(min_xyz, max_xyz)``, world frame, metres.

    Uses :func:`revealnet_core.geometry.box_iou` in float64.
    """
    boxes_a_m, boxes_b_m = (np.asarray(b, np.float64) for b in (boxes_a_m, boxes_b_m))
    boxes_a_m, boxes_b_m = (b.reshape(0, 6) if b.size == 0 else b for b in (boxes_a_m, boxes_b_m))
    if (
        boxes_a_m.ndim != 2
        or boxes_b_m.ndim != 2
        or boxes_a_m.shape[1] != 6
        or boxes_b_m.shape[1] != 6
    ):
        raise ValueError(
            f'boxes must have shape (N, 6), got {boxes_a_m.shape} and {boxes_b_m.shape}'
        )
    return box_iou(torch.from_numpy(boxes_a_m), torch.from_numpy(boxes_b_m)).numpy()


def greedy_match(iou: np.ndarray, scores: np.ndarray, iou_threshold: float = 0.5) -> np.ndarray:
    """
    Greedy matching by confidence of ``P`` predictions to ``G`` ground-truth objects.

    Predictions are visited by decreasing score (stable: equal scores keep their order); each
    takes the unmatched ground truth with the highest IoU >= ``iou_threshold`` (the lowest index
    among equal IoUs).

    Args:
        iou: ``(P, G)`` IoU of each prediction with each ground-truth object.
        scores: ``(P,)`` confidences.

    Returns:
        ``(P,)`` int64 index of the matched ground truth, -1 for a false positive.
    """
    iou = np.asarray(iou, np.float64)
    scores = np.asarray(scores, np.float64)
    if iou.ndim != 2 or scores.shape != (iou.shape[0],):
        raise ValueError(f'iou must be (P, G) and scores (P,), got {iou.shape} and {scores.shape}')
    if np.isnan(scores).any():
        raise ValueError('scores contain nan')
    matched = np.full(iou.shape[0], -1, np.int64)
    if iou.shape[1] == 0:
        return matched
    available = np.ones(iou.shape[1], bool)
    for p in np.argsort(-scores, kind='stable'):
        candidates = np.where(available, iou[p], -np.inf)
        g = int(np.argmax(candidates))
        if candidates[g] >= iou_threshold:
            matched[p] = g
            available[g] = False
    return matched


def precision_recall(
    scores: np.ndarray, is_tp: np.ndarray, num_gt: int
) -> tuple[np.ndarray, np.ndarray]:
    """
    Precision and recall ``(P,)`` after each prediction, by decreasing score (stable sort).

    Args:
        scores: ``(P,)`` confidences of all predictions of one class (all scenes).
        is_tp: ``(P,)`` bool, whether each prediction matched a ground-truth object.
        num_gt: number of ground-truth objects of the class; must be positive.
    """
    scores = np.asarray(scores, np.float64)
    is_tp = np.asarray(is_tp, bool)
    if scores.shape != is_tp.shape or scores.ndim != 1:
        raise ValueError(f'scores {scores.shape} and is_tp {is_tp.shape} must be equal (P,)')
    if num_gt <= 0:
        raise ValueError(f'num_gt must be positive, got {num_gt}')
    if int(is_tp.sum()) > num_gt:
        raise ValueError(f'{int(is_tp.sum())} true positives but only {num_gt} ground truth')
    order = np.argsort(-scores, kind='stable')
    tp = np.cumsum(is_tp[order])
    fp = np.cumsum(~is_tp[order])
    precision = tp / np.maximum(tp + fp, 1)
    recall = tp / float(num_gt)
    return precision, recall


def interpolated_average_precision(precision: np.ndarray, recall: np.ndarray) -> float:
    """
    Area under the interpolated precision-recall curve, VOC 2010+ rule.

    The precision at recall r is replaced by the highest precision at any recall >= r; the area
    is summed over the steps where recall changes (no 11-point sampling).
    """
    precision = np.asarray(precision, np.float64)
    recall = np.asarray(recall, np.float64)
    if precision.shape != recall.shape or precision.ndim != 1:
        raise ValueError(f'precision {precision.shape} and recall {recall.shape} must be (P,)')
    mrec = np.concatenate([[0.0], recall, [1.0]])
    mpre = np.concatenate([[0.0], precision, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    steps = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(np.sum((mrec[steps + 1] - mrec[steps]) * mpre[steps + 1]))


def average_precision(scores: np.ndarray, is_tp: np.ndarray, num_gt: int) -> float:
    """AP of one class: nan without ground truth, 0 without predictions, else VOC 2010+ area."""
    if num_gt == 0:
        return math.nan
    if len(scores) == 0:
        return 0.0
    precision, recall = precision_recall(scores, is_tp, num_gt)
    return interpolated_average_precision(precision, recall)


def mean_ignoring_nan(values) -> float:
    """Mean of the values that are not nan; nan when all are."""
    finite = [float(v) for v in values if not math.isnan(float(v))]
    return float(np.mean(finite)) if finite else math.nan


@dataclass
class TaskMatches:
    """
    Matching result of one task in one scene (detectron2-style ``pred_`` / ``gt_`` prefixes).

    ``pred_best_gt`` is the same-class ground truth each prediction overlaps most (IoU > 0), or -1;
    it attributes false positives to observed-fraction bins.
    """

    pred_class: np.ndarray  # (P,) int64
    pred_score: np.ndarray  # (P,) float64
    pred_gt: np.ndarray  # (P,) int64 matched ground-truth index, -1 = false positive
    pred_best_gt: np.ndarray  # (P,) int64 most overlapping same-class ground truth, or -1
    gt_class: np.ndarray  # (G,) int64
    gt_observed_fraction: np.ndarray  # (G,) float64


def match_task(
    iou: np.ndarray,
    pred_class: np.ndarray,
    pred_score: np.ndarray,
    gt_class: np.ndarray,
    gt_observed_fraction: np.ndarray,
    iou_threshold: float = 0.5,
) -> TaskMatches:
    """
    Match the predictions of one scene to its ground truth, class by class.

    Args:
        iou: ``(P, G)`` IoU of every prediction with every ground-truth object (only same-class
            entries are used).
    """
    pred_class = np.asarray(pred_class, np.int64).reshape(-1)
    pred_score = np.asarray(pred_score, np.float64).reshape(-1)
    gt_class = np.asarray(gt_class, np.int64).reshape(-1)
    gt_observed_fraction = np.asarray(gt_observed_fraction, np.float64).reshape(-1)
    iou = np.asarray(iou, np.float64)
    if iou.size == 0:
        iou = iou.reshape(len(pred_class), len(gt_class))
    if iou.shape != (len(pred_class), len(gt_class)):
        raise ValueError(f'iou must be ({len(pred_class)}, {len(gt_class)}), got {iou.shape}')
    if pred_score.shape != pred_class.shape or gt_observed_fraction.shape != gt_class.shape:
        raise ValueError(
            f'pred_class {pred_class.shape} / pred_score {pred_score.shape} and gt_class '
            f'{gt_class.shape} / gt_observed_fraction {gt_observed_fraction.shape} must match'
        )
    for name, classes in (('pred_class', pred_class), ('gt_class', gt_class)):
        if classes.size and (classes.min() < 0 or classes.max() >= NUM_CLASSES):
            raise ValueError(f'{name} must be in [0, {NUM_CLASSES}), got {classes.tolist()}')
    pred_gt = np.full(len(pred_class), -1, np.int64)
    pred_best_gt = np.full(len(pred_class), -1, np.int64)
    for c in np.unique(pred_class):
        p_idx = np.flatnonzero(pred_class == c)
        g_idx = np.flatnonzero(gt_class == c)
        if g_idx.size == 0:
            continue
        sub = iou[np.ix_(p_idx, g_idx)]
        local = greedy_match(sub, pred_score[p_idx], iou_threshold)
        pred_gt[p_idx] = np.where(local >= 0, g_idx[np.maximum(local, 0)], -1)
        best = np.argmax(sub, axis=1)
        pred_best_gt[p_idx] = np.where(sub[np.arange(len(p_idx)), best] > 0, g_idx[best], -1)
    return TaskMatches(
        pred_class, pred_score, pred_gt, pred_best_gt, gt_class, gt_observed_fraction
    )


def match_scene(
    predictions: Sequence, gt_objects: Sequence, grid: Grid, iou_threshold: float = 0.5
) -> dict[str, TaskMatches]:
    """
    Match one scene's predictions to its ground truth for the three tasks.

    Args:
        predictions: ``CompletedObject`` list (any order).
        gt_objects: ``ObjectAnnotation`` list, masks in ``grid``.
        grid: the scene grid the annotations' ``offset_vox`` refer to.

    Returns:
        ``{'completion' | 'detection' | 'segmentation': TaskMatches}``.
    """
    pred_class = np.array([p.class_id for p in predictions], np.int64)
    pred_score = np.array([p.score for p in predictions], np.float64)
    gt_class = np.array([g.class_id for g in gt_objects], np.int64)
    gt_fraction = np.array([g.observed_fraction for g in gt_objects], np.float64)
    pred_masks = [prediction_masks(p, grid) for p in predictions]
    gt_masks = [annotation_masks(g, grid) for g in gt_objects]
    pred_boxes = np.array(
        [np.concatenate([p.box_min_m, p.box_max_m]) for p in predictions], np.float64
    ).reshape(-1, 6)
    gt_boxes = np.array([np.asarray(g.box_m, np.float64) for g in gt_objects]).reshape(-1, 6)

    complete_iou = mask_iou([m[0] for m in pred_masks], [m[0] for m in gt_masks])
    result = {
        'completion': match_task(
            complete_iou, pred_class, pred_score, gt_class, gt_fraction, iou_threshold
        ),
        'detection': match_task(
            box_iou_m(pred_boxes, gt_boxes),
            pred_class,
            pred_score,
            gt_class,
            gt_fraction,
            iou_threshold,
        ),
    }
    # Instance segmentation: only objects seen in the scan are instances of it.
    seen = np.array([np.any(m[1].mask) for m in gt_masks], bool).reshape(-1)
    seg_iou = mask_iou([m[1] for m in pred_masks], [m[1] for m, s in zip(gt_masks, seen) if s])
    result['segmentation'] = match_task(
        seg_iou, pred_class, pred_score, gt_class[seen], gt_fraction[seen], iou_threshold
    )
    return result


def _cat(parts: list[np.ndarray], dtype) -> np.ndarray:
    return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)


def _concat(matches: Sequence[TaskMatches]) -> tuple[np.ndarray, ...]:
    """Concatenate scenes: pred class, score, is_tp, gt class (all scenes, input order)."""
    return (
        _cat([m.pred_class for m in matches], np.int64),
        _cat([m.pred_score for m in matches], np.float64),
        _cat([m.pred_gt >= 0 for m in matches], bool),
        _cat([m.gt_class for m in matches], np.int64),
    )


def class_average_precision(matches: Sequence[TaskMatches]) -> dict[str, float]:
    """
    Per-class AP and their mean over the scenes' matches of one task.

    Returns:
        ``{class_name: AP, ..., 'mAP': mean over classes with ground truth}``, values in [0, 1],
        nan for a class without ground truth.
    """
    pred_class, pred_score, pred_tp, gt_class = _concat(matches)
    result = {}
    for c, name in enumerate(CLASS_NAMES):
        sel = pred_class == c
        result[name] = average_precision(pred_score[sel], pred_tp[sel], int(np.sum(gt_class == c)))
    result['mAP'] = mean_ignoring_nan(result[name] for name in CLASS_NAMES)
    return result


def class_pr_curves(matches: Sequence[TaskMatches]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{class_name: (precision (P,), recall (P,))}`` for the classes with ground truth."""
    pred_class, pred_score, pred_tp, gt_class = _concat(matches)
    curves = {}
    for c, name in enumerate(CLASS_NAMES):
        num_gt = int(np.sum(gt_class == c))
        if num_gt:
            sel = pred_class == c
            curves[name] = precision_recall(pred_score[sel], pred_tp[sel], num_gt)
    return curves


def observed_fraction_bin(
    fractions: np.ndarray, edges: Sequence[float] = DEFAULT_OBSERVED_FRACTION_EDGES
) -> np.ndarray:
    """Bin index ``(G,)`` int64 of observed fractions: ``[e0, e1), ..., [e_{n-1}, e_n]``."""
    edges = np.asarray(edges, np.float64)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
        raise ValueError(f'edges must be increasing with at least two values, got {edges}')
    fractions = np.clip(np.asarray(fractions, np.float64), edges[0], edges[-1])
    return np.clip(np.searchsorted(edges, fractions, side='right') - 1, 0, edges.size - 2)


def bin_labels(edges: Sequence[float] = DEFAULT_OBSERVED_FRACTION_EDGES) -> list[str]:
    """Labels ``'[0.00, 0.25)'``, ..., ``'[0.75, 1.00]'`` of the observed-fraction bins."""
    n = len(edges) - 1
    return [f'[{edges[i]:.2f}, {edges[i + 1]:.2f}{"]" if i == n - 1 else ")"}' for i in range(n)]


def split_by_observed_fraction(
    matches: Sequence[TaskMatches], edges: Sequence[float] = DEFAULT_OBSERVED_FRACTION_EDGES
) -> dict[str, dict[str, float]]:
    """
    Per-class AP split by the ground truth's observed fraction (the appendix's Fig. 5).

    Matching is the global one (the main table's); then, for the bin of observed fractions B:
    - the ground truth is the objects whose observed fraction lies in B;
    - a prediction matched to an object in B is a true positive; one matched to an object in
      another bin is left out (it is neither a hit nor a miss of B);
    - an unmatched prediction is a false positive of the bin of the same-class object it overlaps
      most, and of every bin when it overlaps no object of its class (a hallucination hurts every
      level of completeness).
    So the bins' true positives add up to the main table's, and each bin's AP is what the metric
    would give if the scenes held only that bin's objects (plus the hallucinations).

    Returns:
        ``{bin_label: {class_name: AP, ..., 'mAP': ..., 'num_gt': count}}``.
    """
    labels = bin_labels(edges)
    pred_class, pred_score, pred_tp, pred_bin, gt_class, gt_bin = [], [], [], [], [], []
    for m in matches:
        g_bin = observed_fraction_bin(m.gt_observed_fraction, edges)
        ref = np.where(m.pred_gt >= 0, m.pred_gt, m.pred_best_gt)
        pred_bin.append(np.where(ref >= 0, g_bin[np.maximum(ref, 0)] if g_bin.size else -1, -1))
        pred_class.append(m.pred_class)
        pred_score.append(m.pred_score)
        pred_tp.append(m.pred_gt >= 0)
        gt_class.append(m.gt_class)
        gt_bin.append(g_bin)
    pred_class, pred_score = _cat(pred_class, np.int64), _cat(pred_score, np.float64)
    pred_tp, pred_bin = _cat(pred_tp, bool), _cat(pred_bin, np.int64)
    gt_class, gt_bin = _cat(gt_class, np.int64), _cat(gt_bin, np.int64)
    result = {}
    for b, label in enumerate(labels):
        in_bin = (pred_bin == b) | (~pred_tp & (pred_bin < 0))
        row = {}
        for c, name in enumerate(CLASS_NAMES):
            sel = in_bin & (pred_class == c)
            row[name] = average_precision(
                pred_score[sel], pred_tp[sel], int(np.sum((gt_class == c) & (gt_bin == b)))
            )
        row['mAP'] = mean_ignoring_nan(row[name] for name in CLASS_NAMES)
        row['num_gt'] = float(np.sum(gt_bin == b))
        result[label] = row
    return result


def evaluate_scenes(
    scene_predictions: Sequence[Sequence],
    scene_gt: Sequence[Sequence],
    grids: Sequence[Grid],
    iou_threshold: float = 0.5,
) -> dict[str, float]:
    """
    mAP of the three tasks over a list of scenes (a pure function; see ``EvaluationAccumulator``).

    Returns:
        ``{'<task>/<class_name>': AP, '<task>/mAP': mean}`` for the tasks in :data:`TASKS`,
        values in [0, 1], nan for classes without ground truth.
    """
    if not len(scene_predictions) == len(scene_gt) == len(grids):
        raise ValueError(
            f'{len(scene_predictions)} prediction lists, {len(scene_gt)} ground-truth lists and '
            f'{len(grids)} grids'
        )
    per_scene = [
        match_scene(p, g, grid, iou_threshold)
        for p, g, grid in zip(scene_predictions, scene_gt, grids)
    ]
    result = {}
    for task in TASKS:
        for key, value in class_average_precision([s[task] for s in per_scene]).items():
            result[f'{task}/{key}'] = value
    return result
