"""
One scanned scene with complete ground truth, and its on-disk format.

File format (``save_sample``): a compressed ``.npz`` that loads with ``allow_pickle=False``:

==========================  ===================  =============================================
key                         dtype, shape         meaning
==========================  ===================  =============================================
``format_version``          int64 ()             ``FORMAT_VERSION``
``name``                    str ()               scene name, e.g. ``scene_0000042``
``grid_origin_m``           float64 (3,)         scene grid corner (lattice aligned), world m
``grid_voxel_size_m``       float64 ()           voxel edge, metres
``grid_dims``               int64 (3,)           (X, Y, Z)
``tsdf_vox``                float32 (X, Y, Z)    fused TSDF in voxels, network channel 0
``known``                   bool (X, Y, Z)       observed at least once, network channel 1
``kf_images``               uint8 (V, H, W, 3)   keyframe colour, RGB
``kf_depths_m``             float32 (V, H, W)    keyframe depth, metres, 0 = invalid
``kf_K``                    float32 (V, 3, 3)    keyframe intrinsics at (H, W)
``kf_T_world_cam``          float64 (V, 4, 4)    keyframe camera-to-world poses
``obj_class_id``            int64 (N,)           class 0..7
``obj_box_m``               float64 (N, 6)       tight world box (min_xyz, max_xyz)
``obj_offset_vox``          int64 (N, 3)         scene-grid index of each mask's voxel (0, 0, 0)
``obj_dims``                int64 (N, 3)         mask dims (dx, dy, dz)
``obj_observed_fraction``   float64 (N,)         observed share of the object's surface
``obj_complete``            bool (sum dx*dy*dz,) the complete masks, flattened and concatenated
``obj_observed``            bool (sum dx*dy*dz,) the observed masks, same layout
``realism``                 str ()               optional: sensor / pose error preset of the
                                                 scan (``RealismConfig.preset_name``); written
                                                 only when not ``'clean'``, read as ``'clean'``
                                                 when absent (so clean files are unchanged)
``ground_truth_frame``      str ()               optional: frame of the annotations,
                                                 ``'world'`` (the true world) or ``'map'`` (where
                                                 the scan's poses fused the objects); written
                                                 with ``realism``; absent: ``'world'`` for a
                                                 clean file, ``'unknown'`` otherwise (a file
                                                 from before the key)
==========================  ===================  =============================================
"""

from dataclasses import dataclass
import os
import zipfile

import numpy as np

from revealnet_core.geometry.grid import Grid
from revealnet_core.model.network_input import network_input
from revealnet_core.objects import Keyframes

FORMAT_VERSION = 1

_KEYS = {
    # key: (dtype kind, ndim or None)
    'format_version': ('i', 0),
    'name': ('U', 0),
    'grid_origin_m': ('f', 1),
    'grid_voxel_size_m': ('f', 0),
    'grid_dims': ('i', 1),
    'tsdf_vox': ('f', 3),
    'known': ('b', 3),
    'kf_images': ('u', 4),
    'kf_depths_m': ('f', 3),
    'kf_K': ('f', 3),
    'kf_T_world_cam': ('f', 3),
    'obj_class_id': ('i', 1),
    'obj_box_m': ('f', 2),
    'obj_offset_vox': ('i', 2),
    'obj_dims': ('i', 2),
    'obj_observed_fraction': ('f', 1),
    'obj_complete': ('b', 1),
    'obj_observed': ('b', 1),
}
# Optional keys: key -> (dtype kind, ndim, value when absent).
_OPTIONAL_KEYS = {'realism': ('U', 0, 'clean'), 'ground_truth_frame': ('U', 0, '')}


@dataclass
class ObjectAnnotation:
    """Ground truth of one object of a scene (masks are local to the object, on the scene grid)."""

    class_id: int
    box_m: np.ndarray  # (6,) world (min_xyz, max_xyz), tight box of the complete object
    offset_vox: np.ndarray  # (3,) int64 index in the scene grid of the masks' voxel (0, 0, 0)
    complete: np.ndarray  # (dx, dy, dz) bool complete occupancy (surface voxels)
    observed: np.ndarray  # (dx, dy, dz) bool, subset of complete: the part seen in the scan
    observed_fraction: float  # fraction of the object's surface that was observed


@dataclass
class SceneSample:
    """A fused scan of a scene with its keyframes and per-object complete ground truth."""

    name: str
    grid: Grid  # scene grid (lattice aligned)
    tsdf_vox: np.ndarray  # (X, Y, Z) float32 (network channel 0 semantics)
    known: np.ndarray  # (X, Y, Z) bool
    keyframes: Keyframes
    objects: list[ObjectAnnotation]
    realism: str = 'clean'  # realism preset of the scan ('clean', 'realistic', 'drift', 'custom')
    # Frame of the annotations: 'world' (true), 'map' (where the poses fused the objects; the
    # same as 'world' without pose error) or 'unknown' (a realistic file from before the key).
    ground_truth_frame: str = 'world'

    def network_input(self) -> np.ndarray:
        """``(2, X, Y, Z)`` float32, the network input (``model.network_input``)."""
        return network_input(self.tsdf_vox, self.known)


# Frames a scan's annotations can be in (``SceneSample.ground_truth_frame``, the generator's
# ``SceneConfig.ground_truth_frame``); a file may also read as 'unknown' (see above).
GROUND_TRUTH_FRAMES = ('map', 'world')


def describe_ground_truth(realism: str, frame: str) -> str:
    """``'ground truth in the map frame'`` or ``'... frame unknown'``; ``''`` for a clean scan."""
    if realism == 'clean' and frame == 'world':
        return ''
    if frame == 'unknown':
        return 'ground truth frame unknown'
    return f'ground truth in the {frame} frame'


def paste_mask(mask: np.ndarray, offset_vox, dims) -> np.ndarray:
    """
    Place a local mask into a full grid.

    Args:
        mask: ``(dx, dy, dz)`` bool, local to an object.
        offset_vox: ``(3,)`` int index in the full grid of the mask's voxel (0, 0, 0); may be
            negative or reach past ``dims`` (the outside part is dropped).
        dims: ``(X, Y, Z)`` of the full grid.

    Returns:
        ``(X, Y, Z)`` bool.
    """
    mask = np.asarray(mask)
    if mask.ndim != 3:
        raise ValueError(f'mask must have shape (dx, dy, dz), got {mask.shape}')
    offset = np.asarray(offset_vox, np.int64).reshape(-1)
    if offset.shape != (3,):
        raise ValueError(f'offset_vox must have shape (3,), got {np.shape(offset_vox)}')
    dims = tuple(int(d) for d in dims)
    if len(dims) != 3:
        raise ValueError(f'dims must be (X, Y, Z), got {dims}')
    out = np.zeros(dims, bool)
    lo = np.maximum(offset, 0)
    hi = np.minimum(offset + mask.shape, dims)
    if np.any(hi <= lo):
        return out
    src = tuple(slice(a - o, b - o) for a, b, o in zip(lo, hi, offset))
    dst = tuple(slice(a, b) for a, b in zip(lo, hi))
    out[dst] = mask[src].astype(bool)
    return out


def save_sample(path, sample: SceneSample) -> None:
    """
    Write ``sample`` to ``path`` (see the module docstring) atomically.

    The data goes to a temporary file beside ``path`` that is renamed at the end, so a reader
    never sees a partial file. The bytes depend only on the sample's content.
    """
    path = os.fspath(path)
    objs = sample.objects
    for i, o in enumerate(objs):
        if o.complete.shape != o.observed.shape or o.complete.ndim != 3:
            raise ValueError(
                f'object {i}: complete {o.complete.shape} and observed '
                f'{o.observed.shape} must be equal 3D shapes'
            )
    X = sample.grid.dims
    if sample.tsdf_vox.shape != tuple(X) or sample.known.shape != tuple(X):
        raise ValueError(
            f'tsdf_vox {sample.tsdf_vox.shape} and known {sample.known.shape} must '
            f'match grid dims {X}'
        )
    kf = sample.keyframes
    arrays = {
        'format_version': np.array(FORMAT_VERSION, np.int64),
        'name': np.array(str(sample.name)),
        'grid_origin_m': np.asarray(sample.grid.origin_m, np.float64),
        'grid_voxel_size_m': np.array(sample.grid.voxel_size_m, np.float64),
        'grid_dims': np.asarray(sample.grid.dims, np.int64),
        'tsdf_vox': np.ascontiguousarray(sample.tsdf_vox, np.float32),
        'known': np.ascontiguousarray(sample.known, bool),
        'kf_images': np.ascontiguousarray(kf.images, np.uint8),
        'kf_depths_m': np.ascontiguousarray(kf.depths_m, np.float32),
        'kf_K': np.ascontiguousarray(kf.K, np.float32),
        'kf_T_world_cam': np.ascontiguousarray(kf.T_world_cam, np.float64),
        'obj_class_id': np.array([o.class_id for o in objs], np.int64),
        'obj_box_m': np.array([np.asarray(o.box_m, np.float64) for o in objs], np.float64).reshape(
            -1, 6
        ),
        'obj_offset_vox': np.array(
            [np.asarray(o.offset_vox, np.int64) for o in objs], np.int64
        ).reshape(-1, 3),
        'obj_dims': np.array([o.complete.shape for o in objs], np.int64).reshape(-1, 3),
        'obj_observed_fraction': np.array([o.observed_fraction for o in objs], np.float64),
        'obj_complete': np.concatenate(
            [o.complete.reshape(-1) for o in objs] + [np.zeros(0, bool)]
        ).astype(bool),
        'obj_observed': np.concatenate(
            [o.observed.reshape(-1) for o in objs] + [np.zeros(0, bool)]
        ).astype(bool),
    }
    if sample.realism != 'clean' or sample.ground_truth_frame != 'world':
        arrays['realism'] = np.array(str(sample.realism))
        arrays['ground_truth_frame'] = np.array(str(sample.ground_truth_frame))
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    tmp = os.path.join(directory, f'.{os.path.basename(path)}.{os.getpid()}.tmp')
    try:
        # Fixed member timestamps (zipfile's default 1980-01-01) keep the bytes reproducible.
        with zipfile.ZipFile(tmp, 'w', compression=zipfile.ZIP_DEFLATED) as zf:
            for key in sorted(arrays):
                info = zipfile.ZipInfo(key + '.npy', date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                with zf.open(info, 'w', force_zip64=True) as f:
                    np.lib.format.write_array(f, arrays[key], allow_pickle=False)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _field(data, path: str, key: str) -> np.ndarray:
    if key not in data.files:
        raise ValueError(f'{path}: missing key {key!r} (is this a RevealNet scene sample?)')
    try:
        value = data[key]
    except Exception as exc:  # zlib / zip / format errors of a damaged member
        raise ValueError(f'{path}: key {key!r} cannot be read ({exc})') from exc
    kind, ndim = _KEYS[key] if key in _KEYS else _OPTIONAL_KEYS[key][:2]
    ok_kind = {'i': 'iu', 'u': 'u', 'f': 'f', 'b': 'b', 'U': 'U'}[kind]
    if value.dtype.kind not in ok_kind or value.ndim != ndim:
        raise ValueError(
            f'{path}: key {key!r} has dtype {value.dtype} and shape {value.shape}, '
            f'expected kind {kind!r} with {ndim} dims'
        )
    return value


def load_sample(path) -> SceneSample:
    """
    Read a scene written by ``save_sample``.

    Raises ValueError naming the file and the key when the file is missing, not an npz, damaged,
    from another format version, or has arrays of the wrong dtype or shape.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f'{path}: no such scene sample file')
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:
        raise ValueError(f'{path}: not a readable npz scene sample ({exc})') from exc
    with data:
        if not hasattr(data, 'files'):
            raise ValueError(f'{path}: holds a single array, not a scene sample')
        f = {key: _field(data, path, key) for key in _KEYS}
        for key, (_, _, absent) in _OPTIONAL_KEYS.items():
            f[key] = _field(data, path, key) if key in data.files else np.array(absent)
    frame = str(f['ground_truth_frame'])
    if frame not in ('', 'unknown', *GROUND_TRUTH_FRAMES):
        raise ValueError(
            f"{path}: key 'ground_truth_frame' is {frame!r}, not one of {GROUND_TRUTH_FRAMES}"
        )
    version = int(f['format_version'])
    if version != FORMAT_VERSION:
        raise ValueError(
            f"{path}: key 'format_version' is {version}, this code reads {FORMAT_VERSION}"
        )
    dims = tuple(int(d) for d in f['grid_dims'])
    if len(dims) != 3 or f['grid_origin_m'].shape != (3,):
        raise ValueError(f"{path}: key 'grid_dims'/'grid_origin_m' must have 3 entries")
    for key in ('tsdf_vox', 'known'):
        if f[key].shape != dims:
            raise ValueError(f'{path}: key {key!r} has shape {f[key].shape}, grid_dims is {dims}')
    grid = Grid(tuple(float(v) for v in f['grid_origin_m']), float(f['grid_voxel_size_m']), dims)
    try:
        keyframes = Keyframes(f['kf_images'], f['kf_depths_m'], f['kf_K'], f['kf_T_world_cam'])
    except ValueError as exc:
        raise ValueError(f"{path}: keys 'kf_*' are inconsistent: {exc}") from exc
    n = len(f['obj_class_id'])
    for key, shape in (
        ('obj_box_m', (n, 6)),
        ('obj_offset_vox', (n, 3)),
        ('obj_dims', (n, 3)),
        ('obj_observed_fraction', (n,)),
    ):
        if f[key].shape != shape:
            raise ValueError(f'{path}: key {key!r} has shape {f[key].shape}, expected {shape}')
    sizes = np.prod(f['obj_dims'], axis=1) if n else np.zeros(0, np.int64)
    total = int(sizes.sum())
    for key in ('obj_complete', 'obj_observed'):
        if f[key].shape != (total,):
            raise ValueError(
                f'{path}: key {key!r} has {f[key].shape[0]} values, obj_dims need {total}'
            )
    if np.any(f['obj_dims'] < 0):
        raise ValueError(f"{path}: key 'obj_dims' has negative entries")
    objects = []
    start = 0
    for i in range(n):
        shape = tuple(int(d) for d in f['obj_dims'][i])
        stop = start + int(sizes[i])
        objects.append(
            ObjectAnnotation(
                class_id=int(f['obj_class_id'][i]),
                box_m=f['obj_box_m'][i].copy(),
                offset_vox=f['obj_offset_vox'][i].astype(np.int64),
                complete=f['obj_complete'][start:stop].reshape(shape),
                observed=f['obj_observed'][start:stop].reshape(shape),
                observed_fraction=float(f['obj_observed_fraction'][i]),
            )
        )
        start = stop
    return SceneSample(
        str(f['name']),
        grid,
        f['tsdf_vox'].astype(np.float32),
        f['known'].astype(bool),
        keyframes,
        objects,
        realism=str(f['realism']),
        ground_truth_frame=frame or ('world' if str(f['realism']) == 'clean' else 'unknown'),
    )
