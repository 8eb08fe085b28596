"""
Completed objects -> ``moveit_msgs/CollisionObject`` for motion and grasp planners.

The collision geometry is one closed triangle mesh per object (:func:`collision_mesh`), in the
header frame (the world frame of the objects, metres): ``pose`` and the one ``mesh_poses`` entry
are identity. The mesh is *conservative*, dilated rather than eroded: it encloses the whole cube
of every completed voxel (it is never inside the voxelised surface) with a small margin
(:data:`DEFAULT_MARGIN` voxels), because a planner must not find free space where the object
may be. Keeping under a triangle budget coarsens the grid (each k x k x k block becomes one voxel
if any of them is occupied), which only grows the enclosed volume; the last resort is the box of
the occupied voxels (12 triangles).

Ids are ``f'{id_prefix}{obj.id}'`` with the persistent object ids, so a later ``ADD`` of the same
object replaces it in the planning scene (``CollisionObject.msg``: "If the object previously
existed, it is replaced") and :func:`collision_remove` deletes it.

Cost: rclpy needs one ``Point`` per vertex and one ``MeshTriangle`` per triangle (about 1 us
each to build), so keep ``max_triangles`` modest (:data:`DEFAULT_MAX_TRIANGLES`). Measured for a
1964-triangle, 984-vertex object: 3.4 ms to build the rclpy message (0.7 ms of it the mesh),
1.3 ms to serialise it; the ``cdr`` family keeps the vertices a numpy array (2.4 ms to build,
2.3 ms for :func:`msg_adapters.cdr.serialize`, which writes the triangles one by one).
"""

import numpy as np

from msg_adapters.detections import _rotation_matrix
from msg_adapters.types import make_header, rclpy_types

# CollisionObject.operation (byte constants of moveit_msgs/msg/CollisionObject.msg).
ADD, REMOVE, APPEND, MOVE = 0, 1, 2, 3
OPERATIONS = {'add': ADD, 'remove': REMOVE, 'append': APPEND, 'move': MOVE}
DEFAULT_MAX_TRIANGLES = 2000
DEFAULT_MARGIN = 0.25  # voxels between the occupied voxel cubes and the mesh vertices
MIN_TRIANGLES = 12  # the box fallback
ID_PREFIX = 'revealnet/'
OBJECT_DB = ''  # ObjectType.db: no database of known objects behind the class names

# The 12 outward triangles of the box whose corner i takes max on axis a when bit a of i is set.
_BOX_TRIANGLES = np.array(
    [
        (0, 2, 3),
        (0, 3, 1),  # z = min
        (4, 5, 7),
        (4, 7, 6),  # z = max
        (0, 1, 5),
        (0, 5, 4),  # y = min
        (2, 6, 7),
        (2, 7, 3),  # y = max
        (0, 4, 6),
        (0, 6, 2),  # x = min
        (1, 3, 7),
        (1, 7, 5),  # x = max
    ],
    np.int64,
)


def box_mesh(box_min_m, box_max_m) -> tuple[np.ndarray, np.ndarray]:
    """``(8, 3)`` float64 corners and ``(12, 3)`` int64 outward triangles of an aligned box."""
    lo = np.asarray(box_min_m, np.float64).reshape(3)
    hi = np.asarray(box_max_m, np.float64).reshape(3)
    bits = (np.arange(8)[:, None] >> np.arange(3)[None, :]) & 1
    return np.where(bits == 1, hi[None], lo[None]), _BOX_TRIANGLES.copy()


def _corner_surface(occupancy: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Closed surface enclosing the cubes of the occupied voxels, in voxel units.

    Marching cubes runs on the voxel *corners*: a corner is inside (1) when any of the 8 voxels
    sharing it is occupied, so the cube of an occupied voxel is a cell with 8 inside corners,
    which the surface never enters. The level ``1 - margin`` puts the surface ``margin`` voxels
    out from the inside corners along the grid edges, and the corner grid is padded by outside
    corners (0) so it is closed. Vertex ``v`` is at corner ``v`` (voxel ``v`` spans ``v`` ..
    ``v + 1``); triangles wind outwards.
    """
    from skimage.measure import marching_cubes

    padded = np.pad(occupancy, 1)
    X, Y, Z = occupancy.shape
    corners = np.zeros((X + 1, Y + 1, Z + 1), bool)
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                corners |= padded[dx : dx + X + 1, dy : dy + Y + 1, dz : dz + Z + 1]
    grid = np.pad(corners, 1).astype(np.float32)
    verts, faces, _, _ = marching_cubes(grid, level=1.0 - margin, allow_degenerate=False)
    # skimage winds the faces so that their normals point into the higher values: flip.
    return verts.astype(np.float64) - 1.0, np.ascontiguousarray(faces[:, ::-1], np.int64)


def _coarsen(occupancy: np.ndarray, factor: int) -> np.ndarray:
    """Max-pool ``factor``-cubed blocks (zero-padded at the far end to multiples of it)."""
    pad = [(0, -n % factor) for n in occupancy.shape]
    grid = np.pad(occupancy, pad)
    X, Y, Z = (n // factor for n in grid.shape)
    return grid.reshape(X, factor, Y, factor, Z, factor).any(axis=(1, 3, 5))


def collision_mesh(
    obj, max_triangles: int = DEFAULT_MAX_TRIANGLES, margin: float = DEFAULT_MARGIN
) -> tuple[np.ndarray, np.ndarray]:
    """
    A closed (watertight) triangle mesh enclosing an object's completed occupancy.

    Returns ``(vertices (V, 3) float64, triangles (T, 3) int64)``: vertices in the world frame
    (metres), triangles indexing them, wound outwards, ``T <= max_triangles``.

    Conservative for collision checking: the mesh encloses the full cube of every occupied voxel
    of ``obj.occupancy`` (voxel ``ijk`` spans ``origin_m + [ijk, ijk + 1] * voxel_size_m``) and
    every vertex is within ``margin`` voxels (0 < margin < 1, per axis) of those cubes. Over the
    budget, the grid is coarsened by the smallest integer factor (max-pooling ``factor``-cubed
    blocks, so the coarse voxels cover the fine ones) whose surface fits, the margin then being
    in coarse voxels. The bounding box of the occupied voxels' cubes (12 triangles) is returned
    instead when it encloses less volume (a cuboid object) or when no grid fits. An empty
    occupancy gives the object's box ``box_min_m`` .. ``box_max_m``.
    """
    max_triangles = int(max_triangles)
    if max_triangles < MIN_TRIANGLES:
        raise ValueError(f'max_triangles must be >= {MIN_TRIANGLES}, got {max_triangles}')
    margin = float(margin)
    if not 0.0 < margin < 1.0:
        raise ValueError(f'margin must be in (0, 1) voxels, got {margin}')
    occupancy = np.asarray(obj.occupancy, bool)
    if occupancy.ndim != 3:
        raise ValueError(f'occupancy must be (X, Y, Z), got {occupancy.shape}')
    origin = np.asarray(obj.origin_m, np.float64).reshape(3)
    voxel = float(obj.voxel_size_m)
    if not voxel > 0:
        raise ValueError(f'voxel_size_m must be > 0, got {voxel}')
    if not occupancy.any():
        return box_mesh(obj.box_min_m, obj.box_max_m)
    idx = np.argwhere(occupancy)
    lo, hi = idx.min(axis=0), idx.max(axis=0) + 1
    occupancy = occupancy[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
    origin = origin + lo * voxel  # corner of the cropped grid
    box = box_mesh(origin, origin + (hi - lo) * voxel)
    factor, fine_triangles = 1, None
    while True:
        grid = occupancy if factor == 1 else _coarsen(occupancy, factor)
        verts, faces = _corner_surface(grid, margin)
        if len(faces) <= max_triangles:
            mesh = origin + verts * (voxel * factor), faces
            return mesh if _volume(*mesh) < _volume(*box) else box
        if max(grid.shape) <= 2:  # coarser grids do not get below this one
            return box
        if fine_triangles is None:  # the surface shrinks about as factor ** -2: skip ahead
            fine_triangles = len(faces)
            factor = max(2, int(np.sqrt(fine_triangles / max_triangles)))
        else:
            factor += 1


def _volume(vertices: np.ndarray, triangles: np.ndarray) -> float:
    """Enclosed volume of a closed, outward-wound mesh (divergence theorem)."""
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    return float(np.einsum('ij,ij->', a, np.cross(b, c))) / 6.0


def _identity_pose(types):
    return types.new(
        'geometry_msgs/msg/Pose',
        position=types.new('geometry_msgs/msg/Point', x=0.0, y=0.0, z=0.0),
        orientation=types.new('geometry_msgs/msg/Quaternion', x=0.0, y=0.0, z=0.0, w=1.0),
    )


def _operation_value(types, operation: int):
    """The ``byte`` field value of the family: rclpy takes ``bytes``, rosbags / cdr an int."""
    return bytes([operation]) if types.family == 'rclpy' else operation


def _mesh_triangles(types, triangles: np.ndarray) -> list:
    """``shape_msgs/MeshTriangle`` list of ``(T, 3)`` vertex indices (uint32)."""
    rows = np.ascontiguousarray(triangles, np.uint32).reshape(-1, 3)
    if types.family == 'rclpy':  # the class directly: skips the per-field checks of new()
        triangle = types.cls('shape_msgs/msg/MeshTriangle')
        return [triangle(vertex_indices=row) for row in rows]
    return [types.new('shape_msgs/msg/MeshTriangle', vertex_indices=row) for row in rows]


def mesh_msg(vertices: np.ndarray, triangles: np.ndarray, types=None):
    """A ``shape_msgs/Mesh`` of ``(V, 3)`` vertices (metres) and ``(T, 3)`` vertex indices."""
    types = rclpy_types() if types is None else types
    vertices = np.asarray(vertices, np.float64).reshape(-1, 3)
    triangles = np.asarray(triangles, np.int64).reshape(-1, 3)
    if len(triangles) and (triangles.min() < 0 or triangles.max() >= len(vertices)):
        raise ValueError(f'triangle indices must be in [0, {len(vertices)})')
    return types.new(
        'shape_msgs/msg/Mesh',
        triangles=_mesh_triangles(types, triangles),
        vertices=types.points(vertices),
    )


def _check_operation(operation) -> int:
    if isinstance(operation, str):
        if operation.lower() not in OPERATIONS:
            raise ValueError(f'operation must be one of {sorted(OPERATIONS)}, got {operation!r}')
        operation = OPERATIONS[operation.lower()]
    operation = int(operation)
    if operation not in (ADD, APPEND):
        raise ValueError(
            f'operation must be ADD ({ADD}) or APPEND ({APPEND}) with a mesh, got {operation}: '
            f'REMOVE is collision_remove(), and MOVE (geometry left empty) only moves the pose, '
            f'which is always identity here'
        )
    return operation


def collision_object_from_object(
    obj,
    frame_id: str,
    stamp_ns: int,
    max_triangles: int = DEFAULT_MAX_TRIANGLES,
    operation=ADD,
    types=None,
    id_prefix: str = ID_PREFIX,
    margin: float = DEFAULT_MARGIN,
):
    """
    A ``moveit_msgs/CollisionObject`` holding the :func:`collision_mesh` of ``obj``.

    ``header`` = ``frame_id`` (the objects' world frame) at ``stamp_ns``; ``pose`` identity and
    ``mesh_poses = [identity]``, so the mesh vertices are in the header frame, metres;
    ``id = f'{id_prefix}{obj.id}'``; ``type.key`` = the class name (``type.db`` empty);
    ``meshes`` = the one mesh (at most ``max_triangles`` triangles, ``margin`` voxels out: see
    :func:`collision_mesh`); ``operation`` = :data:`ADD` (replaces an existing object of the
    same id, so it is also the update) or :data:`APPEND` (also ``'add'`` / ``'append'``).
    """
    operation = _check_operation(operation)
    types = rclpy_types() if types is None else types
    vertices, triangles = collision_mesh(obj, max_triangles, margin)
    return types.new(
        'moveit_msgs/msg/CollisionObject',
        header=make_header(types, frame_id, stamp_ns),
        pose=_identity_pose(types),
        id=f'{id_prefix}{int(obj.id)}',
        type=types.new(
            'object_recognition_msgs/msg/ObjectType', key=str(obj.class_name), db=OBJECT_DB
        ),
        meshes=[mesh_msg(vertices, triangles, types)],
        mesh_poses=[_identity_pose(types)],
        operation=_operation_value(types, operation),
    )


def collision_remove(
    object_id: int, frame_id: str, stamp_ns: int, types=None, id_prefix: str = ID_PREFIX
):
    """A ``CollisionObject`` that REMOVEs ``f'{id_prefix}{object_id}'`` (header and id only)."""
    types = rclpy_types() if types is None else types
    return types.new(
        'moveit_msgs/msg/CollisionObject',
        header=make_header(types, frame_id, stamp_ns),
        pose=_identity_pose(types),
        id=f'{id_prefix}{int(object_id)}',
        operation=_operation_value(types, REMOVE),
    )


def operation_of(msg) -> int:
    """``msg.operation`` as an int (rclpy gives ``bytes`` for a ``byte`` field)."""
    value = msg.operation
    return value[0] if isinstance(value, (bytes, bytearray)) else int(value)


def object_id_of(msg, id_prefix: str = ID_PREFIX) -> int | None:
    """The object id in a CollisionObject's ``id`` written with ``id_prefix``, else None."""
    text = str(msg.id)
    rest = text[len(id_prefix) :] if text.startswith(id_prefix) else None
    return int(rest) if rest is not None and rest.isdecimal() else None


def meshes_from_collision_object(msg) -> list[tuple[np.ndarray, np.ndarray]]:
    """
    ``[(vertices (V, 3) float64, triangles (T, 3) int64)]`` of a CollisionObject's meshes, in the
    header frame (each mesh's ``mesh_poses`` entry and the object ``pose`` applied).
    """
    object_pose = _matrix(msg.pose)
    out = []
    for i, mesh in enumerate(msg.meshes):
        vertices = _points(mesh.vertices)
        triangles = np.array(
            [np.asarray(t.vertex_indices, np.int64) for t in mesh.triangles], np.int64
        ).reshape(-1, 3)
        poses = list(msg.mesh_poses)
        T = object_pose @ (_matrix(poses[i]) if i < len(poses) else np.eye(4))
        out.append((vertices @ T[:3, :3].T + T[:3, 3], triangles))
    return out


def _points(points) -> np.ndarray:
    if isinstance(points, np.ndarray):  # cdr family
        return np.asarray(points, np.float64).reshape(-1, 3)
    return np.array([(p.x, p.y, p.z) for p in points], np.float64).reshape(-1, 3)


def _matrix(pose) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _rotation_matrix(pose.orientation)
    T[:3, 3] = (pose.position.x, pose.position.y, pose.position.z)
    return T
