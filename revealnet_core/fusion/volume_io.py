"""Reading TSDF volume files (``.npz`` of plain arrays, never pickles)."""

import json
import lzma
import math
import os
import stat
import struct
import tokenize
import zipfile
import zlib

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


# The scalar members and the dtype kinds they may have.
_SCALARS = {
    'magic': 'U',
    'version': 'iu',
    'config_json': 'U',
    'frames_integrated': 'iu',
    'has_color': 'b',
    'has_keyframes': 'b',
}

# Arrays beyond the volume itself (keyframes, metadata) a file may hold, bytes.
EXTRA_BYTES = 512 * 2**20


def _array_headers(name: str) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """``{array name: (shape, dtype)}`` of an npz file from the members' headers, nothing else."""
    headers = {}
    with zipfile.ZipFile(name) as archive:
        for info in archive.infolist():
            if not info.filename.endswith('.npy'):
                raise ValueError(f'unexpected member {info.filename!r}')
            with archive.open(info) as member:
                version = np.lib.format.read_magic(member)
                read = (
                    np.lib.format.read_array_header_1_0
                    if version == (1, 0)
                    else np.lib.format.read_array_header_2_0
                )
                try:
                    shape, _, dtype = read(member)
                except (SyntaxError, tokenize.TokenError, TypeError, KeyError) as e:
                    # numpy's parser of a damaged header, where it does not say ValueError
                    raise ValueError(
                        f'member {info.filename!r}: unreadable header ({type(e).__name__}: {e})'
                    ) from e
            shape, dtype = tuple(int(n) for n in shape), np.dtype(dtype)
            if math.prod(shape) * dtype.itemsize > info.file_size:
                raise ValueError(
                    f'member {info.filename!r} declares {shape} {dtype}, more than its '
                    f'{info.file_size} bytes'
                )
            headers[info.filename[:-4]] = (shape, dtype)
    return headers


def _check_headers(headers: dict, max_bytes: int, bad) -> None:
    """Sizes and shapes from the headers, before any array is unpacked."""
    total = sum(math.prod(shape) * dtype.itemsize for shape, dtype in headers.values())
    if total > max_bytes:
        raise bad(
            f'its arrays would take {total / 2**20:.1f} MB, above the limit of '
            f'{max_bytes / 2**20:.1f} MB'
        )
    if 'tsdf_m' in headers and 'weight' in headers:
        (tsdf_shape, _), (weight_shape, _) = headers['tsdf_m'], headers['weight']
        if len(tsdf_shape) != 3 or weight_shape != tsdf_shape:
            raise bad(
                f'tsdf_m shape {tsdf_shape} and weight shape {weight_shape} must be one (X, Y, Z)'
            )


def _own_limit(z, headers: dict) -> int:
    """The file's own ``max_memory_mb`` plus ``EXTRA_BYTES`` (its small config read first)."""
    shape, dtype = headers.get('config_json', ((0,), np.dtype(np.uint8)))
    if math.prod(shape) * dtype.itemsize > 2**20:
        raise ValueError(f'config_json of {math.prod(shape) * dtype.itemsize} bytes')
    config = json.loads(str(z['config_json'])) if 'config_json' in headers else {}
    if not isinstance(config, dict):  # reported as a bad config by the checks that follow
        config = {}
    return int(float(config.get('max_memory_mb', 0)) * 2**20) + EXTRA_BYTES


def read_volume_file(path, max_bytes: int | None = None) -> dict:
    """
    Load and validate a volume file written by ``TSDFVolume.save``.

    Only a regular file is read, and its array headers are checked (total size at most
    ``max_bytes``, default: the file's own ``max_memory_mb`` plus ``EXTRA_BYTES``; consistent
    shapes) before any array is unpacked.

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
        mode = os.stat(name).st_mode
    except FileNotFoundError as e:
        raise ValueError(f'{name}: no such volume file') from e
    except OSError as e:
        raise bad(f'{type(e).__name__}: {e}') from e
    if not stat.S_ISREG(mode):
        raise bad('not a regular file')
    try:
        headers = _array_headers(name)
        with np.load(name, allow_pickle=False) as z:  # lazy: nothing unpacked yet
            if max_bytes is None:
                max_bytes = _own_limit(z, headers)
            _check_headers(headers, max_bytes, bad)
            data = {k: z[k] for k in z.files}
    except ValueError as e:
        if str(e).startswith(name):
            raise
        raise bad(f'{type(e).__name__}: {e}') from e
    except (
        OSError,  # bz2 data errors included
        EOFError,
        zipfile.BadZipFile,
        zlib.error,
        lzma.LZMAError,
        struct.error,
        NotImplementedError,  # a compression method zipfile does not know
        RuntimeError,  # an encrypted member
        OverflowError,
        KeyError,
        TypeError,
        MemoryError,
    ) as e:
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
    for key, kinds in _SCALARS.items():
        if data[key].shape != () or data[key].dtype.kind not in kinds:
            raise bad(
                f'{key} must be a scalar of kind {kinds!r}, got {data[key].dtype} '
                f'{data[key].shape}'
            )
    if str(data['magic']) != _MAGIC:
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
            try:
                config[key] = tuple(float(x) for x in config[key])
            except (TypeError, ValueError) as e:
                raise bad(f'{key} must be null or numbers, got {config[key]!r}') from e
    tsdf, weight = data['tsdf_m'], data['weight']
    if tsdf.dtype != np.float32 or weight.dtype != np.float32 or tsdf.ndim != 3:
        raise bad(
            f'tsdf_m/weight must be float32 (X, Y, Z), got {tsdf.dtype} {tsdf.shape}, '
            f'{weight.dtype} {weight.shape}'
        )
    if weight.shape != tsdf.shape:
        raise bad(f'weight shape {weight.shape} differs from tsdf_m {tsdf.shape}')
    frames = data['frames_integrated']
    if frames.shape != () or frames.dtype.kind not in 'iu' or int(frames) < 0:
        raise bad(f'frames_integrated must be a count >= 0, got {frames!r}')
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
    try:
        trunc_m = float(config['truncation_voxels']) * float(config['voxel_size_m'])
    except (TypeError, ValueError) as e:
        raise bad(f'voxel_size_m / truncation_voxels: {e}') from e
    if tsdf.size and float(np.abs(tsdf).max()) > 1.001 * trunc_m + 1e-6:
        raise bad(f'TSDF values beyond the truncation distance {trunc_m} m')
    keyframes = None
    if bool(data['has_keyframes']):
        keys = ('kf_images', 'kf_depths_m', 'kf_K', 'kf_T_world_cam')
        if any(k not in data for k in keys):
            raise bad('keyframe arrays missing')
        dtypes = (np.uint8, np.float32, np.float32, np.float64)
        for k, dt, ndim in zip(keys, dtypes, (4, 3, 3, 3)):
            if data[k].dtype != dt or data[k].ndim != ndim:
                raise bad(
                    f'{k} must be {ndim}-d {np.dtype(dt)}, got {data[k].dtype} {data[k].shape}'
                )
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
