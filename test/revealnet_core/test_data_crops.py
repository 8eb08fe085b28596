"""Training crops: object selection, view selection and augmentation consistency."""

from dataclasses import replace

import numpy as np
import pytest

from revealnet_core.data.crops import (
    collate_crops,
    CropConfig,
    CropDataset,
    CropSampler,
    make_crop,
)
from revealnet_core.data.sample import ObjectAnnotation, save_sample, SceneSample
from revealnet_core.data.synthetic.rooms import RoomConfig
from revealnet_core.data.synthetic.scene import generate_scene, SCAN_KEYFRAMES, SceneConfig
from revealnet_core.geometry.augmentation import augment_array, augmentation_matrix_vox
from revealnet_core.geometry.grid import Grid
from revealnet_core.objects import Keyframes

SMALL = SceneConfig(
    render_width=96,
    render_height=72,
    num_frames=16,
    keyframes=replace(SCAN_KEYFRAMES, max_keyframes=10),
    room=RoomConfig(min_size_m=3.0, max_size_m=3.6, max_objects=6, max_clutter=1),
)
CROP = CropConfig(size_vox=(64, 56, 48))


@pytest.fixture(scope='module')
def scene_path(tmp_path_factory):
    path = tmp_path_factory.mktemp('scenes') / 'scene.npz'
    save_sample(path, generate_scene(11, SMALL))
    return str(path)


def _project(kf: Keyframes, i: int, points: np.ndarray):
    T = kf.T_world_cam[i]
    p = (points - T[:3, 3]) @ T[:3, :3]
    K = kf.K[i].astype(np.float64)
    u = K[0, 0] * p[:, 0] / p[:, 2] + K[0, 2]
    v = K[1, 1] * p[:, 1] / p[:, 2] + K[1, 2]
    return u, v, p[:, 2]


def test_augment_array_matches_voxel_matrix():
    rng = np.random.default_rng(0)
    a = rng.random((5, 4, 3))
    for flip in (False, True):
        for turns in range(4):
            M, dims = augmentation_matrix_vox(a.shape, flip, turns)
            b = augment_array(a, flip, turns)
            assert b.shape == dims
            for idx in np.ndindex(a.shape):
                c = M[:3, :3] @ (np.array(idx) + 0.5) + M[:3, 3]
                assert b[tuple(np.floor(c).astype(int))] == a[idx]


@pytest.mark.parametrize('flip', [False, True])
@pytest.mark.parametrize('turns', [0, 1, 2, 3])
def test_crop_augmentation_is_consistent(scene_path, flip, turns):
    from revealnet_core.data.sample import load_sample

    sample = load_sample(scene_path)
    obj = max(sample.objects, key=lambda o: o.observed.sum())
    start = obj.offset_vox - 4
    start[2] = 0
    base = make_crop(sample, start, CROP)
    aug = make_crop(sample, start, CROP, flip_x=flip, quarter_turns=turns)
    assert len(base.classes) >= 1 and len(base.keyframes) >= 1
    np.testing.assert_array_equal(aug.classes, base.classes)
    M, dims = augmentation_matrix_vox(CROP.size_vox, flip, turns)
    assert aug.input.shape == (2,) + dims and aug.complete.shape[1:] == dims
    np.testing.assert_array_equal(aug.input, augment_array(base.input, flip, turns))
    np.testing.assert_array_equal(aug.observed, augment_array(base.observed, flip, turns))
    v = base.grid.voxel_size_m
    for n in range(len(aug.classes)):
        # Boxes follow the masks: every mask voxel overlaps its box.
        for crop in (base, aug):
            idx = np.argwhere(crop.complete[n])
            box = crop.boxes_vox[n]
            assert np.all(idx <= box[3:] + 1e-4) and np.all(idx + 1 >= box[:3] - 1e-4)
    # World consistency: A maps each crop voxel centre to its augmented voxel centre.
    A = aug.A_aug_world
    np.testing.assert_allclose(A[:3, :3] @ A[:3, :3].T, np.eye(3), atol=1e-12)
    idx = np.argwhere(base.observed.any(axis=0))
    assert len(idx) > 10
    world = np.asarray(base.grid.origin_m) + (idx + 0.5) * v
    world_aug = world @ A[:3, :3].T + A[:3, 3]
    idx_aug = np.floor((world_aug - np.asarray(aug.grid.origin_m)) / v).astype(int)
    assert aug.observed.any(axis=0)[tuple(idx_aug.T)].all()
    np.testing.assert_array_equal(
        aug.input[:, idx_aug[:, 0], idx_aug[:, 1], idx_aug[:, 2]],
        base.input[:, idx[:, 0], idx[:, 1], idx[:, 2]],
    )
    # Keyframes: rigid poses that see every augmented voxel at the same depth and pixel content.
    kb, ka = base.keyframes, aug.keyframes
    assert len(ka) == len(kb) <= CROP.max_views
    seen = 0
    for i in range(len(kb)):
        T = ka.T_world_cam[i]
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
        assert np.linalg.det(T[:3, :3]) > 0
        u, w, z = _project(kb, i, world)
        ua, wa, za = _project(ka, i, world_aug)
        np.testing.assert_allclose(za, z, atol=1e-9)
        H, W = kb.depths_m.shape[1:]
        ok = (z > 0) & (np.rint(u) >= 0) & (np.rint(u) < W) & (np.rint(w) >= 0) & (np.rint(w) < H)
        ui, wi = np.rint(u[ok]).astype(int), np.rint(w[ok]).astype(int)
        uai, wai = np.rint(ua[ok]).astype(int), np.rint(wa[ok]).astype(int)
        np.testing.assert_allclose(ua[ok], (W - 1 - u[ok]) if flip else u[ok], atol=1e-6)
        np.testing.assert_array_equal(ka.images[i][wai, uai], kb.images[i][wi, ui])
        np.testing.assert_array_equal(ka.depths_m[i][wai, uai], kb.depths_m[i][wi, ui])
        # The keyframe's depth matches the voxel's depth where it sees it.
        seen += int(np.sum(np.abs(kb.depths_m[i][wi, ui] - z[ok]) < 2 * v))
    assert seen > 0


def _line_sample(length_vox: int = 10) -> SceneSample:
    v = 0.1
    grid = Grid((0.0, 0.0, 0.0), v, (20, 4, 4))
    complete = np.ones((length_vox, 1, 1), bool)
    obj = ObjectAnnotation(
        2,
        np.array([0.0, 0.1, 0.1, length_vox * v, 0.2, 0.2]),
        np.array([0, 1, 1]),
        complete,
        complete.copy(),
        1.0,
    )
    kf = Keyframes.empty(6, 8)
    return SceneSample(
        'line', grid, np.full(grid.dims, 3.0, np.float32), np.ones(grid.dims, bool), kf, [obj]
    )


def test_objects_need_half_their_voxels_inside():
    sample = _line_sample()
    cfg = CropConfig(size_vox=(8, 4, 4), max_views=0)
    inside = make_crop(sample, (4, 0, 0), cfg)  # 6 of 10 voxels inside
    assert inside.classes.tolist() == [2]
    assert inside.complete.sum() == 6
    np.testing.assert_allclose(inside.boxes_vox[0], [0, 1, 1, 6, 2, 2], atol=1e-5)
    outside = make_crop(sample, (6, 0, 0), cfg)  # 4 of 10 inside
    assert len(outside.classes) == 0 and outside.complete.shape == (0, 8, 4, 4)
    padded = make_crop(sample, (16, -1, 0), cfg)  # leaves the scene: padded as unobserved
    assert (padded.input[1, 4:] == 0).all() and (padded.input[0, 4:] == -3).all()
    assert (padded.input[1, :4, 1:] == 1).all()


def test_sampler_dataset_and_collate(scene_path):
    sampler = CropSampler([scene_path], CROP)
    crops = [sampler.sample(np.random.default_rng(s)) for s in range(4)]
    again = sampler.sample(np.random.default_rng(2))
    np.testing.assert_array_equal(again.input, crops[2].input)
    for c in crops:
        assert c.input.shape[0] == 2 and c.input.dtype == np.float32
        assert set(np.unique(c.input[1])) <= {0.0, 1.0}
        assert np.all(c.input[0][c.input[1] == 0] == -3)
        assert len(c.keyframes) <= CROP.max_views
        assert len(c.classes) == len(c.boxes_vox) == len(c.complete)
    assert sum(len(c.classes) for c in crops) >= 2  # biased towards objects
    ds = CropDataset([scene_path], length=3, config=CropConfig(size_vox=(64, 64, 48)))
    batch = collate_crops([ds[0], ds[1]])
    assert tuple(batch['input'].shape) == (2, 2, 64, 64, 48)
    assert len(batch['keyframes']) == 2 and len(batch['boxes_vox']) == 2
    with pytest.raises(IndexError):
        ds[3]
    with pytest.raises(ValueError, match='sample_paths'):
        CropSampler([])
