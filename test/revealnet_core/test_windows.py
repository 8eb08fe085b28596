"""Large scenes in windows: the plan within the memory budget, and the merge across seams."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from revealnet_core.geometry.boxes import box_iou
from revealnet_core.geometry.grid import Grid
from revealnet_core.inference import untrained_predictor
from revealnet_core.inference.windows import (
    estimated_pass_mb,
    max_pass_voxels,
    merge_windows,
    plan_windows,
    Window,
    WindowObjects,
)
from revealnet_core.objects import CompletedObject

VOXEL_M = 0.05


@pytest.mark.parametrize(
    'dims,max_voxels,overlap',
    [
        ((300, 120, 40), 120 * 120 * 40, 30),
        ((320, 320, 56), 5_000_000, 54),
        ((641, 333, 50), 2_000_000, 40),
        ((90, 700, 30), 400_000, 25),
        ((200, 200, 48), 200 * 200 * 48, 50),
    ],
)
def test_windows_fit_the_budget_overlap_and_their_cores_tile_the_scene(dims, max_voxels, overlap):
    windows = plan_windows(dims, max_voxels, overlap)
    X, Y, Z = dims
    assert all(int(np.prod(w.hi - w.lo)) <= max_voxels for w in windows)
    assert all(w.lo[2] == 0 and w.hi[2] == Z for w in windows)
    covered = np.zeros((X, Y), int)
    in_core = np.zeros((X, Y), int)
    centres = np.stack(np.meshgrid(np.arange(X) + 0.5, np.arange(Y) + 0.5, indexing='ij'), -1)
    for w in windows:
        assert (w.lo >= 0).all() and (w.hi <= dims).all()
        covered[w.lo[0] : w.hi[0], w.lo[1] : w.hi[1]] += 1
        inside = (centres >= w.core_lo[:2]) & (centres < w.core_hi[:2])
        in_core += inside.all(-1)
        assert (w.core_lo >= w.lo).all() and (w.core_hi <= w.hi).all()
    assert (covered >= 1).all()
    assert (in_core == 1).all()  # the cores partition the floor plan
    # Neighbours overlap by at least `overlap`: a box of that size anywhere lies whole in some
    # window.
    rng = np.random.default_rng(0)
    for _ in range(200):
        lo = rng.integers(0, [X - overlap + 1, Y - overlap + 1])
        whole = [
            w
            for w in windows
            if (lo >= w.lo[:2]).all() and (lo + min(overlap, X, Y) <= w.hi[:2]).all()
        ]
        assert whole
    if max_voxels >= X * Y * Z:
        assert len(windows) == 1


def test_too_small_a_budget_is_a_clear_error():
    with pytest.raises(ValueError, match='raise inference.max_network_mb'):
        plan_windows((400, 400, 50), 60 * 60 * 50, 40)


def test_the_estimate_grows_with_the_voxels_and_the_budget_inverts_it():
    small = estimated_pass_mb((100, 100, 50), 16, 16)
    assert estimated_pass_mb((200, 100, 50), 16, 16) > small > 100
    n = max_pass_voxels(2048, 16, 16)
    assert (
        estimated_pass_mb((n, 1, 1), 16, 16) <= 2048 < estimated_pass_mb((n + 100, 1, 1), 16, 16)
    )


def _object(class_id, lo, hi, origin, score=0.9, extra=None):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    occ_lo = np.floor(lo).astype(int)
    occupancy = np.ones(np.ceil(hi).astype(int) - occ_lo, bool)
    return CompletedObject(
        id=0,
        class_id=class_id,
        score=score,
        box_min_m=origin + lo * VOXEL_M,
        box_max_m=origin + hi * VOXEL_M,
        origin_m=origin + occ_lo * VOXEL_M,
        voxel_size_m=VOXEL_M,
        occupancy=occupancy,
        observed=np.zeros_like(occupancy),
        extra=extra or {},
    )


# Ground-truth boxes of a 300 x 120 x 40 scene (voxels): in one window only, in an overlap,
# straddling the middle of an overlap, and as large as the overlap allows.
SCENE_DIMS = (300, 120, 40)
GT = [
    (1, (10, 10, 0), (40, 50, 20)),
    (2, (100, 20, 0), (120, 45, 15)),
    (3, (140, 60, 0), (165, 90, 30)),
    (4, (205, 5, 0), (230, 25, 10)),
    (5, (262, 80, 0), (295, 115, 35)),
    (3, (180, 30, 0), (208, 58, 22)),
]


def _fake_window_network(origin):
    """A stand-in for the network on one window: it finds every GT object the window shows,
    whole when inside, else the part inside (a cut object), with window-dependent jitter."""

    def predict_window(tsdf_vox, known, grid, keyframes, keep=None):
        w_lo = np.rint((np.asarray(grid.origin_m) - origin) / VOXEL_M)
        w_hi = w_lo + np.asarray(grid.dims)
        jitter = 0.01 * (w_lo[0] % 7 + 1)
        found = []
        for class_id, lo, hi in GT:
            a, b = np.maximum(lo, w_lo), np.minimum(hi, w_hi)
            if (b > a).all():
                found.append(_object(class_id, a + jitter, b - jitter, origin))
        return found

    return predict_window


def test_windowed_prediction_reports_every_object_once_and_whole():
    origin = np.array([1.0, -2.0, 0.0])
    grid = Grid(tuple(origin), VOXEL_M, SCENE_DIMS)
    predictor = untrained_predictor()
    predictor.model.config = replace(predictor.model.config, voxel_size_m=VOXEL_M)
    # Windows of at most 120 x 120 x 40 voxels overlapping by 2 m = 40 voxels (the largest box
    # is 35): four of 105 voxels along x.
    budget = estimated_pass_mb((120, 120, 40), 16, 16) + 0.01
    predictor.config = replace(predictor.config, max_network_mb=budget, window_overlap_m=2.0)
    windows = predictor.windows(grid)
    assert len(windows) == 4 and all((w.hi - w.lo)[0] <= 120 for w in windows)
    predictor._predict_window = _fake_window_network(origin)
    tsdf = np.zeros(SCENE_DIMS, np.float32)
    objects = predictor.predict(tsdf, np.ones(SCENE_DIMS, bool), grid, None)
    boxes = torch.tensor(np.array([np.concatenate([o.box_min_m, o.box_max_m]) for o in objects]))
    truth = torch.tensor(
        np.array(
            [
                np.concatenate(
                    [origin + np.multiply(lo, VOXEL_M), origin + np.multiply(hi, VOXEL_M)]
                )
                for _, lo, hi in GT
            ]
        )
    )
    iou = box_iou(truth, boxes).numpy()
    assert len(objects) == len(GT)
    assert (iou.max(axis=1) > 0.95).all()  # every object whole (none cut at a seam) ...
    assert sorted(iou.argmax(axis=1)) == list(range(len(GT)))  # ... and reported once
    assert [o.class_id for o in np.array(objects)[iou.argmax(axis=1)]] == [c for c, _, _ in GT]
    assert [o.id for o in objects] == list(range(len(objects)))
    for o in objects:  # offsets re-based on the scene grid
        np.testing.assert_allclose(origin + np.array(o.extra['offset_vox']) * VOXEL_M, o.origin_m)


def test_duplicates_from_two_windows_keep_the_one_with_more_context():
    origin = np.zeros(3)
    left = Window(
        np.array([0, 0, 0]), np.array([100, 50, 20]), np.zeros(3), np.array([70.0, 50, 20])
    )
    right = Window(
        np.array([40, 0, 0]),
        np.array([140, 50, 20]),
        np.array([70.0, 0, 0]),
        np.array([140.0, 50, 20]),
    )
    # One object in the overlap, centred just right of the core boundary: both windows see it
    # whole, and both centres lie within the core tolerance of both cores.
    a = _object(2, (62, 10, 0), (80, 30, 10), origin, score=0.95, extra={'w': 'left'})
    b = _object(2, (63, 10, 0), (80, 31, 10), origin, score=0.80, extra={'w': 'right'})
    # A different class at the same place is not a duplicate.
    c = _object(4, (62, 10, 0), (80, 30, 10), origin, score=0.5)
    merged = merge_windows(
        [WindowObjects(left, [a, c]), WindowObjects(right, [b])], origin, VOXEL_M, (140, 50, 20)
    )
    assert sorted(o.class_id for o in merged) == [2, 4]
    kept = next(o for o in merged if o.class_id == 2)
    # b is 23 voxels from its window's seam (x = 40), a 20 from its (x = 100): b saw more of the
    # room around the object and is kept despite its lower score.
    assert kept.extra['w'] == 'right' and kept.extra['window'] == 1
    # An object touching a seam is cut there and dropped.
    cut = _object(1, (85, 0, 0), (100, 20, 10), origin)
    assert merge_windows([WindowObjects(left, [cut])], origin, VOXEL_M, (140, 50, 20)) == []


@pytest.mark.slow
def test_the_shipped_network_on_windows_of_a_generated_room():
    """A generated room in windows: objects found, none doubled across windows."""
    from revealnet_core.data.synthetic.scene import generate_scene, SceneConfig
    from revealnet_core.inference import InferenceConfig, RevealNetPredictor

    sample = generate_scene(2000002, SceneConfig(render_width=160, render_height=120))
    predictor = RevealNetPredictor(InferenceConfig(augmentations=1))
    dims = sample.grid.dims
    # A 6 x 7 m room (127 x 152 voxels) in two windows along y, overlapping by 2 m.
    budget = estimated_pass_mb((dims[0], dims[1] // 2 + 50, dims[2]), 16, 16)
    predictor.config = replace(predictor.config, max_network_mb=budget, window_overlap_m=2.0)
    assert len(predictor.windows(sample.grid)) == 2
    objects = predictor.predict(sample.tsdf_vox, sample.known, sample.grid, sample.keyframes)
    assert len(objects) >= 3
    assert len({o.extra['window'] for o in objects}) >= 2
    boxes = torch.tensor(np.array([np.concatenate([o.box_min_m, o.box_max_m]) for o in objects]))
    iou = box_iou(boxes, boxes).numpy()
    for i, a in enumerate(objects):
        for j, b in enumerate(objects[:i]):
            if a.class_id == b.class_id and a.extra['window'] != b.extra['window']:
                assert iou[i, j] < 0.25
