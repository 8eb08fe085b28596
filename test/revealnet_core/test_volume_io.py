"""Volume files are validated before anything is unpacked; every failure names the file."""

import json
import os

import numpy as np
import pytest

from revealnet_core.fusion import TSDFConfig, TSDFVolume

K = np.array([[28.0, 0, 15.5], [0, 28.0, 11.5], [0, 0, 1.0]])


@pytest.fixture
def saved(tmp_path):
    volume = TSDFVolume(TSDFConfig(voxel_size_m=0.05))
    volume.integrate(np.full((24, 32), 1.0, np.float32), K, np.eye(4))
    path = str(tmp_path / 'volume.npz')
    volume.save(path)
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return path, arrays


def _rewrite(path, arrays, **changes):
    np.savez_compressed(path, **dict(arrays, **changes))


def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = str(tmp_path / 'volume.npz')
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match='volume.npz: .*not a regular file'):
        TSDFVolume.load(fifo)


def test_huge_arrays_are_refused_from_their_headers(saved):
    path, arrays = saved
    big = np.zeros((512, 512, 512), np.float32)  # 512 MiB of zeros, a few hundred KB on disk
    _rewrite(path, arrays, tsdf_m=big, weight=big)
    assert os.path.getsize(path) < 5 * 2**20
    with pytest.raises(ValueError, match='volume.npz: .*1024.0 MB, above the limit'):
        TSDFVolume.load(path, config=TSDFConfig(voxel_size_m=0.05, max_memory_mb=0.01))


@pytest.mark.parametrize(
    'changes, match',
    [
        ({'frames_integrated': np.array(-5)}, 'frames_integrated'),
        ({'weight': np.zeros((2, 2, 2), np.float32)}, 'must be one'),
    ],
)
def test_inconsistent_metadata_is_refused(saved, changes, match):
    path, arrays = saved
    _rewrite(path, arrays, **changes)
    with pytest.raises(ValueError, match=f'volume.npz: .*{match}'):
        TSDFVolume.load(path)


def test_out_of_range_values_are_refused(saved):
    path, arrays = saved
    tsdf = arrays['tsdf_m'].copy()
    tsdf.flat[0] = 1e30
    _rewrite(path, arrays, tsdf_m=tsdf)
    with pytest.raises(ValueError, match='volume.npz: .*beyond the truncation'):
        TSDFVolume.load(path)
    config = json.loads(str(arrays['config_json']))
    config['voxel_size_m'] = 1e-300
    _rewrite(path, arrays, config_json=np.array(json.dumps(config)))
    with pytest.raises(ValueError, match='volume.npz'):
        TSDFVolume.load(path)
