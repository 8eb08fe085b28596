"""TSDF fusion against a naive per-voxel Curless & Levoy reference, growth, region and cap."""

import math

import numpy as np
import pytest
import torch

from revealnet_core.data.synthetic.trajectory import look_at
from revealnet_core.fusion import TSDFConfig, TSDFVolume, VolumeMemoryError
from revealnet_core.fusion.tsdf import CHUNK_VOXELS
from revealnet_core.geometry import Grid
from revealnet_core.model.network_input import network_input

K_SMALL = np.array([[14.0, 0, 9.5], [0, 14.0, 7.5], [0, 0, 1.0]])


def naive_fuse(cfg: TSDFConfig, grid: Grid, frames) -> tuple[np.ndarray, np.ndarray]:
    """Per-voxel Python loop: returns (tsdf metres, weight) on ``grid``."""
    X, Y, Z = grid.dims
    tsdf = np.zeros((X, Y, Z))
    weight = np.zeros((X, Y, Z))
    trunc = cfg.truncation_m
    for depth, K, T in frames:
        H, W = depth.shape
        R, t = T[:3, :3], T[:3, 3]
        for i in range(X):
            for j in range(Y):
                for k in range(Z):
                    c = np.asarray(grid.origin_m) + (np.array([i, j, k]) + 0.5) * grid.voxel_size_m
                    x, y, z = R.T @ (c - t)
                    if z <= cfg.min_depth_m:
                        continue
                    u = math.floor(K[0, 0] * x / z + K[0, 2] + 0.5)
                    v = math.floor(K[1, 1] * y / z + K[1, 2] + 0.5)
                    if not (0 <= u < W and 0 <= v < H):
                        continue
                    d = float(depth[v, u])
                    if not (np.isfinite(d) and cfg.min_depth_m <= d <= cfg.max_depth_m):
                        continue
                    sdf = d - z
                    if sdf < -trunc:
                        continue
                    s = min(sdf, trunc)
                    w = weight[i, j, k]
                    tsdf[i, j, k] = (tsdf[i, j, k] * w + s) / (w + 1)
                    weight[i, j, k] = min(w + 1, cfg.max_weight)
    return tsdf, weight


def _random_frames(rng, n, H=16, W=20):
    frames = []
    for _ in range(n):
        eye = rng.uniform([-0.2, -0.9, 0.3], [0.2, -0.7, 0.7])
        T = look_at(eye, rng.uniform([-0.1, 0.0, 0.4], [0.1, 0.2, 0.6]))
        depth = rng.uniform(0.4, 1.3, (H, W)).astype(np.float32)
        depth[rng.random((H, W)) < 0.1] = 0.0
        depth[0, 0], depth[1, 1], depth[2, 2], depth[3, 3] = np.nan, np.inf, 5.0, 0.05
        frames.append((depth, K_SMALL, T))
    return frames


CFG_TINY = TSDFConfig(
    voxel_size_m=0.1,
    truncation_voxels=2.0,
    max_depth_m=1.25,
    max_weight=2.0,
    bounds_min_m=(-0.5, -0.3, 0.0),
    bounds_max_m=(0.5, 0.7, 1.0),
)
GRID_TINY = Grid((-0.5, -0.3, 0.0), 0.1, (10, 10, 10))


KERNELS = ('numba', 'torch')  # the CPU kernel and the CUDA one, both run here on the CPU


@pytest.mark.parametrize('kernel', KERNELS)
def test_fast_path_equals_naive_reference(kernel):
    frames = _random_frames(np.random.default_rng(0), 3)
    vol = TSDFVolume(CFG_TINY, kernel=kernel)
    for f in frames:
        vol.integrate(*f)
    ref_tsdf, ref_w = naive_fuse(CFG_TINY, GRID_TINY, frames)
    crop = vol.extract(GRID_TINY)
    assert (ref_w > 0).sum() > 100 and (ref_w == 0).sum() > 50  # a real mix
    np.testing.assert_array_equal(crop.weight, ref_w.astype(np.float32))  # weight cap 2 hit
    np.testing.assert_array_equal(crop.known, ref_w > 0)  # known == observed frustum
    expected_vox = np.where(ref_w > 0, ref_tsdf / 0.1, -2.0)
    np.testing.assert_allclose(crop.tsdf_vox, expected_vox, atol=1e-5)


def test_free_space_is_known_and_positive_truncation():
    cfg = TSDFConfig(
        voxel_size_m=0.1, bounds_min_m=(-0.5, -0.5, 0.0), bounds_max_m=(0.5, 0.5, 1.5)
    )
    vol = TSDFVolume(cfg)
    vol.integrate(np.full((16, 20), 1.2, np.float32), K_SMALL, np.eye(4))
    crop = vol.extract(Grid((-0.1, -0.1, 0.0), 0.1, (2, 2, 15)))
    # Centres z = 0.05 .. 1.45: not observed before min depth 0.1 and beyond 1.2 + 0.3.
    assert not crop.known[:, :, 0].any()
    np.testing.assert_allclose(crop.tsdf_vox[0, 0, 1:9], 3.0)  # free space: +trunc
    np.testing.assert_allclose(
        crop.tsdf_vox[0, 0, 9:15], [2.5, 1.5, 0.5, -0.5, -1.5, -2.5], atol=1e-4
    )
    assert crop.known[:, :, 1:].all()
    below = vol.extract(Grid((-0.1, -0.1, -0.2), 0.1, (2, 2, 4)))
    net = network_input(below.tsdf_vox, below.known)
    assert net.shape == (2, 2, 2, 4) and net.dtype == np.float32
    np.testing.assert_array_equal(net[1, 0, 0], [0, 0, 0, 1])  # z < 0 unobserved
    np.testing.assert_array_equal(net[0, 0, 0], [-3, -3, -3, 3])


def test_frame_order_does_not_matter():
    frames = _random_frames(np.random.default_rng(1), 4)
    cfg = TSDFConfig(voxel_size_m=0.1, truncation_voxels=2.0, max_depth_m=1.25)
    a, b = TSDFVolume(cfg), TSDFVolume(cfg)
    for f in frames:
        a.integrate(*f)
    for i in (2, 0, 3, 1):
        b.integrate(*frames[i])
    grid = a.observed_grid(margin_voxels=2)
    assert b.observed_grid(margin_voxels=2) == grid
    ca, cb = a.extract(grid), b.extract(grid)
    np.testing.assert_array_equal(ca.weight, cb.weight)
    np.testing.assert_allclose(ca.tsdf_vox, cb.tsdf_vox, atol=1e-5)


@pytest.mark.parametrize('kernel', KERNELS)
def test_invalid_pixels_change_nothing(kernel):
    frames = _random_frames(np.random.default_rng(2), 2)
    vol = TSDFVolume(CFG_TINY, kernel=kernel)
    vol.integrate(*frames[0])
    before = vol.extract(GRID_TINY)
    mem = vol.memory_bytes
    bad = np.full((16, 20), np.nan, np.float32)
    bad[:4] = 0.0
    bad[4:8] = np.inf
    bad[8:12] = 2.0  # beyond max_depth_m
    bad[12:] = 0.05  # below min_depth_m
    stats = vol.integrate(bad, K_SMALL, frames[1][2])
    assert stats.voxels_updated == 0
    after = vol.extract(GRID_TINY)
    np.testing.assert_array_equal(before.tsdf_vox, after.tsdf_vox)
    np.testing.assert_array_equal(before.weight, after.weight)
    assert vol.memory_bytes == mem and vol.frames_integrated == 2
    # A frame whose pixels are partly invalid equals the reference that skips them.
    vol2 = TSDFVolume(CFG_TINY, kernel=kernel)
    depth = frames[1][0].copy()
    depth[:, :10] = np.nan
    vol2.integrate(depth, K_SMALL, frames[1][2])
    ref_tsdf, ref_w = naive_fuse(CFG_TINY, GRID_TINY, [(depth, K_SMALL, frames[1][2])])
    np.testing.assert_array_equal(vol2.extract(GRID_TINY).weight, ref_w)


def test_growth_matches_fixed_region_and_is_chunked():
    rng = np.random.default_rng(3)
    frames = _random_frames(rng, 3)
    T_far = look_at((3.0, -0.8, 0.5), (3.0, 0.2, 0.5))  # a second, far-away view
    frames.append((frames[0][0], K_SMALL, T_far))
    cfg_free = TSDFConfig(voxel_size_m=0.1, truncation_voxels=2.0, max_depth_m=1.25)
    cfg_fixed = TSDFConfig(
        voxel_size_m=0.1,
        truncation_voxels=2.0,
        max_depth_m=1.25,
        bounds_min_m=(-3.0, -3.0, -3.0),
        bounds_max_m=(6.0, 3.0, 3.0),
    )
    grow, fixed = TSDFVolume(cfg_free), TSDFVolume(cfg_fixed)
    grew = [grow.integrate(*f).grew for f in frames]
    for f in frames:
        fixed.integrate(*f)
    assert grew[0] and grew[3]
    g = grow.allocated_grid
    lo = np.rint(np.asarray(g.origin_m) / 0.1).astype(int)
    assert (lo % CHUNK_VOXELS == 0).all() and all(n % CHUNK_VOXELS == 0 for n in g.dims)
    grid = fixed.observed_grid(margin_voxels=3)
    a, b = grow.extract(grid), fixed.extract(grid)
    np.testing.assert_array_equal(a.weight, b.weight)
    np.testing.assert_allclose(a.tsdf_vox, b.tsdf_vox, atol=1e-6)
    # Fusing the same views again does not grow the volume: memory follows extent, not time.
    mem = grow.memory_bytes
    for f in frames:
        assert not grow.integrate(*f).grew
    assert grow.memory_bytes == mem


def test_fixed_region_clips():
    cfg = TSDFConfig(
        voxel_size_m=0.1, bounds_min_m=(-0.2, -0.2, 0.3), bounds_max_m=(0.2, 0.2, 0.8)
    )
    vol = TSDFVolume(cfg)
    vol.integrate(np.full((16, 20), 1.0, np.float32), K_SMALL, np.eye(4))
    assert vol.allocated_grid == Grid((-0.2, -0.2, 0.3), 0.1, (4, 4, 5))
    assert vol.observed_grid() == Grid((-0.2, -0.2, 0.3), 0.1, (4, 4, 5))
    big = vol.extract(Grid((-1.0, -1.0, 0.0), 0.1, (20, 20, 20)))
    assert big.known.sum() == 80
    assert (big.tsdf_vox[~big.known] == -3).all()


def test_memory_cap_error_leaves_volume_intact():
    frames = _random_frames(np.random.default_rng(4), 1)
    cfg = TSDFConfig(
        voxel_size_m=0.1,
        truncation_voxels=2.0,
        max_depth_m=1.25,
        max_memory_mb=32**3 * 8 / 2**20 * 1.01,
    )
    vol = TSDFVolume(cfg)
    vol.integrate(*frames[0])
    before = vol.extract(vol.allocated_grid)
    mem = vol.memory_bytes
    T_far = look_at((30.0, -0.8, 0.5), (30.0, 0.2, 0.5))
    with pytest.raises(VolumeMemoryError, match='max_memory_mb'):
        vol.integrate(frames[0][0], K_SMALL, T_far)
    after = vol.extract(before.grid)
    np.testing.assert_array_equal(before.tsdf_vox, after.tsdf_vox)
    np.testing.assert_array_equal(before.weight, after.weight)
    assert vol.memory_bytes == mem and vol.frames_integrated == 1
    assert issubclass(VolumeMemoryError, MemoryError)


@pytest.mark.parametrize('kernel', KERNELS)
def test_color_is_fused_near_the_surface(kernel):
    cfg = TSDFConfig(voxel_size_m=0.05)
    vol = TSDFVolume(cfg, kernel=kernel)
    depth = np.full((16, 20), 1.0, np.float32)
    red = np.zeros((16, 20, 3), np.uint8)
    red[..., 0] = 200
    blue = np.zeros((16, 20, 3), np.uint8)
    blue[..., 2] = 100
    vol.integrate(depth, K_SMALL, np.eye(4), color=red)
    vol.integrate(depth, K_SMALL, np.eye(4), color=blue)
    crop = vol.extract(Grid((-0.05, -0.05, 0.95), 0.05, (2, 2, 2)))  # band around z = 1
    np.testing.assert_array_equal(crop.color[..., 0], 100)  # (200 + 0) / 2
    np.testing.assert_array_equal(crop.color[..., 2], 50)
    free = vol.extract(Grid((-0.05, -0.05, 0.5), 0.05, (2, 2, 1)))
    assert free.known.all() and (free.color == 0).all()  # free space: no colour
    mesh = vol.extract_mesh()
    assert len(mesh.faces) > 0
    np.testing.assert_array_equal(
        np.unique(mesh.visual.vertex_colors[:, :3], axis=0), [[100, 0, 50]]
    )


def test_bad_inputs_raise_value_error():
    vol = TSDFVolume(TSDFConfig(voxel_size_m=0.1))
    depth = np.ones((16, 20), np.float32)
    T = np.eye(4)
    with pytest.raises(ValueError, match='depth_m must be float'):
        vol.integrate(np.ones((16, 20), np.uint16), K_SMALL, T)
    with pytest.raises(ValueError, match=r'depth_m must have shape \(H, W\)'):
        vol.integrate(np.ones((1, 16, 20), np.float32), K_SMALL, T)
    with pytest.raises(ValueError, match=r'K must have shape \(3, 3\)'):
        vol.integrate(depth, np.eye(4), T)
    K_bad = K_SMALL.copy()
    K_bad[1, 1] = 0
    with pytest.raises(ValueError, match='positive focal'):
        vol.integrate(depth, K_bad, T)
    with pytest.raises(ValueError, match=r'T_world_cam must have shape \(4, 4\)'):
        vol.integrate(depth, K_SMALL, np.eye(3))
    with pytest.raises(ValueError, match='not rigid'):
        vol.integrate(depth, K_SMALL, np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match='reflection'):
        vol.integrate(depth, K_SMALL, np.diag([-1.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match='color size'):
        vol.integrate(depth, K_SMALL, T, color=np.zeros((8, 10, 3), np.uint8))
    with pytest.raises(ValueError, match='color must be uint8'):
        vol.integrate(depth, K_SMALL, T, color=np.zeros((16, 20, 3), np.float32))
    with pytest.raises(ValueError, match='not a multiple of voxel_size_m'):
        vol.extract(Grid((0.05, 0.0, 0.0), 0.1, (2, 2, 2)))
    with pytest.raises(ValueError, match='voxel_size_m'):
        vol.extract(Grid((0.0, 0.0, 0.0), 0.2, (2, 2, 2)))
    with pytest.raises(ValueError, match='min_depth_m < max_depth_m'):
        TSDFConfig(min_depth_m=2.0, max_depth_m=1.0)
    assert vol.frames_integrated == 0 and vol.memory_bytes == 0


def test_torch_inputs_and_reset():
    frames = _random_frames(np.random.default_rng(5), 1)
    depth, K, T = frames[0]
    a, b = TSDFVolume(CFG_TINY), TSDFVolume(CFG_TINY)
    a.integrate(depth, K, T)
    b.integrate(torch.from_numpy(depth), torch.from_numpy(K), torch.from_numpy(T))
    np.testing.assert_array_equal(a.extract(GRID_TINY).tsdf_vox, b.extract(GRID_TINY).tsdf_vox)
    b.reset()
    assert b.observed_grid() is None and b.memory_bytes == 0 and b.frames_integrated == 0
    assert len(b.extract_mesh().faces) == 0


@pytest.mark.parametrize('kernel', KERNELS)
def test_unbounded_volume_equals_naive_reference(kernel):
    # Growable storage divides into blocks, so the torch kernel takes its z-run gather path (a
    # fixed region of 10^3 voxels, as above, takes the per-voxel one); both must match the loop.
    frames = _random_frames(np.random.default_rng(6), 3)
    cfg = TSDFConfig(voxel_size_m=0.1, truncation_voxels=2.0, max_depth_m=1.25, max_weight=2.0)
    vol = TSDFVolume(cfg, kernel=kernel)
    for f in frames:
        vol.integrate(*f)
    assert all(n % 4 == 0 for n in vol.allocated_grid.dims)
    grid = vol.observed_grid(margin_voxels=1)
    ref_tsdf, ref_w = naive_fuse(cfg, grid, frames)
    crop = vol.extract(grid)
    assert (ref_w > 0).sum() > 300 and (ref_w == 2).sum() > 50
    np.testing.assert_array_equal(crop.weight, ref_w.astype(np.float32))
    np.testing.assert_allclose(crop.tsdf_vox, np.where(ref_w > 0, ref_tsdf / 0.1, -2.0), atol=1e-5)


def test_cpu_threads_setting_is_restored():
    frames = _random_frames(np.random.default_rng(7), 2)
    before = torch.get_num_threads()
    one, default = TSDFVolume(CFG_TINY), TSDFVolume(CFG_TINY, cpu_threads=None)
    for f in frames:
        one.integrate(*f)
        default.integrate(*f)
    assert torch.get_num_threads() == before
    np.testing.assert_array_equal(
        one.extract(GRID_TINY).tsdf_vox, default.extract(GRID_TINY).tsdf_vox
    )
    with pytest.raises(ValueError, match='cpu_threads'):
        TSDFVolume(CFG_TINY, cpu_threads=0)


def test_kernels_agree_on_a_coloured_growing_scene():
    rng = np.random.default_rng(8)
    frames = _random_frames(rng, 6, H=48, W=64)
    K = np.array([[42.0, 0, 31.5], [0, 42.0, 23.5], [0, 0, 1.0]])
    cfg = TSDFConfig(voxel_size_m=0.03, truncation_voxels=3.0, max_depth_m=1.25, max_weight=4.0)
    vols = {k: TSDFVolume(cfg, kernel=k) for k in KERNELS}
    for depth, _, T in frames:
        color = rng.integers(0, 256, depth.shape + (3,), dtype=np.uint8)
        sa, sb = (vols[k].integrate(depth, K, T, color=color) for k in KERNELS)
        assert (sa.voxels_processed, sa.grew) == (sb.voxels_processed, sb.grew)
        assert abs(sa.voxels_updated - sb.voxels_updated) <= 2  # see below
    a, b = (vols[k] for k in KERNELS)
    assert a.allocated_grid == b.allocated_grid
    ca, cb = a.extract(a.allocated_grid), b.extract(b.allocated_grid)
    assert ca.known.sum() > 1000 and (ca.weight == 4).sum() > 100
    # Float32 (torch) and float64 (numba) projections may pick another pixel for a voxel
    # centre within rounding of a pixel edge: allow a few such voxels, no more.
    differ = (ca.weight != cb.weight) | (np.abs(ca.tsdf_vox - cb.tsdf_vox) > 1e-4)
    assert differ.sum() <= 1e-4 * differ.size
    same = ~differ
    assert (np.abs(ca.color[same].astype(int) - cb.color[same]) <= 1).all()


def test_kernel_choice():
    assert TSDFVolume(CFG_TINY).kernel == 'numba'
    assert TSDFVolume(CFG_TINY, kernel='torch').kernel == 'torch'
    with pytest.raises(ValueError, match="kernel must be 'auto', 'numba' or 'torch'"):
        TSDFVolume(CFG_TINY, kernel='cuda')
    with pytest.raises(ValueError, match="kernel 'numba' runs on the CPU only"):
        TSDFVolume(CFG_TINY, device='meta', kernel='numba')
