"""Synthetic scenes: furniture, rooms, trajectories, sensor model, and generated samples."""

import dataclasses
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from revealnet_core.data.sample import load_sample, paste_mask, save_sample
from revealnet_core.data.splits import SPLIT_SEEDS, split_seeds
from revealnet_core.data.synthetic import furniture, sensor
from revealnet_core.data.synthetic.rooms import (
    Footprint,
    footprints_overlap,
    make_room,
    RoomConfig,
)
from revealnet_core.data.synthetic.scene import (
    build_scene_mesh,
    generate_scene,
    SCAN_KEYFRAMES,
    SceneConfig,
)
from revealnet_core.data.synthetic.trajectory import free_mask, look_at, make_trajectory

SMALL = SceneConfig(
    render_width=96,
    render_height=72,
    num_frames=12,
    keyframes=replace(SCAN_KEYFRAMES, max_keyframes=8),
    room=RoomConfig(min_size_m=3.0, max_size_m=3.6, max_objects=6, max_clutter=1),
)


def _inside_any_part(points, model, depth_m=0.01):
    """Points at least ``depth_m`` inside one of the model's convex parts."""
    inside = np.zeros(len(points), bool)
    for part in model.parts:
        eq = ConvexHull(part.vertices).equations  # (n . x + d <= 0 inside)
        dist = points @ eq[:, :3].T + eq[:, 3]
        inside |= np.all(dist < -depth_m, axis=1)
    return inside


def test_every_sub_type_builds_on_the_floor_with_thin_parts():
    rng = np.random.default_rng(0)
    for class_id, kinds in furniture.KINDS.items():
        for kind in kinds:
            m = furniture.make_object(class_id, rng, kind)
            lo, hi = m.bounds_m
            assert m.kind == kind and m.class_id == class_id
            assert abs(lo[2]) < 1e-9 and np.allclose((lo[:2] + hi[:2]) / 2, 0, atol=1e-9)
            assert 0.1 < hi[2] <= 2.0, (kind, hi[2])
            for p in m.parts:  # every part is a closed convex solid
                assert ConvexHull(p.vertices).volume > 0
    legs = [
        p
        for p in furniture.make_object(1, rng, 'table_rect').parts
        if p.role == furniture.ROLE_FRAME
    ]
    widths = [np.ptp(p.vertices[:, 0]) for p in legs]
    assert min(widths) <= 0.06 + 1e-9 and min(widths) >= 0.03 - 1e-9
    with pytest.raises(ValueError, match='sub-type'):
        furniture.make_object(5, rng, 'table_rect')


def test_footprint_overlap_sat():
    a = Footprint(np.array([0.0, 0.0]), np.array([1.0, 0.5]), 0.0)
    b = Footprint(np.array([2.05, 0.0]), np.array([1.0, 0.5]), 0.0)
    assert not footprints_overlap(a, b)
    assert footprints_overlap(a, b, margin_m=0.1)
    c = Footprint(np.array([1.6, 1.1]), np.array([0.5, 0.5]), np.pi / 4)  # diamond near corner
    assert not footprints_overlap(a, c)
    d = Footprint(np.array([1.3, 0.9]), np.array([0.5, 0.5]), np.pi / 4)
    assert footprints_overlap(a, d)


@pytest.mark.parametrize('seed', [0, 1, 2, 3])
def test_rooms_objects_do_not_intersect(seed):
    room = make_room(np.random.default_rng(seed))
    W, D = room.size_m
    assert 3.0 <= W <= 8.0 and 3.0 <= D <= 8.0
    n_class = sum(o.model.class_id >= 0 for o in room.objects)
    assert 4 <= n_class <= 15
    yaws = set()
    for i, a in enumerate(room.objects):
        lo, hi = a.model.bounds_m
        assert lo[0] >= -1e-6 and lo[1] >= -1e-6 and hi[0] <= W + 1e-6 and hi[1] <= D + 1e-6
        yaws.add(round(a.footprint.yaw_rad, 3))
        mesh = a.model.mesh()
        pts = np.concatenate(
            [mesh.sample(400, seed=i) if hasattr(mesh, 'sample') else mesh.vertices, mesh.vertices]
        )
        for j, b in enumerate(room.objects):
            if i != j:
                assert not _inside_any_part(pts, b.model).any(), (seed, a.model.kind, b.model.kind)
        if a.supported_by >= 0:
            parent = room.objects[a.supported_by]
            assert lo[2] >= parent.model.top_z_m
    # Walls have gaps: a door (floor-level) opening exists.
    assert len(room.door_zones) == 1
    assert len(yaws) > 1


def test_look_at_is_rigid_and_points_at_target():
    T = look_at(np.array([1.0, 2.0, 1.5]), np.array([3.0, 2.0, 0.5]), roll_rad=0.02)
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) > 0
    d = np.array([2.0, 0.0, -1.0]) / np.sqrt(5)
    np.testing.assert_allclose(R[:, 2], d, atol=1e-12)
    assert R[2, 1] < 0  # image y (down) points down in the world


def test_trajectory_height_free_space_and_smoothness():
    room = make_room(np.random.default_rng(4))
    poses = make_trajectory(np.random.default_rng(5), room, 50)
    z = poses[:, 2, 3]
    assert z.min() >= 1.0 - 1e-9 and z.max() <= 1.7 + 1e-9
    assert free_mask(room, poses[:, :2, 3], 0.05).mean() > 0.9
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    assert steps.max() < 0.5
    for T in poses:
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)


def test_fast_renderer_matches_render_depth():
    from revealnet_core.data.synthetic.render import render_depth

    room = make_room(np.random.default_rng(6), RoomConfig(max_size_m=4.0))
    scene = build_scene_mesh(room, np.random.default_rng(0))
    K = SMALL.intrinsics()
    T = make_trajectory(np.random.default_rng(1), room, 3)[1]
    fast = sensor.FrameRenderer(scene.mesh, K, 72, 96)
    d, f, dirs = fast.render(T)
    d_ref, f_ref = render_depth(scene.mesh, K, T, 72, 96)
    np.testing.assert_array_equal(f, f_ref)
    np.testing.assert_allclose(d, d_ref, atol=1e-5)
    assert (d > 0).mean() > 0.9


def test_depth_noise_grows_with_z_squared_and_grazing_pixels_drop():
    cfg = sensor.SensorConfig(dropout_probability=0.0, max_holes=0)
    rng = np.random.default_rng(0)
    errs = []
    for z in (1.0, 3.0):
        depth = np.full((200, 200), z, np.float32)
        noisy = sensor.noisy_depth(depth, np.ones_like(depth), rng, cfg)
        errs.append(np.std(noisy - depth))
    expect = [
        cfg.depth_noise_base_m + cfg.depth_noise_quad_per_m * (z - 0.4) ** 2 for z in (1.0, 3.0)
    ]
    np.testing.assert_allclose(errs, expect, rtol=0.05)
    cos = np.full((50, 50), 0.05)
    cos[:, 25:] = 0.9
    noisy = sensor.noisy_depth(np.full((50, 50), 2.0, np.float32), cos, rng, cfg)
    assert (noisy[:, :25] == 0).all() and (noisy[:, 25:] > 0).all()
    drop = sensor.noisy_depth(
        np.full((100, 100), 2.0, np.float32),
        np.ones((100, 100)),
        rng,
        sensor.SensorConfig(dropout_probability=0.2, max_holes=0),
    )
    assert 0.15 < (drop == 0).mean() < 0.25
    far = sensor.noisy_depth(np.full((4, 4), 5.0, np.float32), np.ones((4, 4)), rng, cfg)
    assert (far == 0).all()


def test_palettes_overlap_between_classes():
    shared = [set(p) for p in sensor.CLASS_PALETTES]
    assert all(any(shared[i] & shared[j] for j in range(8) if j != i) for i in range(8))


def test_generated_scene_is_valid_and_deterministic(tmp_path):
    sample = generate_scene(7, SMALL)
    g = sample.grid
    v = g.voxel_size_m
    assert np.allclose(np.asarray(g.origin_m) / v, np.round(np.asarray(g.origin_m) / v))
    assert g.dims[2] == 48 and sample.tsdf_vox.shape == g.dims
    assert sample.known.any() and 0 < len(sample.keyframes) <= SMALL.keyframes.max_keyframes
    assert sample.keyframes.images.shape[1:] == (120, 160, 3)
    assert len(sample.objects) >= 1
    near = []
    for o in sample.objects:
        assert 0 <= o.class_id < 8
        assert o.observed.shape == o.complete.shape
        assert not (o.observed & ~o.complete).any()  # observed is a subset
        assert o.observed_fraction == pytest.approx(o.observed.sum() / o.complete.sum())
        assert o.observed_fraction >= SMALL.min_observed_fraction
        # The box contains the masks: every voxel overlaps it, and it spans the masks' extent.
        idx = np.argwhere(o.complete) + o.offset_vox
        lo_m = np.asarray(g.origin_m) + idx * v
        assert np.all(lo_m <= o.box_m[3:] + 1e-9) and np.all(lo_m + v >= o.box_m[:3] - 1e-9)
        assert np.all(idx.min(0) == np.floor((o.box_m[:3] - g.origin_m) / v + 1e-9))
        # Observed voxels are where the scan saw a surface.
        full_obs = paste_mask(o.observed, o.offset_vox, g.dims)
        assert sample.known[full_obs].all()
        near.append(np.abs(sample.tsdf_vox[full_obs]))
    # ... near the fused zero crossing (projective distance and noise widen the band).
    near = np.concatenate(near)
    assert np.mean(near < 1.0) > 0.6 and np.mean(near < 2.0) > 0.85
    # Same seed, same bytes; another seed, another scene.
    save_sample(tmp_path / 'a.npz', sample)
    save_sample(tmp_path / 'b.npz', generate_scene(7, SMALL))
    assert (tmp_path / 'a.npz').read_bytes() == (tmp_path / 'b.npz').read_bytes()
    other = generate_scene(8, SMALL)
    assert other.grid != g or not np.array_equal(other.tsdf_vox, sample.tsdf_vox)
    again = load_sample(tmp_path / 'a.npz')
    np.testing.assert_array_equal(again.tsdf_vox, sample.tsdf_vox)


def test_filled_ground_truth_contains_surface():
    cfg = dataclasses.replace(SMALL, filled_gt=True, num_frames=4)
    filled = generate_scene(3, cfg)
    surface = generate_scene(3, dataclasses.replace(cfg, filled_gt=False))
    assert len(filled.objects) == len(surface.objects)
    grew = 0
    for a, b in zip(filled.objects, surface.objects):
        assert a.complete.shape == b.complete.shape
        assert not (b.complete & ~a.complete).any()
        grew += int(a.complete.sum() > b.complete.sum())
    assert grew >= 1 or not filled.objects


def test_splits_are_disjoint():
    ranges = list(SPLIT_SEEDS.values())
    for i, a in enumerate(ranges):
        for b in ranges[i + 1 :]:
            assert a.stop <= b.start or b.stop <= a.start
    assert split_seeds('test', 3) == [2_000_000, 2_000_001, 2_000_002]
    assert split_seeds('train', 2, first=3000) == [3000, 3001]
    assert split_seeds('val', 1, first=99_999) == [1_099_999]
    with pytest.raises(ValueError, match='split'):
        split_seeds('holdout', 1)
    with pytest.raises(ValueError, match='num_scenes'):
        split_seeds('val', 2, first=99_999)  # past the split's last seed
    with pytest.raises(ValueError, match='first'):
        split_seeds('train', 1, first=-1)
