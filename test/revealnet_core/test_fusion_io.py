"""Saving and loading TSDF volumes: identical values, clear errors for bad files."""

import numpy as np
import pytest

from revealnet_core.fusion import TSDFConfig, TSDFVolume
from revealnet_core.objects import Keyframes

K = np.array([[14.0, 0, 9.5], [0, 14.0, 7.5], [0, 0, 1.0]])


def _volume(color=True):
    cfg = TSDFConfig(
        voxel_size_m=0.05,
        max_weight=10.0,
        bounds_min_m=(-1.0, -1.0, 0.0),
        bounds_max_m=(1.0, 1.0, 2.0),
    )
    vol = TSDFVolume(cfg)
    rng = np.random.default_rng(0)
    for _ in range(2):
        depth = rng.uniform(0.5, 1.5, (16, 20)).astype(np.float32)
        rgb = rng.integers(0, 256, (16, 20, 3), dtype=np.uint8) if color else None
        vol.integrate(depth, K, np.eye(4), color=rgb)
    return vol


def _keyframes():
    rng = np.random.default_rng(1)
    return Keyframes(
        rng.integers(0, 256, (2, 6, 8, 3), dtype=np.uint8),
        rng.random((2, 6, 8)).astype(np.float32),
        np.stack([K.astype(np.float32)] * 2),
        np.stack([np.eye(4)] * 2),
    )


@pytest.mark.parametrize('color', [True, False])
def test_save_load_identical(tmp_path, color):
    vol = _volume(color)
    path = tmp_path / 'vol.npz'
    kf = _keyframes()
    vol.save(path, keyframes=kf)
    loaded, kf2 = TSDFVolume.load(path)
    assert loaded.config == vol.config
    assert loaded.frames_integrated == 2
    assert loaded.allocated_grid == vol.allocated_grid
    grid = vol.observed_grid(margin_voxels=1)
    a, b = vol.extract(grid), loaded.extract(grid)
    for name in ('tsdf_vox', 'weight', 'known', 'color'):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for name in ('images', 'depths_m', 'K', 'T_world_cam'):
        np.testing.assert_array_equal(getattr(kf, name), getattr(kf2, name))
    # Loaded volumes keep fusing like the original.
    depth = np.full((16, 20), 1.0, np.float32)
    vol.integrate(depth, K, np.eye(4))
    loaded.integrate(depth, K, np.eye(4))
    np.testing.assert_array_equal(vol.extract(grid).tsdf_vox, loaded.extract(grid).tsdf_vox)
    vol.save(path)
    assert TSDFVolume.load(path)[1] is None


def test_truncated_and_foreign_files(tmp_path):
    path = tmp_path / 'vol.npz'
    _volume().save(path)
    data = path.read_bytes()
    cut = tmp_path / 'cut.npz'
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match='cut.npz'):
        TSDFVolume.load(cut)
    foreign = tmp_path / 'foreign.npz'
    np.savez(foreign, a=np.zeros(3))
    with pytest.raises(ValueError, match='foreign.npz.*missing'):
        TSDFVolume.load(foreign)
    text = tmp_path / 'text.npz'
    text.write_text('hello')
    with pytest.raises(ValueError, match='text.npz'):
        TSDFVolume.load(text)
    with pytest.raises(ValueError, match='nothere.npz'):
        TSDFVolume.load(tmp_path / 'nothere.npz')
    # Right keys, wrong content.
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays['weight'] = arrays['weight'][:-1]
    bad = tmp_path / 'bad_shape.npz'
    np.savez(bad, **arrays)
    with pytest.raises(ValueError, match='bad_shape.npz.*shape'):
        TSDFVolume.load(bad)
    arrays['weight'] = np.zeros(3, dtype=object)
    obj = tmp_path / 'pickled.npz'
    np.savez(obj, **arrays)
    with pytest.raises(ValueError, match='pickled.npz'):
        TSDFVolume.load(obj)
