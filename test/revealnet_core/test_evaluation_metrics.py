"""Metric functions against hand-computed AP, IoU against naive loops on tiny grids."""

import itertools
import math

import numpy as np
import pytest

from revealnet_core.classes import CLASS_NAMES
from revealnet_core.data.sample import ObjectAnnotation
from revealnet_core.evaluation.metrics import (
    average_precision,
    box_iou_m,
    class_average_precision,
    evaluate_scenes,
    greedy_match,
    interpolated_average_precision,
    lattice_offset_vox,
    LatticeMask,
    mask_iou,
    match_scene,
    match_task,
    precision_recall,
)
from revealnet_core.geometry.grid import Grid
from revealnet_core.objects import CompletedObject

VOXEL_M = 0.05
CHAIR = CLASS_NAMES.index('chair')
TABLE = CLASS_NAMES.index('table')


def make_prediction(class_id, score, origin_vox, occupancy, observed=None, box_m=None, oid=0):
    origin_m = np.asarray(origin_vox, np.float64) * VOXEL_M
    occupancy = np.asarray(occupancy, bool)
    observed = occupancy.copy() if observed is None else np.asarray(observed, bool)
    if box_m is None:
        box_m = np.concatenate([origin_m, origin_m + np.array(occupancy.shape) * VOXEL_M])
    return CompletedObject(
        id=oid,
        class_id=class_id,
        score=score,
        box_min_m=box_m[:3],
        box_max_m=box_m[3:],
        origin_m=origin_m,
        voxel_size_m=VOXEL_M,
        occupancy=occupancy,
        observed=observed,
    )


def make_annotation(
    class_id,
    offset_vox,
    complete,
    observed=None,
    fraction=0.5,
    box_m=None,
    grid_origin_vox=(0, 0, 0),
):
    complete = np.asarray(complete, bool)
    observed = complete.copy() if observed is None else np.asarray(observed, bool)
    if box_m is None:
        lo = (np.asarray(grid_origin_vox) + np.asarray(offset_vox)) * VOXEL_M
        box_m = np.concatenate([lo, lo + np.array(complete.shape) * VOXEL_M])
    return ObjectAnnotation(
        class_id,
        np.asarray(box_m, np.float64),
        np.asarray(offset_vox, np.int64),
        complete,
        observed,
        fraction,
    )


def cube(size, fill=True):
    return np.full((size, size, size), fill, bool)


# --- AP -------------------------------------------------------------------------------------


def test_ap_perfect_match_is_one():
    assert average_precision(np.array([0.9, 0.3]), np.array([True, True]), 2) == 1.0


def test_ap_hand_computed():
    # precision [1, 1/2, 2/3, 1/2] at recall [1/3, 1/3, 2/3, 2/3]: 1/3 * 1 + 1/3 * 2/3 = 5/9.
    ap = average_precision(np.array([0.9, 0.8, 0.7, 0.6]), np.array([1, 0, 1, 0], bool), 3)
    assert ap == pytest.approx(5 / 9)


def test_ap_interpolation_differs_from_raw_precision():
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    is_tp = np.array([1, 0, 1, 1], bool)
    precision, recall = precision_recall(scores, is_tp, 4)
    np.testing.assert_allclose(precision, [1, 1 / 2, 2 / 3, 3 / 4])
    np.testing.assert_allclose(recall, [1 / 4, 1 / 4, 2 / 4, 3 / 4])
    raw = 0.25 * 1 + 0.25 * (2 / 3) + 0.25 * (3 / 4)  # raw precision at each step
    interpolated = 0.25 * 1 + 0.25 * (3 / 4) + 0.25 * (3 / 4)  # monotone envelope
    ap = interpolated_average_precision(precision, recall)
    assert ap == pytest.approx(interpolated)
    assert abs(ap - raw) > 0.02


def test_ap_is_not_the_11_point_rule():
    # One TP of 2 GT at the top: VOC 2010+ gives 0.5, the 11-point rule 6/11.
    ap = average_precision(np.array([0.9]), np.array([True]), 2)
    assert ap == pytest.approx(0.5)


def test_ap_false_positive_first():
    assert average_precision(np.array([0.9, 0.8]), np.array([False, True]), 1) == 0.5


def test_ap_ties_are_stable():
    same = np.array([0.5, 0.5])
    # Equal scores keep their input order: FP then TP -> precision 1/2 at full recall.
    assert average_precision(same, np.array([False, True]), 1) == pytest.approx(0.5)
    assert average_precision(same, np.array([True, False]), 1) == pytest.approx(1.0)


def test_ap_no_predictions_is_zero_and_no_gt_is_nan():
    assert average_precision(np.zeros(0), np.zeros(0, bool), 3) == 0.0
    assert math.isnan(average_precision(np.array([0.9]), np.array([False]), 0))


def test_precision_recall_rejects_bad_input():
    with pytest.raises(ValueError, match='num_gt'):
        precision_recall(np.array([0.5]), np.array([True]), 0)
    with pytest.raises(ValueError, match='true positives'):
        precision_recall(np.array([0.5, 0.4]), np.array([True, True]), 1)
    with pytest.raises(ValueError, match='must be equal'):
        precision_recall(np.array([0.5, 0.4]), np.array([True]), 1)


# --- matching -------------------------------------------------------------------------------


def test_greedy_match_takes_best_unmatched_gt():
    iou = np.array([[0.9, 0.6], [0.8, 0.55]])
    np.testing.assert_array_equal(greedy_match(iou, np.array([0.9, 0.8])), [0, 1])
    # Visiting order is by score, not by input order.
    np.testing.assert_array_equal(greedy_match(iou, np.array([0.1, 0.8])), [1, 0])


def test_greedy_match_duplicates_threshold_and_ties():
    iou = np.array([[0.7], [0.9], [0.49]])
    # Higher score wins the object; the duplicate and the low-IoU one are false positives.
    np.testing.assert_array_equal(greedy_match(iou, np.array([0.9, 0.8, 0.95])), [0, -1, -1])
    # IoU exactly at the threshold matches.
    np.testing.assert_array_equal(greedy_match(np.array([[0.5]]), np.array([0.3])), [0])
    # Equal scores: the first in input order is visited first.
    np.testing.assert_array_equal(
        greedy_match(np.array([[0.6], [0.9]]), np.array([0.5, 0.5])), [0, -1]
    )
    np.testing.assert_array_equal(greedy_match(np.zeros((2, 0)), np.array([0.5, 0.4])), [-1, -1])


def test_match_task_checks_shapes_and_classes():
    with pytest.raises(ValueError, match=r'iou must be \(2, 1\)'):
        match_task(np.zeros((1, 2)), [CHAIR, CHAIR], [0.5, 0.4], [CHAIR], [0.5])
    with pytest.raises(ValueError, match='pred_class'):
        match_task(np.zeros((1, 1)), [8], [0.5], [CHAIR], [0.5])
    m = match_task(np.zeros((0, 1)), [], [], [CHAIR], [0.5])
    assert m.pred_gt.shape == (0,) and m.gt_class.tolist() == [CHAIR]


def test_class_average_precision_duplicates_and_missing_classes():
    grid = Grid((0.0, 0.0, 0.0), VOXEL_M, (20, 20, 20))
    gts = [
        make_annotation(CHAIR, (0, 0, 0), cube(3)),
        make_annotation(CHAIR, (10, 0, 0), cube(3)),
        make_annotation(TABLE, (0, 10, 0), cube(4)),
    ]
    preds = [
        make_prediction(CHAIR, 0.9, (0, 0, 0), cube(3)),
        make_prediction(CHAIR, 0.8, (0, 0, 0), cube(3)),  # duplicate -> FP
        make_prediction(CHAIR, 0.7, (10, 0, 0), cube(3)),
    ]  # no table prediction
    ap = class_average_precision([match_scene(preds, gts, grid)['completion']])
    assert ap['chair'] == pytest.approx(0.5 * 1 + 0.5 * (2 / 3))
    assert ap['table'] == 0.0
    for name in set(CLASS_NAMES) - {'chair', 'table'}:
        assert math.isnan(ap[name])
    assert ap['mAP'] == pytest.approx((0.5 + 0.5 * 2 / 3) / 2)


def test_predictions_of_other_class_do_not_match():
    grid = Grid((0.0, 0.0, 0.0), VOXEL_M, (10, 10, 10))
    gts = [make_annotation(CHAIR, (0, 0, 0), cube(3))]
    preds = [make_prediction(TABLE, 0.9, (0, 0, 0), cube(3))]
    result = evaluate_scenes([preds], [gts], [grid])
    assert result['completion/chair'] == 0.0
    assert math.isnan(result['completion/table'])
    assert result['completion/mAP'] == 0.0


# --- IoU ------------------------------------------------------------------------------------


def naive_mask_iou(a: LatticeMask, b: LatticeMask) -> float:
    def voxels(m):
        out = set()
        for i, j, k in itertools.product(*(range(n) for n in m.mask.shape)):
            if m.mask[i, j, k]:
                out.add(
                    (int(m.offset_vox[0]) + i, int(m.offset_vox[1]) + j, int(m.offset_vox[2]) + k)
                )
        return out

    va, vb = voxels(a), voxels(b)
    union = len(va | vb)
    return len(va & vb) / union if union else 0.0


def test_mask_iou_matches_naive_loop():
    rng = np.random.default_rng(3)
    masks = []
    for _ in range(7):
        shape = tuple(rng.integers(2, 6, size=3))
        masks.append(
            LatticeMask(rng.integers(-2, 3, size=3).astype(np.int64), rng.random(shape) < 0.6)
        )
    masks.append(LatticeMask(np.array([0, 0, 0], np.int64), np.zeros((2, 2, 2), bool)))
    masks.append(LatticeMask(np.array([50, 50, 50], np.int64), np.ones((2, 2, 2), bool)))
    iou = mask_iou(masks[:5], masks[3:])
    expected = np.array([[naive_mask_iou(a, b) for b in masks[3:]] for a in masks[:5]])
    np.testing.assert_allclose(iou, expected)
    assert iou.shape == (5, 6)
    assert ((expected > 0) & (expected < 1)).sum() >= 5  # partial overlaps really occur
    assert mask_iou([], masks).shape == (0, 9)


def test_mask_iou_hand_computed():
    a = LatticeMask(np.array([0, 0, 0], np.int64), np.ones((2, 2, 2), bool))
    b = LatticeMask(np.array([1, 0, 0], np.int64), np.ones((2, 2, 2), bool))
    assert mask_iou([a], [b])[0, 0] == pytest.approx(4 / 12)


def test_lattice_offsets_of_predictions_and_annotations_agree():
    grid = Grid((-0.5, 0.25, 0.0), VOXEL_M, (30, 30, 30))  # origin at lattice (-10, 5, 0)
    gt = make_annotation(CHAIR, (4, 2, 1), cube(3), grid_origin_vox=(-10, 5, 0))
    pred = make_prediction(CHAIR, 0.9, (-6, 7, 1), cube(3))
    matches = match_scene([pred], [gt], grid)
    assert matches['completion'].pred_gt.tolist() == [0]
    assert matches['detection'].pred_gt.tolist() == [0]
    np.testing.assert_array_equal(
        lattice_offset_vox(np.array([-0.5, 0.25, 0.0]), VOXEL_M), [-10, 5, 0]
    )


def test_misaligned_origin_and_voxel_size_are_errors():
    with pytest.raises(ValueError, match='lattice'):
        lattice_offset_vox(np.array([0.02, 0.0, 0.0]), VOXEL_M)
    grid = Grid((0.0, 0.0, 0.0), 0.1, (10, 10, 10))
    with pytest.raises(ValueError, match='voxel'):
        match_scene([make_prediction(CHAIR, 0.9, (0, 0, 0), cube(2))], [], grid)


def test_box_iou_m_hand_computed():
    a = np.array([[0, 0, 0, 2, 2, 2]], np.float64)
    b = np.array([[1, 0, 0, 3, 2, 2], [5, 5, 5, 6, 6, 6]], np.float64)
    np.testing.assert_allclose(box_iou_m(a, b), [[4 / 12, 0.0]])
    assert box_iou_m(np.zeros((0, 6)), b).shape == (0, 2)
    with pytest.raises(ValueError, match='6'):
        box_iou_m(np.zeros((2, 5)), b)


# --- the three tasks ------------------------------------------------------------------------


def test_detection_uses_boxes_not_masks():
    grid = Grid((0.0, 0.0, 0.0), VOXEL_M, (20, 20, 20))
    box = np.array([0.0, 0.0, 0.0, 0.3, 0.3, 0.3])
    gts = [make_annotation(CHAIR, (0, 0, 0), cube(6), box_m=box)]
    # Right box, mask somewhere else entirely.
    preds = [make_prediction(CHAIR, 0.9, (12, 12, 12), cube(3), box_m=box + 0.01)]
    result = evaluate_scenes([preds], [gts], [grid])
    assert result['detection/chair'] == 1.0
    assert result['completion/chair'] == 0.0


def test_segmentation_uses_observed_parts():
    grid = Grid((0.0, 0.0, 0.0), VOXEL_M, (20, 20, 20))
    complete = cube(4)
    observed = np.zeros_like(complete)
    observed[:, :, 0] = True  # the object was seen from below only
    gts = [make_annotation(CHAIR, (0, 0, 0), complete, observed, fraction=0.25)]
    # Predicted occupancy: the observed slab (16 voxels) plus half a layer (8): completion IoU
    # 24 / 64 < 0.5, but its observed part is exactly the ground truth's observed slab.
    occupancy = np.zeros_like(complete)
    occupancy[:, :, 0] = True
    occupancy[:2, :, 1] = True
    pred_observed = np.zeros_like(complete)
    pred_observed[:, :, 0] = True
    good = make_prediction(CHAIR, 0.9, (0, 0, 0), occupancy, pred_observed)
    result = evaluate_scenes([[good]], [gts], [grid])
    assert result['segmentation/chair'] == 1.0
    assert result['completion/chair'] == 0.0
    # Same occupancy, but the model says it observed nothing: no segmentation mask.
    blind = make_prediction(CHAIR, 0.9, (0, 0, 0), occupancy, np.zeros_like(complete))
    result = evaluate_scenes([[blind]], [gts], [grid])
    assert result['segmentation/chair'] == 0.0


def test_segmentation_ignores_unseen_ground_truth():
    grid = Grid((0.0, 0.0, 0.0), VOXEL_M, (20, 20, 20))
    seen = make_annotation(CHAIR, (0, 0, 0), cube(3))
    unseen = make_annotation(CHAIR, (10, 10, 10), cube(3), np.zeros((3, 3, 3), bool), 0.0)
    preds = [make_prediction(CHAIR, 0.9, (0, 0, 0), cube(3))]
    result = evaluate_scenes([preds], [[seen, unseen]], [grid])
    assert result['segmentation/chair'] == 1.0  # one instance in the scan, found
    assert result['completion/chair'] == 0.5  # two objects to complete, one found


def test_evaluate_scenes_length_mismatch():
    with pytest.raises(ValueError, match='grids'):
        evaluate_scenes([[]], [[], []], [])
