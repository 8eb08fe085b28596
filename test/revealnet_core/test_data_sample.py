"""Sample format round trip and validation, paste_mask, and GT voxelisation vs naive references."""

import zipfile

import numpy as np
import pytest

from revealnet_core.data.sample import (
    load_sample,
    ObjectAnnotation,
    paste_mask,
    save_sample,
    SceneSample,
)
from revealnet_core.data.voxelize import lattice_offset, surface_points, voxelize_mesh
from revealnet_core.geometry.grid import Grid
from revealnet_core.objects import Keyframes


def _tiny_sample() -> SceneSample:
    rng = np.random.default_rng(0)
    v = 0.05
    grid = Grid((-0.5, 0.25, -0.15), v, (6, 5, 4))
    tsdf = rng.uniform(-3, 3, grid.dims).astype(np.float32)
    known = rng.random(grid.dims) < 0.7
    kf = Keyframes(
        rng.integers(0, 255, (2, 4, 5, 3), dtype=np.uint8),
        rng.random((2, 4, 5)).astype(np.float32),
        np.tile(np.eye(3, dtype=np.float32), (2, 1, 1)),
        np.tile(np.eye(4), (2, 1, 1)),
    )
    c0 = rng.random((2, 3, 2)) < 0.5
    c1 = rng.random((1, 2, 3)) < 0.5
    objs = [
        ObjectAnnotation(
            3,
            np.array([0, 0, 0, 1, 1, 1.0]),
            np.array([1, 0, 2]),
            c0,
            c0 & (rng.random(c0.shape) < 0.5),
            0.25,
        ),
        ObjectAnnotation(
            6, np.array([-1, 0, 0, 1, 2, 3.0]), np.array([0, 3, 1]), c1, np.zeros_like(c1), 0.0
        ),
    ]
    return SceneSample('tiny', grid, tsdf, known, kf, objs)


def test_save_load_round_trip(tmp_path):
    s = _tiny_sample()
    path = tmp_path / 'a.npz'
    save_sample(path, s)
    r = load_sample(path)
    assert r.name == 'tiny' and r.grid == s.grid
    np.testing.assert_array_equal(r.tsdf_vox, s.tsdf_vox)
    np.testing.assert_array_equal(r.known, s.known)
    np.testing.assert_array_equal(r.keyframes.images, s.keyframes.images)
    np.testing.assert_array_equal(r.keyframes.T_world_cam, s.keyframes.T_world_cam)
    assert len(r.objects) == 2
    for a, b in zip(r.objects, s.objects):
        assert a.class_id == b.class_id and a.observed_fraction == b.observed_fraction
        np.testing.assert_array_equal(a.complete, b.complete)
        np.testing.assert_array_equal(a.observed, b.observed)
        np.testing.assert_array_equal(a.offset_vox, b.offset_vox)
        np.testing.assert_array_equal(a.box_m, b.box_m)
    # Plain numpy reads it without pickle.
    with np.load(path, allow_pickle=False) as data:
        assert int(data['format_version']) == 1
    # Deterministic bytes, no temporary file left behind.
    save_sample(tmp_path / 'b.npz', s)
    assert (tmp_path / 'a.npz').read_bytes() == (tmp_path / 'b.npz').read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['a.npz', 'b.npz']


def test_load_errors_name_file_and_key(tmp_path):
    with pytest.raises(ValueError, match='no such'):
        load_sample(tmp_path / 'missing.npz')
    bad = tmp_path / 'garbage.npz'
    bad.write_bytes(b'not a zip at all')
    with pytest.raises(ValueError, match='garbage.npz'):
        load_sample(bad)
    good = tmp_path / 'good.npz'
    save_sample(good, _tiny_sample())
    truncated = tmp_path / 'truncated.npz'
    truncated.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    with pytest.raises(ValueError, match='truncated.npz'):
        load_sample(truncated)
    # A file lacking one key.
    partial = tmp_path / 'partial.npz'
    with np.load(good) as data:
        arrays = {k: data[k] for k in data.files if k != 'kf_K'}
    np.savez(partial, **arrays)
    with pytest.raises(ValueError, match=r"partial.npz.*'kf_K'"):
        load_sample(partial)
    # A key with the wrong shape.
    arrays['kf_K'] = np.zeros((2, 3, 3), np.float32)
    arrays['obj_dims'] = np.zeros((5, 3), np.int64)
    np.savez(partial, **arrays)
    with pytest.raises(ValueError, match="'obj_dims'"):
        load_sample(partial)
    assert zipfile.is_zipfile(good)


def test_paste_mask_clips_against_naive():
    rng = np.random.default_rng(1)
    mask = rng.random((3, 4, 2)) < 0.6
    dims = (5, 5, 3)
    for offset in ([0, 0, 0], [-1, 2, 1], [3, -2, 2], [6, 0, 0]):
        out = paste_mask(mask, offset, dims)
        ref = np.zeros(dims, bool)
        for i, j, k in np.argwhere(mask):
            p = np.array([i, j, k]) + offset
            if np.all(p >= 0) and np.all(p < dims):
                ref[tuple(p)] = True
        np.testing.assert_array_equal(out, ref)
    with pytest.raises(ValueError, match='offset_vox'):
        paste_mask(mask, [1, 2], dims)


def test_voxelize_axis_aligned_box_matches_analytic():
    import trimesh

    v = 0.1
    lo, hi = np.array([0.12, 0.31, 0.05]), np.array([0.58, 0.52, 0.26])
    box = trimesh.creation.box(bounds=np.stack([lo, hi]))
    offset, mask = voxelize_mesh(box.vertices, box.faces, v)
    i0, i1 = np.floor(lo / v).astype(int), np.floor(hi / v).astype(int)
    np.testing.assert_array_equal(offset, i0)
    assert mask.shape == tuple(i1 - i0 + 1)
    # Surface voxels: the shell of the index box; the interior stays empty.
    ref = np.ones(mask.shape, bool)
    ref[1:-1, 1:-1, 1:-1] = False
    np.testing.assert_array_equal(mask, ref)
    _, filled = voxelize_mesh(box.vertices, box.faces, v, filled=True)
    assert filled.all()


def test_surface_points_spacing_and_vertices():
    verts = np.array([[0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]])
    pts = surface_points(verts, np.array([[0, 1, 2]]), 0.25)
    # n = ceil(longest edge sqrt(2) / 0.25) = 6 subdivisions: (n + 1)(n + 2) / 2 lattice points.
    assert len(pts) == 28
    assert np.all(pts[:, 2] == 0) and np.all(pts[:, :2].sum(axis=1) <= 1 + 1e-12)
    for corner in verts:
        assert np.any(np.all(np.isclose(pts, corner), axis=1))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(len(pts)) * 9
    assert d.min(axis=1).max() <= 0.25


def test_lattice_offset():
    np.testing.assert_array_equal(lattice_offset((-0.5, 0.25, 0.0), 0.05), [-10, 5, 0])
    with pytest.raises(ValueError, match='lattice'):
        lattice_offset((0.01, 0, 0), 0.05)
