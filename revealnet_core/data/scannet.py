"""
Readers for real scans: ScanNet ``.sens`` RGB-D streams and Scan2CAD CAD alignments.

``.sens`` (version 4, little endian): ``uint32 version``, ``uint64 n`` + ``n`` bytes sensor
name, four 4x4 float32 row-major matrices (colour intrinsics, colour extrinsics, depth intrinsics,
depth extrinsics), ``int32`` colour compression (0 raw, 1 png, 2 jpeg), ``int32`` depth
compression (0 raw_ushort, 1 zlib_ushort), ``uint32`` colour width, height, depth width, height,
``float32 depth_shift`` (depth units per metre), ``uint64`` number of frames; per frame a 4x4
float32 camera-to-world pose (``-inf`` entries mark an invalid pose), ``uint64`` colour and depth
timestamps, ``uint64`` colour and depth byte counts, then the compressed colour and depth bytes.

Scan2CAD ``full_annotations.json``: a list of scans with ``id_scan``, ``trs`` (the scan's
translation, rotation quaternion ``[qw, qx, qy, qz]`` and scale) and ``aligned_models`` (each with
``catid_cad``, ``id_cad``, ``trs``, ``bbox``, ``center``, ``sym``). A ``trs`` gives
``M = T * R * S``; ``M_scan`` maps scan coordinates to Scan2CAD's alignment frame and ``M_cad`` the
CAD model (``shapenet/<catid>/<id>/models/model_normalized.obj``) into the same frame, so the model
in scan coordinates (our world: the frame of the ``.sens`` poses, z up) is
``inv(M_scan) @ M_cad``.

``scene_from_scannet`` fuses the frames and voxelises the aligned models of the eight classes
(``SYNSET_TO_CLASS``; other synsets are ignored) as complete ground truth. Without per-object
rendering, the observed mask of a real scan is the complete voxels on the fused surface
(``known`` and ``|tsdf| < 1`` voxel). Colour frames are resized to the depth resolution and used
with the depth intrinsics (ScanNet's colour and depth are registered up to that approximation).
"""

from dataclasses import dataclass, field
import json
import os
import struct
import zlib

import numpy as np

from revealnet_core.classes import SYNSET_TO_CLASS
from revealnet_core.fusion.keyframes import KeyframeConfig
from revealnet_core.fusion.tsdf import TSDFConfig

SENS_VERSION = 4
COLOR_COMPRESSION = {-1: 'unknown', 0: 'raw', 1: 'png', 2: 'jpeg'}
DEPTH_COMPRESSION = {-1: 'unknown', 0: 'raw_ushort', 1: 'zlib_ushort', 2: 'occi_ushort'}
MAX_FRAME_BYTES = 1 << 30  # a larger colour or depth blob is corruption


class SensFrameError(ValueError):
    """
    A frame whose colour or depth does not decode; ``cause`` is the scan session's drop cause
    (``bad_encoding``: undecodable data; ``size_mismatch``: another size than the header's).
    """

    def __init__(self, message: str, cause: str = 'bad_encoding'):
        super().__init__(message)
        self.cause = cause


def sens_drop_cause(err: ValueError) -> str:
    """The scan session's drop cause of a frame error (``bad_encoding`` unless it says)."""
    return getattr(err, 'cause', 'bad_encoding')


class _Reader:
    """Little-endian fields from a binary file; errors name the file and the field."""

    def __init__(self, f, path: str):
        self.f = f
        self.path = path

    def read(self, n: int, what: str) -> bytes:
        data = self.f.read(n)
        if len(data) != n:
            raise ValueError(
                f'{self.path}: truncated while reading {what} (wanted {n} bytes, got {len(data)})'
            )
        return data

    def unpack(self, fmt: str, what: str):
        size = struct.calcsize('<' + fmt)
        values = struct.unpack('<' + fmt, self.read(size, what))
        return values[0] if len(values) == 1 else values

    def matrix(self, what: str) -> np.ndarray:
        return np.frombuffer(self.read(64, what), '<f4').reshape(4, 4).copy()

    def skip(self, n: int, what: str) -> None:
        """Seek over ``n`` bytes; ValueError (like :meth:`read`) when the file ends first."""
        at = self.f.tell()
        end = os.fstat(self.f.fileno()).st_size
        if at + n > end:
            raise ValueError(
                f'{self.path}: truncated while reading {what} (wanted {n} bytes, got {end - at})'
            )
        self.f.seek(n, os.SEEK_CUR)


@dataclass
class SensHeader:
    path: str
    version: int
    sensor_name: str
    intrinsic_color: np.ndarray  # (4, 4) float32
    extrinsic_color: np.ndarray
    intrinsic_depth: np.ndarray
    extrinsic_depth: np.ndarray
    color_compression: str
    depth_compression: str
    color_width: int
    color_height: int
    depth_width: int
    depth_height: int
    depth_shift: float  # depth units per metre (1000: millimetres)
    num_frames: int

    @property
    def K_depth(self) -> np.ndarray:
        """``(3, 3)`` float64 depth intrinsics."""
        return self.intrinsic_depth[:3, :3].astype(np.float64)

    @property
    def K_color(self) -> np.ndarray:
        return self.intrinsic_color[:3, :3].astype(np.float64)


@dataclass
class SensFrame:
    index: int
    T_world_cam: np.ndarray | None  # (4, 4) float64, None where the pose is invalid (-inf)
    timestamp_color: int
    timestamp_depth: int
    color_data: bytes
    depth_data: bytes

    def depth_m(self, header: SensHeader) -> np.ndarray:
        """``(H, W)`` float32 metres (0 = invalid); :class:`SensFrameError` when it does not
        decode to the header's size (zlib is inflated to at most that size)."""
        h, w = header.depth_height, header.depth_width
        expected = h * w * 2
        if header.depth_compression == 'zlib_ushort':
            try:
                inflate = zlib.decompressobj()
                raw = inflate.decompress(self.depth_data, expected + 1)
            except zlib.error as exc:
                raise SensFrameError(
                    f'{header.path}: frame {self.index} depth_data is not valid zlib ({exc})'
                ) from exc
        elif header.depth_compression == 'raw_ushort':
            raw = self.depth_data
        else:
            raise SensFrameError(
                f'{header.path}: depth_compression {header.depth_compression!r} is not supported'
            )
        if len(raw) != expected:
            raise SensFrameError(
                f'{header.path}: frame {self.index} depth_data holds '
                f'{"more than " if len(raw) > expected else ""}{len(raw)} '
                f'bytes, expected {expected} for {w} x {h} uint16',
                'size_mismatch',
            )
        depth = np.frombuffer(raw, '<u2').reshape(h, w)
        return (depth.astype(np.float32) / np.float32(header.depth_shift)).astype(np.float32)

    def color_rgb(self, header: SensHeader) -> np.ndarray:
        """``(H, W, 3)`` uint8 RGB at the colour resolution; :class:`SensFrameError` when it
        does not decode to the header's size (checked from the JPEG / PNG header first)."""
        import cv2

        from revealnet_core.io.image_codecs import (
            decode_image,
            encoded_image_info,
            ImageCodecError,
        )

        h, w = header.color_height, header.color_width
        if header.color_compression in ('jpeg', 'png'):
            try:
                info = encoded_image_info(self.color_data)
                if (info.width, info.height) != (w, h):
                    raise SensFrameError(
                        f'{header.path}: frame {self.index} colour is {info.width} x '
                        f'{info.height}, header says {w} x {h}',
                        'size_mismatch',
                    )
                img = decode_image(self.color_data, cv2.IMREAD_COLOR, info=info)
            except ImageCodecError as exc:
                raise SensFrameError(
                    f'{header.path}: frame {self.index} color_data is not a valid '
                    f'{header.color_compression} image ({exc})'
                ) from exc
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        elif header.color_compression == 'raw':
            if len(self.color_data) != h * w * 3:
                raise SensFrameError(
                    f'{header.path}: frame {self.index} color_data holds '
                    f'{len(self.color_data)} bytes, expected {h * w * 3}',
                    'size_mismatch',
                )
            img = np.frombuffer(self.color_data, np.uint8).reshape(h, w, 3).copy()
        else:
            raise SensFrameError(
                f'{header.path}: color_compression {header.color_compression!r} is not supported'
            )
        return img


def _read_header(r: _Reader) -> SensHeader:
    version = r.unpack('I', 'version')
    if version != SENS_VERSION:
        raise ValueError(
            f'{r.path}: version is {version}, only version {SENS_VERSION} .sens '
            'files are supported'
        )
    n = r.unpack('Q', 'sensor_name length')
    if n > 4096:
        raise ValueError(f'{r.path}: sensor_name length {n} is implausible (corrupt header)')
    name = r.read(n, 'sensor_name').decode('utf-8', errors='replace')
    mats = [
        r.matrix(w)
        for w in ('intrinsic_color', 'extrinsic_color', 'intrinsic_depth', 'extrinsic_depth')
    ]
    ctype = r.unpack('i', 'color_compression_type')
    dtype = r.unpack('i', 'depth_compression_type')
    if ctype not in (0, 1, 2):
        raise ValueError(
            f'{r.path}: color_compression_type {ctype} '
            f'({COLOR_COMPRESSION.get(ctype, "invalid")}) is not supported'
        )
    if dtype not in (0, 1):
        raise ValueError(
            f'{r.path}: depth_compression_type {dtype} '
            f'({DEPTH_COMPRESSION.get(dtype, "invalid")}) is not supported'
        )
    cw, ch, dw, dh = (
        r.unpack('I', f) for f in ('color_width', 'color_height', 'depth_width', 'depth_height')
    )
    shift = r.unpack('f', 'depth_shift')
    if not shift > 0:
        raise ValueError(f'{r.path}: depth_shift must be positive, got {shift}')
    if min(dw, dh) == 0:
        raise ValueError(f'{r.path}: depth_width x depth_height is {dw} x {dh}')
    frames = r.unpack('Q', 'num_frames')
    K = mats[2][:3, :3]
    if not (np.isfinite(K).all() and K[0, 0] > 0 and K[1, 1] > 0):
        raise ValueError(f'{r.path}: intrinsic_depth is not a valid camera matrix: {K.tolist()}')
    return SensHeader(
        r.path,
        version,
        name,
        *mats,
        COLOR_COMPRESSION[ctype],
        DEPTH_COMPRESSION[dtype],
        cw,
        ch,
        dw,
        dh,
        float(shift),
        int(frames),
    )


def _read_frame(r: _Reader, index: int, skip: bool = False) -> SensFrame | None:
    """The next frame; with ``skip`` its colour and depth bytes are seeked over (None)."""
    pose = r.matrix(f'frame {index} camera_to_world').astype(np.float64)
    tc = r.unpack('Q', f'frame {index} timestamp_color')
    td = r.unpack('Q', f'frame {index} timestamp_depth')
    nc = r.unpack('Q', f'frame {index} color_size_bytes')
    nd = r.unpack('Q', f'frame {index} depth_size_bytes')
    if nc > MAX_FRAME_BYTES or nd > MAX_FRAME_BYTES:
        raise ValueError(
            f'{r.path}: frame {index} color/depth_size_bytes {nc}/{nd} is '
            'implausible (corrupt file)'
        )
    if skip:
        r.skip(nc + nd, f'frame {index} color_data + depth_data')
        return None
    color = r.read(nc, f'frame {index} color_data')
    depth = r.read(nd, f'frame {index} depth_data')
    valid = bool(np.isfinite(pose).all())
    return SensFrame(index, pose if valid else None, tc, td, color, depth)


def read_sens_header(path) -> SensHeader:
    path = os.fspath(path)
    with open(path, 'rb') as f:
        return _read_header(_Reader(f, path))


def iter_sens_frames(path, stride: int = 1, max_frames: int | None = None):
    """
    Yield ``(header, frame)`` for frames ``0, stride, 2 * stride, ...`` of a ``.sens`` file.

    Streams: one frame is in memory at a time and the frames in between are seeked over (their
    fixed fields are still read: the format has no index). Corruption or truncation before the
    last yielded frame raises ValueError naming the file and the field, after the frames before
    it were yielded.
    """
    if stride < 1:
        raise ValueError(f'stride must be >= 1, got {stride}')
    path = os.fspath(path)
    with open(path, 'rb') as f:
        r = _Reader(f, path)
        header = _read_header(r)
        emitted = 0
        for i in range(header.num_frames):
            frame = _read_frame(r, i, skip=i % stride != 0)
            if frame is not None:
                yield header, frame
                emitted += 1
                if max_frames is not None and emitted >= max_frames:
                    return


def write_sens(
    path,
    frames: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    K_depth: np.ndarray,
    K_color: np.ndarray | None = None,
    depth_shift: float = 1000.0,
    sensor_name: str = 'revealnet',
) -> None:
    """
    Write a version 4 ``.sens`` file (jpeg colour, zlib_ushort depth), e.g. for tests.

    Args:
        frames: ``(color_rgb (Hc, Wc, 3) uint8, depth_m (H, W) float, T_world_cam (4, 4))``;
            a pose containing ``-inf`` marks an invalid pose.
    """
    import cv2

    if not frames:
        raise ValueError('frames is empty')
    ch, cw = frames[0][0].shape[:2]
    dh, dw = frames[0][1].shape
    K4 = np.eye(4, dtype=np.float32)
    K4[:3, :3] = K_depth
    Kc = np.eye(4, dtype=np.float32)
    Kc[:3, :3] = K_color if K_color is not None else K_depth
    name = sensor_name.encode()
    out = [struct.pack('<IQ', SENS_VERSION, len(name)), name]
    for m in (Kc, np.eye(4), K4, np.eye(4)):
        out.append(np.asarray(m, '<f4').tobytes())
    out.append(struct.pack('<iiIIIIfQ', 2, 1, cw, ch, dw, dh, depth_shift, len(frames)))
    for i, (color, depth, T) in enumerate(frames):
        ok, jpg = cv2.imencode(
            '.jpg', cv2.cvtColor(color, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95]
        )
        if not ok:
            raise ValueError(f'frame {i}: colour could not be jpeg-encoded')
        units = np.clip(np.rint(np.asarray(depth) * depth_shift), 0, 65535).astype('<u2')
        z = zlib.compress(units.tobytes())
        out.append(np.asarray(T, '<f4').tobytes())
        out.append(struct.pack('<QQQQ', i * 33333, i * 33333, len(jpg), len(z)))
        out.append(jpg.tobytes())
        out.append(z)
    with open(path, 'wb') as f:
        f.write(b''.join(out))


# --- Scan2CAD -----------------------------------------------------------------------------------


def matrix_from_trs(trs: dict, where: str = 'trs') -> np.ndarray:
    """``M = T * R * S`` ``(4, 4)`` from a Scan2CAD ``trs`` (quaternion ``[qw, qx, qy, qz]``)."""
    try:
        t = np.asarray(trs['translation'], np.float64)
        q = np.asarray(trs['rotation'], np.float64)
        s = np.asarray(trs['scale'], np.float64)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f'{where}: needs translation, rotation and scale ({exc!r})') from exc
    if t.shape != (3,) or q.shape != (4,) or s.shape != (3,):
        raise ValueError(
            f'{where}: translation (3,), rotation (4,) and scale (3,) expected, got '
            f'{t.shape}, {q.shape}, {s.shape}'
        )
    if not (np.isfinite(t).all() and np.isfinite(q).all() and np.isfinite(s).all()):
        raise ValueError(f'{where}: contains non-finite values')
    norm = np.linalg.norm(q)
    if norm < 1e-9:
        raise ValueError(f'{where}: rotation quaternion is zero')
    w, x, y, z = q / norm
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    M = np.eye(4)
    M[:3, :3] = R * s[None, :]
    M[:3, 3] = t
    return M


@dataclass
class CADAlignment:
    catid_cad: str
    id_cad: str
    class_id: int | None  # None: not one of the eight classes
    M_cad: np.ndarray  # (4, 4) CAD -> Scan2CAD alignment frame
    bbox: np.ndarray  # (3,) half extents in CAD coordinates
    center: np.ndarray  # (3,) box centre in CAD coordinates
    sym: str


@dataclass
class Scan2CADScan:
    id_scan: str
    M_scan: np.ndarray  # (4, 4) scan -> alignment frame
    models: list[CADAlignment] = field(default_factory=list)

    def T_world_cad(self, model: CADAlignment) -> np.ndarray:
        """``(4, 4)`` CAD coordinates -> scan (world) coordinates: ``inv(M_scan) @ M_cad``."""
        return np.linalg.inv(self.M_scan) @ model.M_cad


def parse_scan2cad_entry(entry: dict, source: str = 'annotation') -> Scan2CADScan:
    """One element of ``full_annotations.json``; errors name ``source`` and the field."""
    if not isinstance(entry, dict):
        raise ValueError(f'{source}: an entry must be an object, got {type(entry).__name__}')
    for key in ('id_scan', 'trs', 'aligned_models'):
        if key not in entry:
            raise ValueError(f'{source}: entry misses {key!r}')
    scan = Scan2CADScan(
        str(entry['id_scan']), matrix_from_trs(entry['trs'], f'{source}: {entry["id_scan"]} trs')
    )
    if not isinstance(entry['aligned_models'], list):
        raise ValueError(f'{source}: {scan.id_scan} aligned_models must be a list')
    for i, m in enumerate(entry['aligned_models']):
        where = f'{source}: {scan.id_scan} aligned_models[{i}]'
        if not isinstance(m, dict):
            raise ValueError(f'{where} must be an object')
        for key in ('catid_cad', 'id_cad', 'trs'):
            if key not in m:
                raise ValueError(f'{where} misses {key!r}')
        catid = str(m['catid_cad'])
        scan.models.append(
            CADAlignment(
                catid,
                str(m['id_cad']),
                SYNSET_TO_CLASS.get(catid),
                matrix_from_trs(m['trs'], f'{where}.trs'),
                np.asarray(m.get('bbox', [0, 0, 0]), np.float64),
                np.asarray(m.get('center', [0, 0, 0]), np.float64),
                str(m.get('sym', '')),
            )
        )
    return scan


def read_scan2cad_annotations(path) -> dict[str, Scan2CADScan]:
    """All scans of a ``full_annotations.json`` by ``id_scan``."""
    path = os.fspath(path)
    try:
        with open(path) as f:
            data = json.load(f)
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f'{path}: not a readable Scan2CAD annotation JSON ({exc})') from exc
    if not isinstance(data, list):
        raise ValueError(f'{path}: top level must be a list of scans')
    out = {}
    for i, entry in enumerate(data):
        scan = parse_scan2cad_entry(entry, f'{path}[{i}]')
        out[scan.id_scan] = scan
    return out


def cad_mesh_path(shapenet_root, catid: str, id_cad: str) -> str:
    return os.path.join(os.fspath(shapenet_root), catid, id_cad, 'models', 'model_normalized.obj')


def load_cad_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(V, 3)`` and triangles ``(F, 3)`` of an OBJ file (polygons fanned)."""
    path = os.fspath(path)
    vertices, faces = [], []
    line_no = 0
    try:
        with open(path, errors='replace') as f:
            for line in f:
                line_no += 1
                parts = line.split()
                if not parts:
                    continue
                if parts[0] == 'v':
                    vertices.append([float(x) for x in parts[1:4]])
                elif parts[0] == 'f':
                    idx = [int(p.split('/')[0]) for p in parts[1:]]
                    idx = [i - 1 if i > 0 else len(vertices) + i for i in idx]
                    faces += [[idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1)]
    except OSError as exc:
        raise ValueError(f'{path}: cannot read CAD mesh ({exc})') from exc
    except (ValueError, IndexError) as exc:
        raise ValueError(f'{path}: line {line_no} is not valid OBJ ({exc})') from exc
    v = np.asarray(vertices, np.float64).reshape(-1, 3)
    fa = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(fa) == 0 or fa.min() < 0 or fa.max() >= len(v):
        raise ValueError(f'{path}: no faces or face indices outside the {len(v)} vertices')
    return v, fa


@dataclass(frozen=True)
class ScanNetConfig:
    tsdf: TSDFConfig = field(default_factory=TSDFConfig)  # voxel, truncation, depth range
    frame_stride: int = 10  # ScanNet runs at 30 Hz: fuse every 10th frame
    max_frames: int | None = None
    keyframes: KeyframeConfig = field(default_factory=lambda: KeyframeConfig(max_keyframes=40))
    margin_voxels: int = 2


def scene_from_scannet(
    sens_path,
    scan: Scan2CADScan,
    shapenet_root,
    config: ScanNetConfig = ScanNetConfig(),
    device='cpu',
):
    """Fuse a ``.sens`` scan and voxelise its Scan2CAD models (module docstring) -> SceneSample."""
    import cv2

    from revealnet_core.data.sample import ObjectAnnotation, SceneSample
    from revealnet_core.data.voxelize import lattice_offset, voxelize_mesh
    from revealnet_core.fusion import KeyframeStore, TSDFVolume
    from revealnet_core.fusion.surface import observed_surface

    volume = TSDFVolume(config.tsdf, device=device)
    store = KeyframeStore(config.keyframes)
    for header, frame in iter_sens_frames(sens_path, config.frame_stride, config.max_frames):
        if frame.T_world_cam is None:
            continue
        T = frame.T_world_cam.copy()
        T[:3, :3] = orthonormalised(T[:3, :3])
        depth = frame.depth_m(header)
        color = cv2.resize(
            frame.color_rgb(header),
            (header.depth_width, header.depth_height),
            interpolation=cv2.INTER_AREA,
        )
        volume.integrate(depth, header.K_depth, T)
        store.add(color, depth, header.K_depth, T)
    grid = volume.observed_grid(config.margin_voxels)
    if grid is None:
        raise ValueError(f'{os.fspath(sens_path)}: no frame with a valid pose and depth')
    crop = volume.extract(grid)
    surface = observed_surface(crop.tsdf_vox, crop.known)
    v = config.tsdf.voxel_size_m
    grid_lattice = lattice_offset(grid.origin_m, v)
    dims = np.asarray(grid.dims)
    objects = []
    for model in scan.models:
        if model.class_id is None:
            continue
        verts, faces = load_cad_mesh(cad_mesh_path(shapenet_root, model.catid_cad, model.id_cad))
        T = scan.T_world_cad(model)
        world = verts @ T[:3, :3].T + T[:3, 3]
        offset, complete = voxelize_mesh(world, faces, v)
        local = offset - grid_lattice
        lo = np.maximum(local, 0)
        hi = np.minimum(local + complete.shape, dims)
        if np.any(hi <= lo):
            continue
        complete = complete[tuple(slice(a - o, b - o) for a, b, o in zip(lo, hi, local))]
        region = tuple(slice(a, b) for a, b in zip(lo, hi))
        observed = complete & surface[region]
        n = int(complete.sum())
        if n == 0:
            continue
        objects.append(
            ObjectAnnotation(
                class_id=int(model.class_id),
                box_m=np.concatenate([world.min(0), world.max(0)]),
                offset_vox=lo.astype(np.int64),
                complete=complete,
                observed=observed,
                observed_fraction=float(observed.sum() / n),
            )
        )
    return SceneSample(
        scan.id_scan,
        grid,
        crop.tsdf_vox.astype(np.float32),
        crop.known.astype(bool),
        store.keyframes(),
        objects,
    )


def orthonormalised(R: np.ndarray) -> np.ndarray:
    """Nearest rotation to a float32-rounded rotation matrix."""
    U, _, Vt = np.linalg.svd(R)
    Q = U @ Vt
    if np.linalg.det(Q) < 0:
        U[:, -1] *= -1
        Q = U @ Vt
    return Q
