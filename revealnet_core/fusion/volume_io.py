"""
Reading TSDF volume files (``.npz`` of plain arrays, never pickles).

A file is checked in three steps, and each step unpacks only what the one before admitted:

1. the members' ``.npy`` headers (name, shape, dtype; a header may not declare more than its
   member holds), nothing unpacked;
2. the small members (the scalars, ``config_json``, ``lo_index``: at most ``MAX_SMALL_BYTES``
   each) unpacked, and the big arrays' headers checked against them and each other: ``tsdf_m``
   / ``weight`` / ``color`` / keyframe shapes and dtypes, ``has_color`` / ``has_keyframes``,
   the config's bounds and the memory cap;
3. the big arrays unpacked, and their values checked (finite, within the truncation distance).

So a file of a few MB that declares GiBs of zeros in arrays that do not fit each other is
refused after reading kilobytes.
"""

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
# The members unpacked in step 2, and the members every file has.
_SMALL = (*_SCALARS, 'lo_index')
_REQUIRED = {*_SMALL, 'tsdf_m', 'weight', 'color'}
# The keyframe members (only where has_keyframes): their dtypes and numbers of dimensions.
_KEYFRAMES = {
    'kf_images': (np.uint8, 4),
    'kf_depths_m': (np.float32, 3),
    'kf_K': (np.float32, 3),
    'kf_T_world_cam': (np.float64, 3),
}

# Arrays beyond the volume itself (keyframes, metadata) a file may hold, bytes.
EXTRA_BYTES = 512 * 2**20
# The most a small member (a scalar, config_json, lo_index) may hold, bytes.
MAX_SMALL_BYTES = 2**20


def _nbytes(header: tuple[tuple[int, ...], np.dtype]) -> int:
    shape, dtype = header
    return math.prod(shape) * dtype.itemsize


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


def _check_members(headers: dict, bad) -> None:
    """Step 1: the file's member names, and the small members' shapes, dtypes and sizes."""
    missing = _REQUIRED - set(headers)
    if missing:
        raise bad(f'missing arrays {sorted(missing)}')
    unexpected = set(headers) - _REQUIRED - set(_KEYFRAMES)
    if unexpected:
        raise bad(f'unexpected arrays {sorted(unexpected)}')
    for key, kinds in _SCALARS.items():
        shape, dtype = headers[key]
        if shape != () or dtype.kind not in kinds:
            raise bad(f'{key} must be a scalar of kind {kinds!r}, got {dtype} {shape}')
    lo_shape, lo_dtype = headers['lo_index']
    if lo_shape != (3,) or lo_dtype != np.int64:
        raise bad(f'lo_index must be (3,) int64, got {lo_shape} {lo_dtype}')
    for key in _SMALL:
        if _nbytes(headers[key]) > MAX_SMALL_BYTES:
            raise bad(f'{key} of {_nbytes(headers[key])} bytes, above {MAX_SMALL_BYTES}')


def _small_fields(small: dict, bad) -> dict:
    """
    Step 2a: the small members (unpacked; shapes and dtypes checked) as ``config`` (dict of
    TSDFConfig fields), ``lo_index`` (3,) int64, ``frames_integrated``, ``has_color``,
    ``has_keyframes`` and ``truncation_m`` (metres).
    """
    if str(small['magic']) != _MAGIC:
        raise bad('wrong magic')
    if int(small['version']) != _VERSION:
        raise bad(f'unsupported version {int(small["version"])}')
    try:
        config = json.loads(str(small['config_json']))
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
    try:
        truncation_m = float(config['truncation_voxels']) * float(config['voxel_size_m'])
    except (TypeError, ValueError) as e:
        raise bad(f'voxel_size_m / truncation_voxels: {e}') from e
    frames = int(small['frames_integrated'])
    if frames < 0:
        raise bad(f'frames_integrated must be a count >= 0, got {frames}')
    return {
        'config': config,
        'lo_index': small['lo_index'],
        'frames_integrated': frames,
        'has_color': bool(small['has_color']),
        'has_keyframes': bool(small['has_keyframes']),
        'truncation_m': truncation_m,
    }


def _own_limit(config: dict) -> int:
    """The file's own ``max_memory_mb`` plus ``EXTRA_BYTES``, bytes."""
    return int(float(config['max_memory_mb']) * 2**20) + EXTRA_BYTES


def _check_size(headers: dict, max_bytes: int, bad) -> None:
    """Step 2b: the arrays' total size from their headers, at most ``max_bytes``."""
    total = sum(_nbytes(header) for header in headers.values())
    if total > max_bytes:
        raise bad(
            f'its arrays would take {total / 2**20:.1f} MB, above the limit of '
            f'{max_bytes / 2**20:.1f} MB'
        )


def _check_bounds(config: dict, shape: tuple[int, int, int], bad) -> None:
    """
    A bounded volume's (X, Y, Z) voxels fit its bounds: the volume never grows beyond them, so
    each dimension is below the bounds' extent in voxels plus 2 (the rounding of both ends).
    Bounds the config itself refuses (TSDFConfig's checks) are left to those checks.
    """
    low, high = config['bounds_min_m'], config['bounds_max_m']
    try:
        voxel = float(config['voxel_size_m'])
    except (TypeError, ValueError):
        return
    if low is None or high is None or len(low) != 3 or len(high) != 3 or not voxel > 0:
        return
    extent = [(h - lo) / voxel for lo, h in zip(low, high)]
    if not all(math.isfinite(e) and e > 0 for e in extent):
        return
    if any(n > e + 2 for n, e in zip(shape, extent)):
        raise bad(
            f'tsdf_m of {shape} voxels is larger than the config bounds {low} .. {high} m '
            f'at {voxel} m per voxel'
        )


def _check_arrays(headers: dict, fields: dict, bad) -> None:
    """Step 2c: the big arrays' shapes and dtypes against each other, the flags and config."""
    (tsdf_shape, tsdf_dtype), (weight_shape, weight_dtype) = headers['tsdf_m'], headers['weight']
    if tsdf_dtype != np.float32 or weight_dtype != np.float32:
        raise bad(
            f'tsdf_m/weight must be float32 (X, Y, Z), got {tsdf_dtype} {tsdf_shape}, '
            f'{weight_dtype} {weight_shape}'
        )
    if len(tsdf_shape) != 3 or weight_shape != tsdf_shape:
        raise bad(
            f'tsdf_m shape {tsdf_shape} and weight shape {weight_shape} must be one (X, Y, Z)'
        )
    _check_bounds(fields['config'], tsdf_shape, bad)
    color_shape, color_dtype = headers['color']
    if fields['has_color']:
        if color_dtype != np.uint8 or color_shape != tsdf_shape + (3,):
            raise bad(f'color must be uint8 {tsdf_shape + (3,)}, got {color_dtype} {color_shape}')
    elif math.prod(color_shape):
        raise bad(f'has_color is false, but color holds {color_shape} {color_dtype}')
    present = [key for key in _KEYFRAMES if key in headers]
    if not fields['has_keyframes']:
        if present:
            raise bad(f'has_keyframes is false, but the file holds {present}')
        return
    if len(present) != len(_KEYFRAMES):
        raise bad('keyframe arrays missing')
    for key, (dtype, ndim) in _KEYFRAMES.items():
        shape, declared = headers[key]
        if declared != dtype or len(shape) != ndim:
            raise bad(f'{key} must be {ndim}-d {np.dtype(dtype)}, got {declared} {shape}')
    # Keyframes' own shape checks, on stand-ins of the declared shapes (no memory)
    stand_ins = (np.broadcast_to(np.zeros((), d), s) for s, d in map(headers.get, _KEYFRAMES))
    try:
        Keyframes(*stand_ins)
    except ValueError as e:
        raise bad(f'keyframes: {e}') from e


def read_volume_file(path, max_bytes: int | None = None) -> dict:
    """
    Load and validate a volume file written by ``TSDFVolume.save``.

    Only a regular file is read, and its array headers are checked (total size at most
    ``max_bytes``, default: the file's own ``max_memory_mb`` plus ``EXTRA_BYTES``; shapes and
    dtypes consistent with each other, the flags and the config) before any array larger than
    ``MAX_SMALL_BYTES`` is unpacked.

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
        _check_members(headers, bad)
        with np.load(name, allow_pickle=False) as z:  # lazy: nothing unpacked yet
            fields = _small_fields({key: z[key] for key in _SMALL}, bad)
            limit = _own_limit(fields['config']) if max_bytes is None else max_bytes
            _check_size(headers, limit, bad)
            _check_arrays(headers, fields, bad)
            big = ['tsdf_m', 'weight']
            big += ['color'] if fields['has_color'] else []
            big += list(_KEYFRAMES) if fields['has_keyframes'] else []
            data = {key: z[key] for key in big}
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
    tsdf, weight = data['tsdf_m'], data['weight']
    if not (np.isfinite(tsdf).all() and np.isfinite(weight).all() and (weight >= 0).all()):
        raise bad('non-finite TSDF or negative weight')
    trunc_m = fields['truncation_m']
    if tsdf.size and float(np.abs(tsdf).max()) > 1.001 * trunc_m + 1e-6:
        raise bad(f'TSDF values beyond the truncation distance {trunc_m} m')
    keyframes = None
    if fields['has_keyframes']:
        try:
            keyframes = Keyframes(*(data[key] for key in _KEYFRAMES))
        except ValueError as e:
            raise bad(str(e)) from e
    return {
        'config': fields['config'],
        'lo_index': fields['lo_index'].copy(),
        'frames_integrated': fields['frames_integrated'],
        'tsdf_m': tsdf,
        'weight': weight,
        'color': data.get('color'),
        'keyframes': keyframes,
    }
