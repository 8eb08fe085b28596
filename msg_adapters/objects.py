"""
Completed objects -> ``visualization_msgs/MarkerArray`` and ``sensor_msgs/PointCloud2``.

Coordinates and colours are computed with numpy for all voxels at once. The only per-voxel
Python work left is creating the ``Point`` / ``ColorRGBA`` objects that a Marker requires (rclpy:
about 1.2 us each plus about 1.3 us each to serialise, i.e. ~0.13 s for 50k voxels), so the voxel
markers are capped at ``MarkerConfig.max_marker_voxels`` voxels in total (evenly strided per
object when over the cap). The PointCloud2 is one numpy buffer and is never capped.
"""

from dataclasses import dataclass

import numpy as np

from msg_adapters.types import make_header, rclpy_types
from revealnet_core.classes import CLASS_COLORS

# Marker constants (the same in every ROS 2 distribution).
CUBE, LINE_LIST, CUBE_LIST, TEXT_VIEW_FACING, TRIANGLE_LIST = 1, 5, 6, 9, 11
ADD, DELETEALL = 0, 3

# sensor_msgs/PointField datatypes
_POINT_FIELD_TYPES = {
    np.dtype('int8'): 1,
    np.dtype('uint8'): 2,
    np.dtype('int16'): 3,
    np.dtype('uint16'): 4,
    np.dtype('int32'): 5,
    np.dtype('uint32'): 6,
    np.dtype('float32'): 7,
    np.dtype('float64'): 8,
}
_POINT_FIELD_DTYPES = {v: k for k, v in _POINT_FIELD_TYPES.items()}

# One point per completed voxel; aligned offsets, 20 bytes per point, little-endian.
POINT_DTYPE = np.dtype(
    {
        'names': ['x', 'y', 'z', 'instance', 'class', 'score', 'observed'],
        'formats': ['<f4', '<f4', '<f4', '<u2', 'u1', '<f4', 'u1'],
        'offsets': [0, 4, 8, 12, 14, 16, 15],
        'itemsize': 20,
    }
)

_BOX_EDGES = np.array(
    [
        (0, 1),
        (2, 3),
        (4, 5),
        (6, 7),  # along x
        (0, 2),
        (1, 3),
        (4, 6),
        (5, 7),  # along y
        (0, 4),
        (1, 5),
        (2, 6),
        (3, 7),  # along z
    ]
)


@dataclass(frozen=True)
class MarkerConfig:
    """How completed objects are drawn."""

    box_style: str = 'lines'  # 'lines' (LINE_LIST edges) or 'cube' (translucent CUBE)
    box_alpha: float = 0.25  # alpha of a 'cube' box
    line_width_m: float = 0.02
    text_height_m: float = 0.12
    voxel_scale: float = 0.9  # cube edge as a fraction of the voxel size
    predicted_lighten: float = 0.5  # predicted voxels: class colour blended this far to white
    predicted_alpha: float = 0.6
    observed_alpha: float = 1.0
    max_marker_voxels: int = 20000  # total CUBE_LIST points over all objects (see module doc)
    namespace: str = 'revealnet'

    def __post_init__(self):
        if self.box_style not in ('lines', 'cube'):
            raise ValueError(f"box_style must be 'lines' or 'cube', got {self.box_style!r}")
        if self.max_marker_voxels < 0:
            raise ValueError(f'max_marker_voxels must be >= 0, got {self.max_marker_voxels}')


def voxel_colors(
    class_id: int, observed: np.ndarray, config: MarkerConfig = MarkerConfig()
) -> np.ndarray:
    """``(N, 4)`` float32 RGBA: class colour for observed voxels, lightened for predicted ones."""
    if not 0 <= class_id < len(CLASS_COLORS):
        raise ValueError(f'class_id must be in [0, {len(CLASS_COLORS)}), got {class_id}')
    base = np.asarray(CLASS_COLORS[class_id], np.float32)
    light = base + (1.0 - base) * np.float32(config.predicted_lighten)
    observed = np.asarray(observed, bool)
    rgba = np.empty((observed.size, 4), np.float32)
    rgba[:, :3] = np.where(observed[:, None], base[None], light[None])
    rgba[:, 3] = np.where(observed, config.observed_alpha, config.predicted_alpha)
    return rgba


def box_corners_m(box_min_m: np.ndarray, box_max_m: np.ndarray) -> np.ndarray:
    """``(8, 3)`` corners; corner ``i`` takes max on axis ``a`` when bit ``a`` of ``i`` is set."""
    lo, hi = np.asarray(box_min_m, np.float64), np.asarray(box_max_m, np.float64)
    bits = (np.arange(8)[:, None] >> np.arange(3)[None, :]) & 1
    return np.where(bits == 1, hi[None], lo[None])


def marker_voxel_budget(num_voxels: list[int], max_total: int) -> list[int]:
    """How many voxels of each object go into the markers so that the sum is <= ``max_total``."""
    total = sum(num_voxels)
    if total <= max_total:
        return list(num_voxels)
    return [int(n * max_total // total) for n in num_voxels]


def _stride_pick(n: int, keep: int) -> np.ndarray:
    """``keep`` evenly spread indices into ``range(n)``."""
    if keep >= n:
        return np.arange(n)
    return (np.arange(keep) * n // max(keep, 1)).astype(np.int64)


def _base_marker(
    types,
    header,
    ns: str,
    marker_id: int,
    marker_type: int,
    rgba,
    scale_xyz,
    position=(0.0, 0.0, 0.0),
):
    r, g, b, a = (float(v) for v in rgba)
    x, y, z = (float(v) for v in position)
    sx, sy, sz = (float(v) for v in scale_xyz)
    pose = types.new(
        'geometry_msgs/msg/Pose',
        position=types.new('geometry_msgs/msg/Point', x=x, y=y, z=z),
        orientation=types.new('geometry_msgs/msg/Quaternion', x=0.0, y=0.0, z=0.0, w=1.0),
    )
    return dict(
        header=header,
        ns=ns,
        id=int(marker_id),
        type=marker_type,
        action=ADD,
        pose=pose,
        scale=types.new('geometry_msgs/msg/Vector3', x=sx, y=sy, z=sz),
        color=types.new('std_msgs/msg/ColorRGBA', r=r, g=g, b=b, a=a),
        frame_locked=False,
    )


def marker_array_from_objects(
    objects, frame_id: str, stamp_ns: int, config: MarkerConfig = MarkerConfig(), types=None
):
    """
    A MarkerArray drawing ``objects`` (list of ``CompletedObject``, world frame ``frame_id``).

    Markers, in order: one DELETEALL, then per object (ids = object ids) a box in namespace
    ``<ns>/boxes`` (LINE_LIST of the 12 edges or a translucent CUBE), a TEXT_VIEW_FACING label
    ``"<class> <score:.2f>"`` above the box in ``<ns>/labels``, and the completed voxel centres as
    one CUBE_LIST with per-point colours from :func:`voxel_colors` in ``<ns>/voxels`` (omitted
    for an object without voxels).
    """
    types = rclpy_types() if types is None else types
    marker = 'visualization_msgs/msg/Marker'
    header = make_header(types, frame_id, stamp_ns)
    ns = config.namespace
    markers = [
        types.new(
            marker,
            header=header,
            ns='',
            id=0,
            action=DELETEALL,
            pose=types.new(
                'geometry_msgs/msg/Pose',
                orientation=types.new('geometry_msgs/msg/Quaternion', w=1.0),
            ),
        )
    ]
    budget = marker_voxel_budget([obj.num_voxels for obj in objects], config.max_marker_voxels)
    for obj, keep in zip(objects, budget):
        color = (*CLASS_COLORS[obj.class_id], 1.0)
        lo = np.asarray(obj.box_min_m, np.float64)
        hi = np.asarray(obj.box_max_m, np.float64)
        if config.box_style == 'lines':
            fields = _base_marker(
                types,
                header,
                f'{ns}/boxes',
                obj.id,
                LINE_LIST,
                color,
                (config.line_width_m, 0.0, 0.0),
            )
            fields['points'] = types.points(box_corners_m(lo, hi)[_BOX_EDGES.reshape(-1)])
        else:
            fields = _base_marker(
                types,
                header,
                f'{ns}/boxes',
                obj.id,
                CUBE,
                (*CLASS_COLORS[obj.class_id], config.box_alpha),
                np.maximum(hi - lo, 1e-3),
                (lo + hi) / 2,
            )
        markers.append(types.new(marker, **fields))

        top = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2] + config.text_height_m])
        fields = _base_marker(
            types,
            header,
            f'{ns}/labels',
            obj.id,
            TEXT_VIEW_FACING,
            color,
            (0.0, 0.0, config.text_height_m),
            top,
        )
        fields['text'] = f'{obj.class_name} {obj.score:.2f}'
        markers.append(types.new(marker, **fields))

        if keep == 0:
            continue
        centers_m, observed = obj.voxel_centers_m()
        pick = _stride_pick(len(centers_m), keep)
        edge = obj.voxel_size_m * config.voxel_scale
        fields = _base_marker(
            types, header, f'{ns}/voxels', obj.id, CUBE_LIST, color, (edge, edge, edge)
        )
        fields['points'] = types.points(centers_m[pick])
        fields['colors'] = types.colors(voxel_colors(obj.class_id, observed[pick], config))
        markers.append(types.new(marker, **fields))
    return types.new('visualization_msgs/msg/MarkerArray', markers=markers)


def points_from_objects(objects) -> np.ndarray:
    """``(N,)`` :data:`POINT_DTYPE` records: every completed voxel centre of every object."""
    parts = []
    for obj in objects:
        centers_m, observed = obj.voxel_centers_m()
        part = np.zeros(len(centers_m), POINT_DTYPE)
        part['x'], part['y'], part['z'] = centers_m.T
        part['instance'] = obj.id
        part['class'] = obj.class_id
        part['score'] = obj.score
        part['observed'] = observed
        parts.append(part)
    return np.concatenate(parts) if parts else np.zeros(0, POINT_DTYPE)


def point_cloud_from_points(points: np.ndarray, frame_id: str, stamp_ns: int, types=None):
    """
    An unorganised PointCloud2 (height 1) from a structured array (any numeric fields).

    Field offsets and the point step are the dtype's; data is the array's bytes, little-endian.
    """
    points = np.asarray(points)
    if points.ndim != 1 or points.dtype.names is None:
        raise ValueError(
            f'points must be a 1-D structured array, got {points.dtype} {points.shape}'
        )
    types = rclpy_types() if types is None else types
    fields = []
    for name in points.dtype.names:
        field_dtype, offset = points.dtype.fields[name][:2]
        base = field_dtype.newbyteorder('=') if field_dtype.byteorder != '|' else field_dtype
        if field_dtype.byteorder == '>' or base not in _POINT_FIELD_TYPES:
            raise ValueError(f'field {name!r} has unsupported dtype {field_dtype}')
        fields.append(
            types.new(
                'sensor_msgs/msg/PointField',
                name=name,
                offset=int(offset),
                datatype=_POINT_FIELD_TYPES[base],
                count=1,
            )
        )
    data = np.ascontiguousarray(points).view(np.uint8).reshape(-1)
    return types.new(
        'sensor_msgs/msg/PointCloud2',
        header=make_header(types, frame_id, stamp_ns),
        height=1,
        width=len(points),
        fields=fields,
        is_bigendian=False,
        point_step=points.dtype.itemsize,
        row_step=points.dtype.itemsize * len(points),
        data=data,
        is_dense=True,
    )


def point_cloud_from_objects(objects, frame_id: str, stamp_ns: int, types=None):
    """A PointCloud2 of all completed voxels: x, y, z, instance, class, score, observed."""
    return point_cloud_from_points(points_from_objects(objects), frame_id, stamp_ns, types)


def points_from_point_cloud(msg) -> np.ndarray:
    """
    ``(height * width,)`` structured array of a PointCloud2's fields (rclpy or rosbags).

    Honours ``point_step``, ``row_step`` padding and ``is_bigendian``; the result is native-endian.
    """
    names, formats, offsets = [], [], []
    order = '>' if msg.is_bigendian else '<'
    for field in msg.fields:
        if int(field.datatype) not in _POINT_FIELD_DTYPES:
            raise ValueError(f'PointField {field.name!r} has unknown datatype {field.datatype}')
        base = _POINT_FIELD_DTYPES[int(field.datatype)].newbyteorder(order)
        names.append(str(field.name))
        formats.append(base if int(field.count) == 1 else (base, int(field.count)))
        offsets.append(int(field.offset))
    height, width, point_step = int(msg.height), int(msg.width), int(msg.point_step)
    row_step = int(msg.row_step)
    dtype = np.dtype(
        {'names': names, 'formats': formats, 'offsets': offsets, 'itemsize': point_step}
    )
    buffer = (
        np.frombuffer(msg.data, np.uint8)
        if not isinstance(msg.data, np.ndarray)
        else (msg.data.reshape(-1))
    )
    if row_step < width * point_step or buffer.size < row_step * height:
        raise ValueError(
            f'PointCloud2 of {height} x {width} points with point_step {point_step} and row_step '
            f'{row_step} does not fit {buffer.size} bytes'
        )
    rows = buffer[: row_step * height].reshape(height, row_step)[:, : width * point_step]
    records = np.ascontiguousarray(rows).reshape(-1).view(dtype)
    native = np.dtype(
        {
            'names': names,
            'offsets': offsets,
            'itemsize': point_step,
            'formats': [
                np.dtype(f).newbyteorder('=')
                if not isinstance(f, tuple)
                else (f[0].newbyteorder('='), f[1])
                for f in formats
            ],
        }
    )
    return records.astype(native)


def points_from_marker(marker) -> np.ndarray:
    """``(N, 3)`` float64 of a Marker's ``points`` (for checks and consumers of the markers)."""
    return np.array([(p.x, p.y, p.z) for p in marker.points], np.float64).reshape(-1, 3)


def colors_from_marker(marker) -> np.ndarray:
    """``(N, 4)`` float32 RGBA of a Marker's per-point ``colors``."""
    return np.array([(c.r, c.g, c.b, c.a) for c in marker.colors], np.float32).reshape(-1, 4)
