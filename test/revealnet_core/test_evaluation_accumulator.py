"""The scene accumulator, the observed-fraction split and the markdown tables."""

import math

import numpy as np
import pytest

from revealnet_core.classes import CLASS_NAMES
from revealnet_core.data.sample import ObjectAnnotation
from revealnet_core.evaluation.accumulator import EvaluationAccumulator, EvaluationConfig
from revealnet_core.evaluation.metrics import (
    bin_labels,
    evaluate_scenes,
    observed_fraction_bin,
    split_by_observed_fraction,
    TaskMatches,
)
from revealnet_core.evaluation.tables import (
    class_table,
    format_percent,
    observed_fraction_table,
    summary_table,
)
from revealnet_core.geometry.grid import Grid
from revealnet_core.objects import CompletedObject

VOXEL_M = 0.05
CHAIR = CLASS_NAMES.index('chair')
SOFA = CLASS_NAMES.index('sofa')


def cube_prediction(class_id, score, corner_vox, size=3):
    origin_m = np.asarray(corner_vox, np.float64) * VOXEL_M
    occupancy = np.ones((size,) * 3, bool)
    return CompletedObject(
        0,
        class_id,
        score,
        origin_m,
        origin_m + size * VOXEL_M,
        origin_m,
        VOXEL_M,
        occupancy,
        occupancy.copy(),
    )


def cube_annotation(class_id, corner_vox, size=3, fraction=1.0):
    lo = np.asarray(corner_vox, np.float64) * VOXEL_M
    mask = np.ones((size,) * 3, bool)
    return ObjectAnnotation(
        class_id,
        np.concatenate([lo, lo + size * VOXEL_M]),
        np.asarray(corner_vox, np.int64),
        mask,
        mask.copy(),
        fraction,
    )


GRID = Grid((0.0, 0.0, 0.0), VOXEL_M, (40, 40, 20))


def two_scenes():
    # Scene 1: chair found (0.9), a sofa hallucinated (0.8), a sofa found (0.3).
    gt1 = [cube_annotation(CHAIR, (0, 0, 0)), cube_annotation(SOFA, (10, 0, 0), 4)]
    pred1 = [
        cube_prediction(SOFA, 0.8, (20, 20, 0)),
        cube_prediction(CHAIR, 0.9, (0, 0, 0)),
        cube_prediction(SOFA, 0.3, (10, 0, 0), 4),
    ]
    # Scene 2: a chair hallucinated with the top score (0.95), one chair missed.
    gt2 = [cube_annotation(CHAIR, (5, 5, 5))]
    pred2 = [cube_prediction(CHAIR, 0.95, (30, 30, 10))]
    return (pred1, gt1), (pred2, gt2)


def test_accumulator_over_two_scenes():
    acc = EvaluationAccumulator()
    for preds, gts in two_scenes():
        acc.add(preds, gts, GRID)
    assert acc.num_scenes == 2
    metrics = acc.compute()
    # chair: FP (0.95), TP (0.9) of 2 GT -> precision 1/2 at recall 1/2 -> AP 0.25.
    # sofa: FP (0.8), TP (0.3) of 1 GT -> precision 1/2 at recall 1 -> AP 0.5.
    for task in ('completion', 'detection', 'segmentation'):
        assert metrics[f'{task}/chair'] == pytest.approx(0.25)
        assert metrics[f'{task}/sofa'] == pytest.approx(0.5)
        assert math.isnan(metrics[f'{task}/table'])
        assert metrics[f'{task}/mAP'] == pytest.approx(0.375)
    assert acc.num_gt('completion')['chair'] == 2
    # Scenes are matched separately: the scene-2 chair cannot take the scene-1 object.
    pure = evaluate_scenes(
        [s[0] for s in two_scenes()], [s[1] for s in two_scenes()], [GRID, GRID]
    )
    assert all(pure[k] == pytest.approx(metrics[k], nan_ok=True) for k in pure)
    precision, recall = acc.pr_curves('completion')['chair']
    np.testing.assert_allclose(precision, [0.0, 0.5])
    np.testing.assert_allclose(recall, [0.0, 0.5])
    acc.reset()
    assert acc.num_scenes == 0
    assert math.isnan(acc.compute()['completion/mAP'])


def test_accumulator_rejects_unknown_task_and_bad_config():
    with pytest.raises(ValueError, match='task'):
        EvaluationAccumulator().task_ap('tracking')
    with pytest.raises(ValueError, match='iou_threshold'):
        EvaluationConfig(iou_threshold=0.0)
    with pytest.raises(ValueError, match='edges'):
        EvaluationConfig(observed_fraction_edges=(0.0, 0.5, 0.5, 1.0))


def test_observed_fraction_bins_and_labels():
    np.testing.assert_array_equal(
        observed_fraction_bin(np.array([0.0, 0.1, 0.25, 0.5, 0.74, 0.75, 1.0])),
        [0, 0, 1, 2, 2, 3, 3],
    )
    assert bin_labels() == ['[0.00, 0.25)', '[0.25, 0.50)', '[0.50, 0.75)', '[0.75, 1.00]']


def test_split_by_observed_fraction_hand_computed():
    # One scene, chairs: GT fractions 0.1, 0.6, 0.9.
    # Predictions: 0.9 matched to GT0, 0.8 matched to GT2, 0.7 unmatched overlapping GT1 most,
    # 0.6 unmatched overlapping nothing (a hallucination: FP in every bin).
    m = TaskMatches(
        pred_class=np.full(4, CHAIR),
        pred_score=np.array([0.9, 0.8, 0.7, 0.6]),
        pred_gt=np.array([0, 2, -1, -1]),
        pred_best_gt=np.array([0, 2, 1, -1]),
        gt_class=np.full(3, CHAIR),
        gt_observed_fraction=np.array([0.1, 0.6, 0.9]),
    )
    split = split_by_observed_fraction([m])
    assert list(split) == bin_labels()
    low, quarter, half, high = (split[b] for b in bin_labels())
    assert low['chair'] == pytest.approx(1.0)  # TP 0.9, FP 0.6 after full recall
    assert math.isnan(quarter['chair']) and quarter['num_gt'] == 0
    assert half['chair'] == 0.0  # FP 0.7 and FP 0.6, the object is missed
    assert high['chair'] == pytest.approx(1.0)  # TP 0.8, then FP 0.6
    assert [split[b]['num_gt'] for b in bin_labels()] == [1, 0, 1, 1]
    assert math.isnan(split['[0.25, 0.50)']['mAP'])
    assert low['mAP'] == pytest.approx(1.0)


def test_accumulator_split_through_scenes():
    acc = EvaluationAccumulator()
    gts = [
        cube_annotation(CHAIR, (0, 0, 0), fraction=0.2),
        cube_annotation(CHAIR, (10, 0, 0), fraction=0.8),
    ]
    preds = [
        cube_prediction(CHAIR, 0.9, (10, 0, 0)),  # finds the well-seen chair
        cube_prediction(CHAIR, 0.5, (1, 0, 0)),
    ]  # IoU 18/36 = 0.5 -> TP
    acc.add(preds, gts, GRID)
    acc.add(
        [cube_prediction(CHAIR, 0.7, (2, 0, 0))],  # IoU 9/45 with a 0.2 chair: FP
        [cube_annotation(CHAIR, (0, 0, 0), fraction=0.1)],
        GRID,
    )
    metrics = acc.compute()
    # Low bin: GT 2 (scene 1 fraction 0.2, scene 2 fraction 0.1); predictions FP 0.7, TP 0.5.
    assert metrics['completion_by_observed/[0.00, 0.25)/chair'] == pytest.approx(0.5 * 0.5)
    assert metrics['completion_by_observed/[0.75, 1.00]/chair'] == pytest.approx(1.0)
    assert metrics['completion_by_observed/[0.00, 0.25)/num_gt'] == 2


def test_format_percent_and_tables():
    assert format_percent(0.21774) == '21.77'
    assert format_percent(1.0) == '100.00'
    assert format_percent(float('nan')) == '-'
    assert format_percent(None) == '-'
    row = {name: math.nan for name in CLASS_NAMES}
    row.update(chair=0.25, sofa=0.5, mAP=0.375)
    lines = class_table({'Ours': row}).splitlines()
    assert lines[0] == (
        '| method | display | table | bathtub | trashbin | sofa | chair | '
        'cabinet | bookshelf | **avg** |'
    )
    assert lines[1] == '| :-- | --: | --: | --: | --: | --: | --: | --: | --: | --: |'
    assert lines[2] == '| Ours | - | - | - | - | 50.00 | 25.00 | - | - | 37.50 |'
    summary = summary_table(
        {'Ours': {'completion': 0.2177, 'detection': 0.3639, 'segmentation': math.nan}}
    ).splitlines()
    assert summary[0] == (
        '| method | Semantic instance completion | 3D detection | Semantic instance segmentation |'
    )
    assert summary[2] == '| Ours | 21.77 | 36.39 | - |'
    split_row = dict(row, num_gt=3.0)
    split_lines = observed_fraction_table({'[0.00, 0.25)': split_row}).splitlines()
    assert split_lines[2] == '| [0.00, 0.25) | 3 | - | - | - | - | 50.00 | 25.00 | - | - | 37.50 |'
