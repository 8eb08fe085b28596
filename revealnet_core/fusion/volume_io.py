"""Reading TSDF volume files (``.npz`` of plain arrays, never pickles)."""

import json
import os
import zipfile

import numpy as np

from revealnet_core.objects import Keyframes

_MAGIC = 'revealnet-tsdf-volume'
_VERSION = 1
_CONFIG_KEYS = {
    'voxel_size_m',
    'truncation_voxels',
    'min_depth_m',
    'max_depth_m',
    'max_weight',
    'bounds_min_m',
    'bounds_max_m',
    'max_memory_mb',
}


def read_volume_file(path) -> dict:
    """
    Load and validate a volume file written by ``TSDFVolume.save``.

    Returns:
        dict with ``config`` (dict of TSDFConfig fields), ``lo_index`` (3,) int64,
        ``frames_integrated`` int, ``tsdf_m`` / ``weight`` (X, Y, Z) float32, ``color``
        (X, Y, Z, 3) uint8 or None and ``keyframes`` (Keyframes or None).

    Raises:
        ValueError naming ``path`` if the file is missing, truncated, not a volume file or
        inconsistent.
    """
    name = os.fspath(path)

    def bad(why: str) -> ValueError:
        return ValueError(f'{name}: not a valid TSDF volume file ({why})')

    try:
        with np.load(name, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError as e:
        raise ValueError(f'{name}: no such volume file') from e
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
        raise bad(f'{type(e).__name__}: {e}') from e
    required = {
        'magic',
        'version',
        'config_json',
        'lo_index',
        'frames_integrated',
        'tsdf_m',
        'weight',
        'has_color',
        'color',
        'has_keyframes',
    }
    missing = required - set(data)
    if missing:
        raise bad(f'missing arrays {sorted(missing)}')
    if data['magic'].shape != () or str(data['magic']) != _MAGIC:
        raise bad('wrong magic')
    if int(data['version']) != _VERSION:
        raise bad(f'unsupported version {int(data["version"])}')
    try:
        config = json.loads(str(data['config_json']))
    except json.JSONDecodeError as e:
        raise bad(f'config is not JSON: {e}') from e
    if not isinstance(config, dict) or set(config) != _CONFIG_KEYS:
        raise bad(f'config keys {sorted(config) if isinstance(config, dict) else config}')
    for key in ('bounds_min_m', 'bounds_max_m'):
        if config[key] is not None:
            config[key] = tuple(float(x) for x in config[key])
    tsdf, weight = data['tsdf_m'], data['weight']
    if tsdf.dtype != np.float32 or weight.dtype != np.float32 or tsdf.ndim != 3:
        raise bad(
            f'tsdf_m/weight must be float32 (X, Y, Z), got {tsdf.dtype} {tsdf.shape}, '
            f'{weight.dtype} {weight.shape}'
        )
    if weight.shape != tsdf.shape:
        raise bad(f'weight shape {weight.shape} differs from tsdf_m {tsdf.shape}')
    lo = data['lo_index']
    if lo.shape != (3,) or lo.dtype != np.int64:
        raise bad(f'lo_index must be (3,) int64, got {lo.shape} {lo.dtype}')
    color = None
    if bool(data['has_color']):
        color = data['color']
        if color.dtype != np.uint8 or color.shape != tsdf.shape + (3,):
            raise bad(f'color must be uint8 {tsdf.shape + (3,)}, got {color.dtype} {color.shape}')
    if not (np.isfinite(tsdf).all() and np.isfinite(weight).all() and (weight >= 0).all()):
        raise bad('non-finite TSDF or negative weight')
    keyframes = None
    if bool(data['has_keyframes']):
        keys = ('kf_images', 'kf_depths_m', 'kf_K', 'kf_T_world_cam')
        if any(k not in data for k in keys):
            raise bad('keyframe arrays missing')
        dtypes = (np.uint8, np.float32, np.float32, np.float64)
        for k, dt in zip(keys, dtypes):
            if data[k].dtype != dt:
                raise bad(f'{k} must be {np.dtype(dt)}, got {data[k].dtype}')
        try:
            keyframes = Keyframes(*(data[k] for k in keys))
        except ValueError as e:
            raise bad(str(e)) from e
    return {
        'config': config,
        'lo_index': lo.copy(),
        'frames_integrated': int(data['frames_integrated']),
        'tsdf_m': tsdf,
        'weight': weight,
        'color': color,
        'keyframes': keyframes,
    }
