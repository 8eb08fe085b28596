"""
Writes completion results to files (used by ``revealnet replay`` and the demo).

Layout of ``out_dir``::

    objects.json              every object's summary (what the ROS service returns) + run info
    objects/<id>_<class>.ply  completed object surface (world frame, metres, class colour)
    objects/<id>_<class>.npz  dense occupancy: origin_m (3,), voxel_size_m (), occupancy and
                              observed (X, Y, Z) bool, plus class_id, score, box_min_m, box_max_m;
                              voxel i has its centre at origin_m + (i + 0.5) * voxel_size_m
    scene_mesh.ply            the fused surface
    preview.png               top and side views: fused scan, boxes, labels, completed voxels

Every file loads without running code (npz with ``allow_pickle=False``).
"""

from dataclasses import dataclass
import json
import os
import re

import numpy as np

from revealnet_core.classes import CLASS_COLORS, CLASS_NAMES
from revealnet_core.io.atomic import atomic_write
from revealnet_core.objects import CompletedObject

RESULT_ENTRIES = ('objects.json', 'objects', 'scene_mesh.ply', 'preview.png')  # out_dir's layout
OBJECT_FILE_RE = re.compile(r'^\d+_[a-z]+\.(ply|npz)$')
GRID_KEYS = (
    'origin_m',
    'voxel_size_m',
    'occupancy',
    'observed',
    'class_id',
    'score',
    'box_min_m',
    'box_max_m',
)


@dataclass(frozen=True)
class ExportConfig:
    """What the exporter writes."""

    object_mesh: str = 'marching_cubes'  # or 'cubes': one box per occupied voxel
    preview: bool = True
    preview_max_points: int = 40000  # fused-scan points drawn in the preview
    preview_dpi: int = 110
    predicted_lighten: float = 0.5  # predicted voxels: class colour blended to white
    preview_elev_deg: float = 35.0  # viewpoint of the preview's 3D panels
    preview_azim_deg: float = -60.0

    def __post_init__(self):
        if self.object_mesh not in ('marching_cubes', 'cubes'):
            raise ValueError(
                f"object_mesh must be 'marching_cubes' or 'cubes', got {self.object_mesh!r}"
            )


def object_basename(obj: CompletedObject) -> str:
    return f'{int(obj.id)}_{obj.class_name}'


def occupancy_mesh(obj: CompletedObject, style: str = 'marching_cubes'):
    """
    World-frame ``trimesh.Trimesh`` of an object's occupancy (class-coloured vertices).

    ``marching_cubes``: the 0.5 level set of the zero-padded occupancy (vertex at padded index
    ``p`` -> ``origin_m + (p - 1 + 0.5) * voxel_size_m``); ``cubes``: one voxel-sized box per
    occupied voxel. An empty occupancy gives an empty mesh.
    """
    import trimesh

    occupancy = np.asarray(obj.occupancy, bool)
    if occupancy.ndim != 3:
        raise ValueError(f'occupancy must be (X, Y, Z), got {occupancy.shape}')
    color = (np.asarray(CLASS_COLORS[obj.class_id]) * 255).astype(np.uint8)
    origin = np.asarray(obj.origin_m, np.float64)
    voxel = float(obj.voxel_size_m)
    if not occupancy.any():
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), process=False)
    if style == 'cubes':
        idx = np.argwhere(occupancy)
        unit = trimesh.creation.box(extents=(voxel, voxel, voxel))
        n_v = len(unit.vertices)
        centers = origin + (idx + 0.5) * voxel  # (N, 3)
        vertices = (centers[:, None, :] + unit.vertices[None]).reshape(-1, 3)
        faces = (unit.faces[None] + (np.arange(len(idx)) * n_v)[:, None, None]).reshape(-1, 3)
    elif style == 'marching_cubes':
        from skimage.measure import marching_cubes

        padded = np.pad(occupancy.astype(np.float32), 1)
        verts, faces, _, _ = marching_cubes(padded, level=0.5)
        vertices = origin + (verts - 1 + 0.5) * voxel
    else:
        raise ValueError(f"style must be 'marching_cubes' or 'cubes', got {style!r}")
    colors = np.tile(np.append(color, 255)[None], (len(vertices), 1))
    return trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False)


def save_object_grid(path: str, obj: CompletedObject) -> None:
    """Write an object's dense occupancy grid (see the module docstring) as ``.npz``."""
    with atomic_write(path) as f:
        _save_grid(f, obj)


def _save_grid(f, obj: CompletedObject) -> None:
    np.savez_compressed(
        f,
        origin_m=np.asarray(obj.origin_m, np.float64),
        voxel_size_m=np.float64(obj.voxel_size_m),
        occupancy=np.asarray(obj.occupancy, bool),
        observed=np.asarray(obj.observed, bool),
        class_id=np.int64(obj.class_id),
        score=np.float64(obj.score),
        box_min_m=np.asarray(obj.box_min_m, np.float64),
        box_max_m=np.asarray(obj.box_max_m, np.float64),
    )


def load_object_grid(path: str) -> dict[str, np.ndarray]:
    """Read a grid written by :func:`save_object_grid`; ValueError naming the file if bad."""
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in GRID_KEYS if k not in data.files]
            if missing:
                raise ValueError(f'{path}: not a RevealNet object grid (missing {missing})')
            out = {k: data[k] for k in GRID_KEYS}
    except ValueError as err:
        if str(err).startswith(str(path)):
            raise
        raise ValueError(f'{path}: cannot read object grid: {err}') from err
    except (OSError, EOFError) as err:
        raise ValueError(f'{path}: cannot read object grid: {err}') from err
    occ, obs = out['occupancy'], out['observed']
    if (
        occ.ndim != 3
        or occ.dtype != bool
        or obs.shape != occ.shape
        or out['origin_m'].shape != (3,)
    ):
        raise ValueError(
            f'{path}: bad shapes: occupancy {occ.shape} {occ.dtype}, observed '
            f'{obs.shape}, origin_m {out["origin_m"].shape}'
        )
    return out


def _export_mesh(mesh, path: str) -> None:
    if len(mesh.faces) == 0:  # trimesh cannot write an empty PLY; write a valid empty one
        data = (
            b'ply\nformat binary_little_endian 1.0\nelement vertex 0\n'
            b'property float x\nproperty float y\nproperty float z\n'
            b'element face 0\nproperty list uchar int vertex_indices\nend_header\n'
        )
    else:
        data = mesh.export(file_type='ply')
    with atomic_write(path) as f:
        f.write(data)


def write_results(
    out_dir: str,
    objects: list[CompletedObject],
    volume,
    keyframes=None,
    frame_counts: dict | None = None,
    extra: dict | None = None,
    config: ExportConfig = ExportConfig(),
) -> dict:
    """
    Write ``objects`` and the fused ``volume`` (a ``TSDFVolume``) to ``out_dir``.

    Args:
        keyframes: the colour keyframes used (only their count is recorded).
        frame_counts: e.g. frames read / fused / dropped by reason, stored in objects.json.
        extra: more JSON-able run information stored under ``"run"``.

    Returns:
        The dict written to ``objects.json``. Every file is written whole or not at all
        (:func:`revealnet_core.io.atomic.atomic_write`); ``objects.json`` is replaced after the
        new object files are written, and the ``objects/<id>_<class>.*`` files of an earlier
        run that it no longer names are removed only then.
    """
    objects_dir = os.path.join(out_dir, 'objects')
    os.makedirs(objects_dir, exist_ok=True)

    entries = []
    for obj in objects:
        base = object_basename(obj)
        _export_mesh(
            occupancy_mesh(obj, config.object_mesh), os.path.join(objects_dir, base + '.ply')
        )
        save_object_grid(os.path.join(objects_dir, base + '.npz'), obj)
        entry = obj.summary()
        entry['origin_m'] = [round(float(v), 6) for v in obj.origin_m]
        entry['voxel_size_m'] = float(obj.voxel_size_m)
        entry['dims'] = [int(n) for n in np.shape(obj.occupancy)]
        entry['mesh'] = f'objects/{base}.ply'
        entry['grid'] = f'objects/{base}.npz'
        entries.append(entry)

    scene_mesh = volume.extract_mesh()
    _export_mesh(scene_mesh, os.path.join(out_dir, 'scene_mesh.ply'))
    grid = volume.observed_grid()
    summary = {
        'objects': entries,
        'num_objects': len(entries),
        'frames': dict(frame_counts or {}),
        'volume': {
            'voxel_size_m': float(volume.config.voxel_size_m),
            'frames_integrated': int(volume.frames_integrated),
            'memory_bytes': int(volume.memory_bytes),
            'observed_origin_m': None if grid is None else [float(v) for v in grid.origin_m],
            'observed_dims': None if grid is None else [int(n) for n in grid.dims],
            'keyframes': 0 if keyframes is None else len(keyframes),
            'scene_mesh_faces': int(len(scene_mesh.faces)),
        },
        'run': dict(extra or {}),
    }
    with atomic_write(os.path.join(out_dir, 'objects.json'), 'w') as f:
        json.dump(summary, f, indent=2)
    written = {os.path.basename(e[key]) for e in entries for key in ('mesh', 'grid')}
    for name in os.listdir(objects_dir):
        if OBJECT_FILE_RE.match(name) and name not in written:
            os.remove(os.path.join(objects_dir, name))
    if config.preview:
        write_preview(os.path.join(out_dir, 'preview.png'), objects, scene_mesh, config)
    return summary


def _box_edges(lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    """The 12 edges ``(2, 3)`` of an axis-aligned box."""
    corners = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    return [
        corners[[i, j]]
        for i in range(8)
        for j in range(i + 1, 8)
        if np.count_nonzero(corners[i] != corners[j]) == 1
    ]


def write_preview(
    path: str, objects: list[CompletedObject], scene_mesh, config: ExportConfig = ExportConfig()
) -> None:
    """
    Two 3D views from the same viewpoint: left the fused partial scan (mesh vertices, vertex
    colours or grey), right the completed objects (voxels in class colour, lighter where
    predicted, darker where observed) with their boxes and "class score" labels.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    vertices = np.asarray(scene_mesh.vertices, np.float64).reshape(-1, 3)
    rng = np.random.default_rng(0)
    if len(vertices) > config.preview_max_points:
        pick = rng.choice(len(vertices), config.preview_max_points, replace=False)
    else:
        pick = np.arange(len(vertices))
    scan = vertices[pick]
    scan_colors = np.full((len(scan), 3), 0.55)
    visual = getattr(scene_mesh, 'visual', None)
    if getattr(visual, 'kind', None) == 'vertex' and len(vertices):
        rgb = np.asarray(visual.vertex_colors)[pick, :3] / 255.0
        if rgb.std() > 0.01:  # a mesh without fused colour comes back uniform
            scan_colors = rgb
    if len(scan):  # shade by height so that the grey surface reads as 3D
        z = scan[:, 2]
        shade = 0.55 + 0.45 * (z - z.min()) / max(float(np.ptp(z)), 1e-6)
        scan_colors = scan_colors * shade[:, None]

    everything = [scan] + [obj.voxel_centers_m()[0] for obj in objects]
    points = np.concatenate([p for p in everything if len(p)] or [np.zeros((1, 3))])
    lo_all, hi_all = points.min(0), points.max(0)
    half = max(float((hi_all - lo_all).max()) / 2, 0.5)
    mid = (lo_all + hi_all) / 2

    figure = Figure(figsize=(14, 7), dpi=config.preview_dpi)
    FigureCanvasAgg(figure)
    titles = ('fused partial scan', f'completed objects ({len(objects)})')
    for panel, title in enumerate(titles):
        ax = figure.add_subplot(1, 2, panel + 1, projection='3d')
        ax.set_title(title)
        ax.view_init(elev=config.preview_elev_deg, azim=config.preview_azim_deg)
        for axis, set_lim in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
            set_lim(mid[axis] - half, mid[axis] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel('x (m)')
        ax.set_ylabel('y (m)')
        ax.set_zlabel('z (m)')
        if panel == 0:
            ax.scatter(
                scan[:, 0],
                scan[:, 1],
                scan[:, 2],
                s=0.6,
                c=scan_colors,
                alpha=0.6,
                linewidths=0,
                depthshade=False,
            )
            continue
        floor = scan[scan[:, 2] < lo_all[2] + 0.1] if len(scan) else scan
        ax.scatter(
            floor[:, 0],
            floor[:, 1],
            floor[:, 2],
            s=0.3,
            c='0.8',
            alpha=0.3,
            linewidths=0,
            depthshade=False,
        )
        for obj in objects:
            base = np.asarray(CLASS_COLORS[obj.class_id])
            light = base + (1 - base) * config.predicted_lighten
            dark = base * 0.6
            centers, observed = obj.voxel_centers_m()
            colors = np.where(observed[:, None], dark[None], light[None])
            ax.scatter(
                centers[:, 0],
                centers[:, 1],
                centers[:, 2],
                s=5,
                c=colors,
                marker='s',
                linewidths=0,
                depthshade=True,
            )
            lo, hi = np.asarray(obj.box_min_m), np.asarray(obj.box_max_m)
            for edge in _box_edges(lo, hi):
                ax.plot(edge[:, 0], edge[:, 1], edge[:, 2], color=base, linewidth=1.2)
            ax.text(
                lo[0],
                lo[1],
                hi[2] + 0.05,
                f'{obj.class_name} {obj.score:.2f}',
                color=base * 0.8,
                fontsize=8,
            )
    handles = [Rectangle((0, 0), 1, 1, color=CLASS_COLORS[i]) for i in range(len(CLASS_NAMES))]
    figure.legend(handles, CLASS_NAMES, loc='lower center', ncol=len(CLASS_NAMES), fontsize=9)
    figure.suptitle(
        'RevealNet: dark voxels were observed, light voxels are predicted (hidden parts)'
    )
    with atomic_write(path) as f:
        figure.savefig(f, format='png')
