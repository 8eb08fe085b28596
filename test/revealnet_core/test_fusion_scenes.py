"""Fused SDF and meshes of ray-cast analytic scenes (plane, sphere, box) against the truth."""

import numpy as np
import trimesh

from revealnet_core.data.synthetic.render import render_depth
from revealnet_core.data.synthetic.trajectory import look_at
from revealnet_core.fusion import TSDFConfig, TSDFVolume

H, W = 120, 160
K = np.array([[150.0, 0, (W - 1) / 2], [0, 150.0, (H - 1) / 2], [0, 0, 1.0]])
VOX = 0.02


def _fuse(mesh, poses):
    vol = TSDFVolume(TSDFConfig(voxel_size_m=VOX))
    for T in poses:
        depth, _ = render_depth(mesh, K, T, H, W)
        vol.integrate(depth, K, T)
    return vol


def _check_near_surface(vol, true_sdf_m, select):
    grid = vol.observed_grid()
    crop = vol.extract(grid)
    centres = grid.centers().reshape(-1, 3).numpy().astype(np.float64)
    truth_vox = true_sdf_m(centres).reshape(crop.tsdf_vox.shape) / VOX
    mask = crop.known & (np.abs(truth_vox) < 1.0) & select(centres).reshape(truth_vox.shape)
    assert mask.sum() > 200
    err = np.abs(crop.tsdf_vox[mask] - truth_vox[mask])
    assert err.max() < 0.5, err.max()
    return crop


def _check_mesh(vol, true_sdf_m):
    mesh = vol.extract_mesh()
    assert len(mesh.faces) > 100
    dist_vox = np.abs(true_sdf_m(np.asarray(mesh.vertices))) / VOX
    assert dist_vox.mean() < 0.25, dist_vox.mean()
    return mesh


def test_plane(tmp_path):
    # Floor z = 0 seen from about 1 m above, looking nearly straight down (two views).
    floor = trimesh.creation.box(extents=(20, 20, 0.2))
    floor.apply_translation([0, 0, -0.1])
    poses = [look_at((0, 0, 1.0), (0, 0.1, 0)), look_at((0.1, -0.1, 0.9), (0.1, 0.0, 0))]
    vol = _fuse(floor, poses)
    sdf = lambda p: p[:, 2]  # noqa: E731
    _check_near_surface(vol, sdf, lambda p: np.ones(len(p), bool))
    mesh = _check_mesh(vol, sdf)
    # Normals of the floor point up (towards the observed free space).
    assert np.mean(mesh.face_normals[:, 2]) > 0.99
    mesh.export(tmp_path / 'plane.ply')
    again = trimesh.load(tmp_path / 'plane.ply', process=False)
    np.testing.assert_allclose(again.vertices, mesh.vertices, atol=1e-6)


def test_sphere():
    r, c = 0.3, np.array([0.0, 0.0, 0.5])
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=r)
    sphere.apply_translation(c)
    eye = np.array([0.0, -1.2, 0.5])
    vol = _fuse(sphere, [look_at(eye, c)])
    sdf = lambda p: np.linalg.norm(p - c, axis=1) - r  # noqa: E731
    # Judge the cap facing the camera (within 35 degrees of the view axis).
    to_cam = (eye - c) / np.linalg.norm(eye - c)

    def facing(p):
        return (p - c) / np.linalg.norm(p - c, axis=1, keepdims=True) @ to_cam > np.cos(
            np.radians(35)
        )

    _check_near_surface(vol, sdf, facing)
    mesh = _check_mesh(vol, sdf)
    outward = np.einsum('ij,ij->i', mesh.face_normals, mesh.triangles_center - c)
    assert (outward > 0).mean() > 0.95


def test_box():
    lo, hi = np.array([-0.25, -0.2, 0.0]), np.array([0.25, 0.2, 0.4])
    box = trimesh.creation.box(extents=hi - lo)
    box.apply_translation((lo + hi) / 2)
    poses = [
        look_at((0.0, -1.0, 0.2), (0, 0, 0.2)),
        look_at((0.9, 0.0, 0.2), (0, 0, 0.2)),
        look_at((0.0, 0.0, 1.2), (0.0, 0.05, 0.2)),
    ]

    def sdf(p):
        q = np.abs(p - (lo + hi) / 2) - (hi - lo) / 2
        return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)

    def faces_seen(p):  # near the viewed faces (-y, +x, +z), > trunc + 1 voxel from edges
        q = np.abs(p - (lo + hi) / 2) - (hi - lo) / 2
        inner = lambda a, b: (q[:, a] < -0.08) & (q[:, b] < -0.08)  # noqa: E731
        return (
            ((p[:, 1] < 0) & inner(0, 2))
            | ((p[:, 0] > 0) & inner(1, 2))
            | ((p[:, 2] > 0.2) & inner(0, 1))
        )

    _check_near_surface(vol := _fuse(box, poses), sdf, faces_seen)
    _check_mesh(vol, sdf)


def test_mesh_drops_false_crossings_but_keeps_ramps():
    from revealnet_core.fusion.mesh import mesh_from_tsdf

    x = np.arange(10, dtype=np.float32)[:, None, None] * np.ones((1, 6, 6), np.float32)
    known = np.ones((10, 6, 6), bool)
    ramp = 4.5 - x  # unit-slope SDF, surface at x = 4.5
    jump = np.where(x < 5, 3.0, -3.0).astype(np.float32)  # +trunc next to -trunc: no surface
    kept = mesh_from_tsdf(ramp, known, None, (0.0, 0.0, 0.0), 1.0, max_step=2.5)
    assert len(kept.faces) > 0
    np.testing.assert_allclose(kept.vertices[:, 0], 5.0)  # index 4.5 -> centre 4.5 + 0.5
    assert len(mesh_from_tsdf(jump, known, None, (0.0, 0.0, 0.0), 1.0, max_step=2.5).faces) == 0
    assert len(mesh_from_tsdf(jump, known, None, (0.0, 0.0, 0.0), 1.0).faces) > 0
