"""Test-time augmentation: mapping passes back to the scene and fusing them."""

import numpy as np
import pytest

from revealnet_core.geometry.augmentation import (
    augment_array,
    augment_boxes,
    augmentation_matrix_vox,
    AUGMENTATIONS,
    unaugment_array,
)
from revealnet_core.geometry.grid import Grid
from revealnet_core.inference import InferenceConfig, untrained_predictor
from revealnet_core.inference.tta import augment_scene, fuse_passes, pass_to_scene
from revealnet_core.model.revealnet import BoxDetections
from revealnet_core.objects import Keyframes


@pytest.mark.parametrize('flip_x,quarter_turns', AUGMENTATIONS)
def test_unaugment_array_inverts_augment_array(flip_x, quarter_turns):
    a = np.random.default_rng(0).random((2, 5, 7, 3))
    b = augment_array(a, flip_x, quarter_turns)
    np.testing.assert_array_equal(unaugment_array(b, flip_x, quarter_turns), a)


@pytest.mark.parametrize('flip_x,quarter_turns', AUGMENTATIONS)
def test_pass_to_scene_maps_an_augmented_box_back(flip_x, quarter_turns):
    dims = (12, 9, 5)
    box = np.array([[2.5, 3.2, 1.0, 5.5, 7.9, 4.0]])
    M, _ = augmentation_matrix_vox(dims, flip_x, quarter_turns)
    det = pass_to_scene(BoxDetections(augment_boxes(box, M), np.array([0.9]), np.array([3])), M)
    np.testing.assert_allclose(det.boxes_vox, box, atol=1e-9)
    assert det.classes.tolist() == [3] and det.scores.tolist() == [0.9]


def test_augment_scene_moves_keyframes_with_the_grid():
    grid = Grid((1.0, -2.0, 0.0), 0.05, (8, 6, 4))
    x = np.zeros((2, 8, 6, 4), np.float32)
    K = np.array([[[100.0, 0, 30.0], [0, 100, 23.5], [0, 0, 1]]], np.float32)
    kf = Keyframes(
        np.zeros((1, 48, 64, 3), np.uint8), np.ones((1, 48, 64), np.float32), K, np.eye(4)[None]
    )
    a = augment_scene(x, grid, kf, True, 1)
    assert a.input.shape == (2, 6, 8, 4) and a.grid.dims == (6, 8, 4)
    assert a.grid.origin_m == grid.origin_m
    assert a.keyframes.K[0, 0, 2] == pytest.approx(63 - 30.0)
    assert np.linalg.det(a.keyframes.T_world_cam[0][:3, :3]) == pytest.approx(1.0)
    assert augment_scene(x, grid, None, True, 1).keyframes is None


def test_shared_pass_views_equal_per_pass_keyframes_and_encode_twice():
    """The 8 passes share two image tensors and two encoder runs (plain, mirrored) and see the
    same views as augmenting the keyframes pass by pass."""
    import torch

    from revealnet_core.geometry.augmentation import world_matrix
    from revealnet_core.inference.predictor import _ViewCache
    from revealnet_core.model.color import ColorViews

    predictor = untrained_predictor()
    model = predictor.model
    grid = Grid((1.0, -2.0, 0.0), 0.05, (8, 6, 4))
    x = np.zeros((2, 8, 6, 4), np.float32)
    rng = np.random.default_rng(0)
    K = np.array([[[60.0, 0, 30.0], [0, 60, 23.5], [0, 0, 1]]] * 2, np.float32)
    T = np.stack([np.eye(4), np.eye(4)])
    T[1, :3, 3] = (0.3, -0.1, 1.2)
    kf = Keyframes(
        rng.integers(0, 255, (2, 48, 64, 3), dtype=np.uint8),
        rng.random((2, 48, 64)).astype(np.float32),
        K,
        T,
    )
    calls = []
    encode = model.encode_images
    model.encode_images = lambda images, dtype: calls.append(1) or encode(images, dtype)
    cache = _ViewCache(kf, model, torch.device('cpu'), torch.float32)
    for flip_x, quarter_turns in AUGMENTATIONS:
        scene = augment_scene(x, grid, kf, flip_x, quarter_turns)
        shared = cache.augmented(world_matrix(scene.M_vox, grid), scene.grid)
        ref = ColorViews.from_keyframes(scene.keyframes, scene.grid.origin_m, 0.05)
        for name in ('images', 'depths_m', 'K', 'T_world_cam'):
            torch.testing.assert_close(getattr(shared, name), getattr(ref, name), rtol=0, atol=0)
        assert shared.origin_m == ref.origin_m
        torch.testing.assert_close(shared.image_features, encode(ref.images, torch.float32))
    assert len(calls) == 2
    assert _ViewCache(None, model, 'cpu', torch.float32).augmented(np.eye(4), grid) is None


def _pass(boxes, scores, classes):
    boxes = np.asarray(boxes, np.float64).reshape(-1, 6)
    return BoxDetections(boxes, np.asarray(scores, np.float64), np.asarray(classes, np.int64))


def test_fuse_passes_clusters_same_class_overlapping_boxes():
    a = _pass([[0, 0, 0, 10, 10, 10], [20, 0, 0, 30, 10, 10]], [0.9, 0.6], [1, 2])
    b = _pass([[1, 0, 0, 11, 10, 10], [20, 0, 0, 30, 10, 10]], [0.3, 0.8], [1, 5])
    fused = fuse_passes([a, b], cluster_iou=0.55)
    # class 1 fused (IoU 0.82), the class 2 and class 5 boxes stay apart.
    assert len(fused) == 3
    assert fused.classes.tolist() == [1, 5, 2]
    np.testing.assert_allclose(fused.scores, [0.6, 0.4, 0.3])
    np.testing.assert_allclose(fused.boxes_vox[0], [0.25, 0, 0, 10.25, 10, 10])


def test_fuse_passes_takes_one_detection_per_pass_and_cluster():
    a = _pass([[0, 0, 0, 10, 10, 10], [0, 0, 0, 10, 10, 9]], [0.9, 0.8], [1, 1])
    fused = fuse_passes([a, _pass(np.zeros((0, 6)), [], [])])
    assert len(fused) == 2
    np.testing.assert_allclose(fused.scores, [0.45, 0.4])


def test_fuse_passes_averages_the_members_probabilities_over_the_union_of_crops():
    from revealnet_core.model.instance_completion import CompletedDetections

    def completed(prob, offset):
        box = np.array([[0.0, 0, 0, 10, 10, 10]])
        return CompletedDetections(box, np.array([0.9]), np.array([1]), [prob], [offset])

    a = completed(np.full((2, 2, 2), 0.9, np.float32), np.array([4, 4, 4]))
    b = completed(np.full((2, 2, 2), 0.3, np.float32), np.array([5, 4, 4]))
    fused = fuse_passes([a, b])
    np.testing.assert_array_equal(fused.offsets[0], [4, 4, 4])
    prob = fused.probs[0]
    assert prob.shape == (3, 2, 2)
    np.testing.assert_allclose(prob[:, 0, 0], [0.45, 0.6, 0.15])


def test_fuse_passes_needs_a_pass():
    with pytest.raises(ValueError, match='at least one pass'):
        fuse_passes([])


def test_inference_config_checks_augmentations():
    with pytest.raises(ValueError, match=r'augmentations must be one of \[1, 2, 4, 8\]'):
        InferenceConfig(augmentations=3)
    with pytest.raises(ValueError, match='cluster_iou'):
        InferenceConfig(cluster_iou=0.0)


@pytest.mark.parametrize('augmentations', [2, pytest.param(8, marks=pytest.mark.slow)])
def test_predictor_with_augmentations_returns_objects_inside_the_scene(augmentations):
    from dataclasses import replace

    predictor = untrained_predictor(score_threshold=0.0, max_objects=6)
    predictor.config = replace(predictor.config, augmentations=augmentations)
    dims = (40, 32, 24)
    tsdf = np.full(dims, 3.0, np.float32)
    tsdf[:, :, 1] = 0.0
    tsdf[10:20, 8:16, 2:12] = 0.0
    known = np.ones(dims, bool)
    grid = Grid((0.5, -1.0, 0.0), predictor.model.config.voxel_size_m, dims)
    objects = predictor.predict(tsdf, known, grid, None)
    assert 0 < len(objects) <= 6
    scores = [o.score for o in objects]
    assert scores == sorted(scores, reverse=True) and [o.id for o in objects] == list(
        range(len(objects))
    )
    vs = grid.voxel_size_m
    for o in objects:
        lo = np.rint((np.asarray(o.origin_m) - grid.origin_m) / vs).astype(int)
        assert (lo >= 0).all() and (lo + o.occupancy.shape <= np.asarray(dims)).all()
        assert (o.observed <= o.occupancy).all()
        assert (np.asarray(o.box_max_m) > np.asarray(o.box_min_m)).all()


def test_completed_detections_check_their_lengths():
    from revealnet_core.model.instance_completion import CompletedDetections

    with pytest.raises(ValueError, match='CompletedDetections of 1 scores'):
        CompletedDetections(np.zeros((1, 6)), np.ones(1), np.zeros(1, np.int64), [], [])
