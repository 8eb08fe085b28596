"""The completion stage: boxes completed once, on the F5 of one or more augmented passes."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from revealnet_core.geometry.augmentation import (
    augment_array,
    augmentation_matrix_vox,
    AUGMENTATIONS,
)
from revealnet_core.geometry.grid import Grid
from revealnet_core.inference import untrained_predictor
from revealnet_core.model.detection_config import DetectionConfig
from revealnet_core.model.heads import box_crop_bounds
from revealnet_core.model.instance_completion import complete_detections, PassFeatures

PLAIN = DetectionConfig(
    score_threshold=0.0, mask_scoring=False, mask_box_weight=0.0, recomplete=False
)


class _CropHead:
    """A completion head whose logits are the crop of F5's class channel (counts its crops)."""

    margin_vox = 1

    def __init__(self):
        self.crops = 0

    def __call__(self, f5, boxes_vox, classes, dims, shape_multiple=1):
        out = []
        for box, cls in zip(boxes_vox, classes.tolist()):
            lo, hi = box_crop_bounds(box, dims, margin=self.margin_vox)
            out.append((f5[0, cls, lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]], lo))
            self.crops += 1
        return out


def _logits(dims, seed=0):
    return torch.from_numpy(np.random.default_rng(seed).normal(size=(3, *dims)).astype(np.float32))


@pytest.mark.parametrize('flip_x,quarter_turns', AUGMENTATIONS)
def test_a_box_completed_on_an_augmented_pass_lands_where_it_came_from(flip_x, quarter_turns):
    dims = (14, 11, 7)
    logits = _logits(dims)
    box = np.array([[3.2, 2.5, 1.0, 8.7, 6.1, 5.5]])
    M, aug_dims = augmentation_matrix_vox(dims, flip_x, quarter_turns)
    f5_aug = torch.from_numpy(augment_array(logits.numpy(), flip_x, quarter_turns))[None]
    passes = [PassFeatures(f5_aug, aug_dims, M, flip_x, quarter_turns)]
    det = complete_detections(_CropHead(), box, [0.9], [2], passes, PLAIN)
    lo, hi = box_crop_bounds(torch.from_numpy(box[0]), dims, margin=1)
    expect = torch.sigmoid(logits[2, lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]).numpy()
    np.testing.assert_array_equal(det.offsets[0], lo)
    np.testing.assert_allclose(det.probs[0], expect, rtol=1e-6)


def test_the_probabilities_of_several_passes_are_averaged():
    dims = (12, 12, 6)
    logits = _logits(dims)
    box = np.array([[2.0, 3.0, 1.0, 7.0, 8.0, 4.0]])
    identity = PassFeatures.identity(logits[None], dims)
    M, aug_dims = augmentation_matrix_vox(dims, True, 1)
    flipped = PassFeatures(
        torch.from_numpy(augment_array(-logits.numpy(), True, 1))[None], aug_dims, M, True, 1
    )
    det = complete_detections(_CropHead(), box, [0.9], [1], [identity, flipped], PLAIN)
    # sigmoid(l) and sigmoid(-l) average to 1/2 on the crop both passes share
    np.testing.assert_allclose(det.probs[0], 0.5, atol=1e-6)


def test_recompletion_reuses_crops_whose_bounds_did_not_move():
    dims = (20, 20, 10)
    logits = torch.full((3, *dims), -5.0)
    logits[1, 4:10, 4:10, 2:6] = 5.0  # the mask spans voxels 4..9: its box 4.5 .. 9.5
    head = _CropHead()
    f5 = PassFeatures.identity(logits[None], dims)
    # a box on the mask's box: the blended box's crop is the same, so no second crop
    config = replace(PLAIN, mask_box_weight=0.75, recomplete=True)
    complete_detections(head, np.array([[4.5, 4.5, 2.5, 9.5, 9.5, 5.5]]), [0.9], [1], [f5], config)
    assert head.crops == 1
    # a box far off: the blended box moves, its crop is completed again
    head.crops = 0
    det = complete_detections(head, np.array([[0, 0, 0, 12, 12, 8.0]]), [0.9], [1], [f5], config)
    assert head.crops == 2
    assert det.boxes_vox[0, 0] > 3.0


def test_mask_scoring_rescores_sorts_and_thresholds():
    dims = (20, 20, 10)
    logits = torch.full((3, *dims), -5.0)
    logits[0, 2:6, 2:6, 2:6] = 0.4  # p = 0.599
    logits[0, 10:16, 10:16, 2:6] = 3.0  # p = 0.953
    f5 = PassFeatures.identity(logits[None], dims)
    boxes = np.array([[2, 2, 2, 6, 6, 6], [10, 10, 2, 16, 16, 6.0]])
    config = replace(PLAIN, mask_scoring=True, score_threshold=0.5)
    det = complete_detections(_CropHead(), boxes, [0.9, 0.8], [0, 0], [f5], config)
    # 0.9 * 0.599 = 0.539 and 0.8 * 0.953 = 0.762: order swapped, both kept
    np.testing.assert_allclose(det.scores, [0.8 * 0.9526, 0.9 * 0.5987], rtol=1e-3)
    np.testing.assert_array_equal(det.offsets[0], [9, 9, 1])
    high = complete_detections(
        _CropHead(), boxes, [0.9, 0.8], [0, 0], [f5], replace(config, score_threshold=0.6)
    )
    assert len(high) == 1 and high.scores[0] == pytest.approx(0.8 * 0.9526, rel=1e-3)


def test_complete_detections_needs_a_pass():
    with pytest.raises(ValueError, match='at least one pass'):
        complete_detections(_CropHead(), np.zeros((0, 6)), [], [], [])


def _scene(dims=(40, 32, 24)):
    tsdf = np.full(dims, 3.0, np.float32)
    tsdf[:, :, 1] = 0.0
    tsdf[10:20, 8:16, 2:12] = 0.0
    return tsdf, np.ones(dims, bool)


def test_one_pass_predictor_gives_the_objects_of_detect():
    """With one pass the pipeline (boxes -> completion -> objects) is RevealNet.detect."""
    from revealnet_core.model.network_input import network_input

    predictor = untrained_predictor(score_threshold=0.0, max_objects=6)
    predictor.config = replace(predictor.config, augmentations=1)
    tsdf, known = _scene()
    grid = Grid((0.5, -1.0, 0.0), predictor.model.config.voxel_size_m, tsdf.shape)
    objects = predictor.predict(tsdf, known, grid, None)
    x = torch.from_numpy(network_input(tsdf, known))[None]
    det = predictor.model.detect(x, None, predictor.config.detection)
    assert len(objects) == det.scores.shape[0] > 0
    for o, score, mask, lo in zip(objects, det.scores, det.masks, det.offsets):
        assert o.score == pytest.approx(float(score))
        assert o.extra['offset_vox'] == list(lo)
        np.testing.assert_array_equal(o.occupancy, mask.numpy())


def test_more_completion_passes_average_more_passes():
    predictor = untrained_predictor(score_threshold=0.0, max_objects=4)
    tsdf, known = _scene()
    grid = Grid((0.0, 0.0, 0.0), predictor.model.config.voxel_size_m, tsdf.shape)
    predictor.config = replace(
        predictor.config, augmentations=2, completion='fused', completion_passes=1
    )
    one = predictor.predict(tsdf, known, grid, None)
    predictor.config = replace(predictor.config, completion_passes=2)
    two = predictor.predict(tsdf, known, grid, None)
    assert len(one) > 0 and len(two) > 0
    differ = [
        o.occupancy.shape != t.occupancy.shape or not np.array_equal(o.occupancy, t.occupancy)
        for o, t in zip(one, two)
    ]
    assert any(differ)


class _KeepLowX:
    """Keeps the boxes whose centre has x below ``x_m`` (world frame)."""

    def __init__(self, x_m):
        self.x_m = x_m

    def contains_boxes(self, box_min_m, box_max_m):
        return (box_min_m[:, 0] + box_max_m[:, 0]) / 2 < self.x_m


@pytest.mark.parametrize('completion', ['per_pass', 'fused'])
def test_the_keep_filter_completes_only_what_it_keeps(completion):
    predictor = untrained_predictor(score_threshold=0.0, max_objects=64)
    predictor.config = replace(predictor.config, augmentations=2, completion=completion)
    tsdf, known = _scene()
    grid = Grid((0.0, 0.0, 0.0), predictor.model.config.voxel_size_m, tsdf.shape)
    every = predictor.predict(tsdf, known, grid, None)
    centres = sorted(float(o.box_min_m[0] + o.box_max_m[0]) / 2 for o in every)
    assert len(centres) > 1
    cut = (centres[0] + centres[-1]) / 2
    kept = predictor.predict(tsdf, known, grid, None, keep=_KeepLowX(cut))
    assert 0 < len(kept) < len(every)
    # the kept objects are those of the unfiltered run (their boxes before completion were
    # left of the cut; the completed boxes may move a little)
    assert all(float(o.box_min_m[0] + o.box_max_m[0]) / 2 < cut + 0.5 for o in kept)
    assert predictor.predict(tsdf, known, grid, None, keep=_KeepLowX(-1e9)) == []


def test_per_pass_and_fused_completion_are_one_pipeline_for_one_pass():
    predictor = untrained_predictor(score_threshold=0.0, max_objects=6)
    tsdf, known = _scene()
    grid = Grid((0.0, 0.0, 0.0), predictor.model.config.voxel_size_m, tsdf.shape)
    results = []
    for completion in ('per_pass', 'fused'):
        predictor.config = replace(predictor.config, augmentations=1, completion=completion)
        results.append(predictor.predict(tsdf, known, grid, None))
    assert len(results[0]) == len(results[1]) > 0
    for a, b in zip(*results):
        assert a.score == b.score and np.array_equal(a.occupancy, b.occupancy)
