"""Tests of the ray-cast depth renderer against analytic depths."""

import numpy as np
import pytest
import trimesh

from revealnet_core.data.synthetic.render import render_depth


def _K(f=50.0, w=32, h=24):
    return np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])


def test_plane_depth_is_optical_z_not_ray_length():
    # A large wall at world z = 3 seen by a camera at the origin looking along +z.
    wall = trimesh.creation.box(extents=(100, 100, 0.01))
    wall.apply_translation([0, 0, 3.005])
    depth, face = render_depth(wall, _K(), np.eye(4), 24, 32)
    assert depth.shape == (24, 32) and depth.dtype == np.float32
    assert face.dtype == np.int64
    np.testing.assert_allclose(depth, 3.0, atol=1e-4)
    assert (face >= 0).all()


def test_rotated_camera_and_misses():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.5)
    # Camera at (0, -3, 0) looking along world +y: optical z = world y, optical y = -world z.
    T = np.eye(4)
    T[:3, :3] = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=float)
    T[:3, 3] = [0, -3, 0]
    K = _K()
    depth, face = render_depth(sphere, K, T, 24, 32)
    v, u = np.mgrid[0:24, 0:32]
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    # Ray p = t (x, y, 1) from the camera, sphere centre at optical (0, 0, 3), radius 0.5.
    a = x * x + y * y + 1
    disc = 9 - a * (9 - 0.25)
    hit = disc > 1e-3
    t_true = (3 - np.sqrt(np.clip(disc, 0, None))) / a
    assert ((depth > 0) == (face >= 0)).all()
    assert (depth[~hit] == 0).all() and (face[~hit] == -1).all()
    strong = disc > 0.05
    np.testing.assert_allclose(depth[strong], t_true[strong], atol=3e-3)


def test_bad_intrinsics():
    box = trimesh.creation.box()
    with pytest.raises(ValueError, match='K'):
        render_depth(box, np.eye(4), np.eye(4), 4, 4)
