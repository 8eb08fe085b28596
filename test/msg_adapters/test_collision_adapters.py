"""Completed objects -> closed conservative collision meshes and moveit_msgs CollisionObjects."""

import dataclasses

import numpy as np
import pytest
import trimesh

from msg_adapters.collision import (
    ADD,
    APPEND,
    box_mesh,
    collision_mesh,
    collision_object_from_object,
    collision_remove,
    DEFAULT_MARGIN,
    meshes_from_collision_object,
    MOVE,
    object_id_of,
    operation_of,
    REMOVE,
)
from msg_adapters.types import header_stamp_ns, jazzy_typestore, rosbags_types
from revealnet_core.objects import CompletedObject

STAMP_NS = 42_000_000_017
VOXEL = 0.05
ORIGIN = np.array([1.0, -2.0, 0.25])
MSGTYPE = 'moveit_msgs/msg/CollisionObject'


def _object(occupancy, object_id=7, class_id=5):
    occupancy = np.asarray(occupancy, bool)
    return CompletedObject(
        id=object_id,
        class_id=class_id,
        score=0.9,
        box_min_m=ORIGIN.copy(),
        box_max_m=ORIGIN + np.array(occupancy.shape) * VOXEL,
        origin_m=ORIGIN.copy(),
        voxel_size_m=VOXEL,
        occupancy=occupancy,
        observed=occupancy.copy(),
    )


def _ball(n=15, radius=6.5):
    g = np.indices((n, n, n)).transpose(1, 2, 3, 0) - (n - 1) / 2
    return (g**2).sum(-1) < radius**2


def _chair():
    occ = np.zeros((11, 11, 19), bool)
    occ[:, :, 8:10] = True  # seat
    occ[:, 9:11, 10:] = True  # back
    for x in (0, 10):
        for y in (0, 10):
            occ[x, y, :8] = True  # legs
    return occ


def _random(seed):
    rng = np.random.default_rng(seed)
    dims = rng.integers(1, 10, 3)
    occ = rng.random(dims) < rng.uniform(0.1, 0.8)
    occ.flat[rng.integers(occ.size)] = True
    return occ


SHAPES = {
    'voxel': np.ones((1, 1, 1), bool),
    'diagonal': np.eye(4, dtype=bool)[:, :, None] | np.eye(4, dtype=bool)[:, ::-1, None],
    'ball': _ball(),
    'chair': _chair(),
    **{f'random{seed}': _random(seed) for seed in range(6)},
}


def _cube_points(obj) -> np.ndarray:
    """Points just inside every corner of every occupied voxel's cube, and the centres."""
    idx = np.argwhere(obj.occupancy)
    offsets = np.vstack([((np.arange(8)[:, None] >> np.arange(3)) & 1) * 0.98 + 0.01, [0.5] * 3])
    return (obj.origin_m + (idx[:, None, :] + offsets[None]) * obj.voxel_size_m).reshape(-1, 3)


def _check_closed_cover(obj, vertices, triangles, max_triangles):
    assert vertices.dtype == np.float64 and vertices.shape[1:] == (3,)
    assert triangles.shape[1:] == (3,) and np.issubdtype(triangles.dtype, np.integer)
    assert len(triangles) <= max_triangles
    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0  # wound outwards
    assert mesh.contains(_cube_points(obj)).all()
    return mesh


def _distance_to_cubes(obj, points) -> np.ndarray:
    """Per point, the per-axis (Chebyshev) distance to the nearest occupied voxel cube, voxels."""
    idx = np.argwhere(obj.occupancy)[None]
    p = ((points - obj.origin_m) / obj.voxel_size_m)[:, None]
    return np.maximum(np.maximum(idx - p, p - (idx + 1)), 0).max(-1).min(1)


@pytest.mark.parametrize('name', sorted(SHAPES))
def test_full_resolution_mesh_is_closed_covers_the_voxel_cubes_within_the_margin(name):
    obj = _object(SHAPES[name])
    vertices, triangles = collision_mesh(obj, max_triangles=100_000)
    mesh = _check_closed_cover(obj, vertices, triangles, 100_000)
    cubes_volume = obj.num_voxels * VOXEL**3
    box_volume = np.prod(np.ptp(np.argwhere(obj.occupancy), axis=0) + 1) * VOXEL**3
    assert cubes_volume <= mesh.volume <= box_volume + 1e-12
    if len(triangles) > 12:  # not the box
        assert _distance_to_cubes(obj, vertices).max() <= DEFAULT_MARGIN + 1e-6


@pytest.mark.parametrize('margin', [0.1, 0.5, 0.9])
def test_margin(margin):
    obj = _object(SHAPES['chair'])
    vertices, triangles = collision_mesh(obj, 100_000, margin=margin)
    _check_closed_cover(obj, vertices, triangles, 100_000)
    assert _distance_to_cubes(obj, vertices).max() == pytest.approx(margin, abs=1e-5)


@pytest.mark.parametrize('name', ['ball', 'chair', 'random1', 'random4'])
@pytest.mark.parametrize('max_triangles', [12, 60, 300, 1000, 2000])
def test_budget_coarsens_conservatively(name, max_triangles):
    obj = _object(SHAPES[name])
    full = trimesh.Trimesh(*collision_mesh(obj, 100_000), process=False)
    vertices, triangles = collision_mesh(obj, max_triangles)
    mesh = _check_closed_cover(obj, vertices, triangles, max_triangles)
    assert mesh.volume >= full.volume - 1e-12


def test_coarsened_chair_is_not_the_box():
    obj = _object(SHAPES['chair'])
    assert len(collision_mesh(obj, 100_000)[1]) > 1000
    vertices, triangles = collision_mesh(obj, 1000)
    assert 100 < len(triangles) <= 1000
    box_volume = np.prod(np.ptp(np.argwhere(obj.occupancy), axis=0) + 1) * VOXEL**3
    assert trimesh.Trimesh(vertices, triangles, process=False).volume < box_volume


def test_cuboid_and_tiny_budget_give_the_box_of_the_occupied_voxels():
    occ = np.zeros((6, 5, 4), bool)
    occ[1:4, 2:5, 0:3] = True
    obj = _object(occ)
    vertices, triangles = collision_mesh(obj, 2000)
    assert len(triangles) == 12
    lo = ORIGIN + np.array([1, 2, 0]) * VOXEL
    np.testing.assert_allclose(vertices.min(0), lo)
    np.testing.assert_allclose(vertices.max(0), lo + np.array([3, 3, 3]) * VOXEL)
    _check_closed_cover(obj, vertices, triangles, 12)
    obj = _object(SHAPES['ball'])
    vertices, triangles = collision_mesh(obj, 12)
    assert len(vertices) == 8 and len(triangles) == 12


def test_empty_occupancy_gives_the_object_box():
    obj = _object(np.zeros((3, 3, 3), bool))
    vertices, triangles = collision_mesh(obj, 2000)
    np.testing.assert_allclose(vertices.min(0), obj.box_min_m)
    np.testing.assert_allclose(vertices.max(0), obj.box_max_m)
    assert trimesh.Trimesh(vertices, triangles, process=False).volume == pytest.approx(
        np.prod(obj.box_max_m - obj.box_min_m)
    )


def test_box_mesh_is_closed_and_outward():
    vertices, triangles = box_mesh([0, 0, 0], [1, 2, 3])
    mesh = trimesh.Trimesh(vertices, triangles, process=False)
    assert mesh.is_watertight and mesh.volume == pytest.approx(6.0)


def test_bad_arguments():
    obj = _object(SHAPES['chair'])
    with pytest.raises(ValueError, match='max_triangles'):
        collision_mesh(obj, 11)
    for margin in (0.0, 1.0):
        with pytest.raises(ValueError, match='margin'):
            collision_mesh(obj, 2000, margin=margin)
    with pytest.raises(ValueError, match='occupancy'):
        collision_mesh(dataclasses.replace(obj, occupancy=np.ones((2, 2), bool)), 2000)
    with pytest.raises(ValueError, match='voxel_size_m'):
        collision_mesh(dataclasses.replace(obj, voxel_size_m=0.0), 2000)
    for operation in (REMOVE, MOVE, 'remove', 'grow'):
        with pytest.raises(ValueError, match='operation'):
            collision_object_from_object(obj, 'map', 0, operation=operation, types=rosbags_types())


def _check_collision_object(msg, obj, max_triangles, operation=ADD, frame_id='map'):
    assert msg.header.frame_id == frame_id and header_stamp_ns(msg) == STAMP_NS
    assert msg.id == f'revealnet/{obj.id}' and object_id_of(msg) == obj.id
    assert msg.type.key == obj.class_name and msg.type.db == ''
    assert operation_of(msg) == operation
    for pose in (msg.pose, *msg.mesh_poses):
        p, q = pose.position, pose.orientation
        assert (p.x, p.y, p.z, q.x, q.y, q.z, q.w) == (0, 0, 0, 0, 0, 0, 1)
    assert len(msg.meshes) == len(msg.mesh_poses) == 1
    assert len(msg.primitives) == len(msg.planes) == len(msg.subframe_names) == 0
    ((vertices, triangles),) = meshes_from_collision_object(msg)
    expected_vertices, expected_triangles = collision_mesh(obj, max_triangles)
    np.testing.assert_array_equal(vertices, expected_vertices)
    np.testing.assert_array_equal(triangles, expected_triangles)


def test_collision_object_fields_and_rosbags_cdr_round_trip():
    obj = _object(SHAPES['chair'], object_id=31)
    types = rosbags_types()
    msg = collision_object_from_object(obj, 'map', STAMP_NS, 500, types=types)
    _check_collision_object(msg, obj, 500)
    typestore = jazzy_typestore()
    back = typestore.deserialize_cdr(typestore.serialize_cdr(msg, MSGTYPE), MSGTYPE)
    _check_collision_object(back, obj, 500)
    appended = collision_object_from_object(obj, 'map', STAMP_NS, 500, 'append', types=types)
    assert operation_of(appended) == APPEND
    prefixed = collision_object_from_object(obj, 'map', 0, types=types, id_prefix='scan/')
    assert prefixed.id == 'scan/31' and object_id_of(prefixed, 'scan/') == 31
    assert object_id_of(prefixed) is None


def test_collision_remove():
    types = rosbags_types()
    msg = collision_remove(31, 'map', STAMP_NS, types=types)
    assert msg.id == 'revealnet/31' and operation_of(msg) == REMOVE
    assert msg.header.frame_id == 'map' and header_stamp_ns(msg) == STAMP_NS
    assert len(msg.meshes) == len(msg.mesh_poses) == len(msg.primitives) == 0
    typestore = jazzy_typestore()
    back = typestore.deserialize_cdr(typestore.serialize_cdr(msg, MSGTYPE), MSGTYPE)
    assert back.id == 'revealnet/31' and operation_of(back) == REMOVE


def test_rclpy_and_cdr_families_give_the_same_messages():
    from moveit_msgs.msg import CollisionObject
    from rclpy.serialization import deserialize_message, serialize_message

    from msg_adapters.cdr import cdr_types, serialize
    from msg_adapters.types import rclpy_types

    constants = (CollisionObject.ADD, CollisionObject.REMOVE, CollisionObject.APPEND)
    assert (ADD, REMOVE, APPEND, MOVE) == tuple(c[0] for c in (*constants, CollisionObject.MOVE))
    obj = _object(SHAPES['ball'], object_id=4)
    typestore = rosbags_types().typestore
    builds = [
        lambda types: collision_object_from_object(obj, 'map', STAMP_NS, 2000, types=types),
        lambda types: collision_remove(4, 'map', STAMP_NS, types=types),
    ]
    for build in builds:
        ours = build(rclpy_types())
        assert isinstance(ours, CollisionObject)
        data = serialize_message(ours)
        expected = deserialize_message(data, CollisionObject)
        assert expected == ours
        from_bags = typestore.serialize_cdr(build(rosbags_types()), MSGTYPE)
        assert deserialize_message(bytes(from_bags), CollisionObject) == expected
        from_cdr = serialize(build(cdr_types()))
        assert len(from_cdr) == len(data)
        assert deserialize_message(from_cdr, CollisionObject) == expected
    msg = deserialize_message(
        serialize_message(collision_object_from_object(obj, 'map', STAMP_NS, 2000)),
        CollisionObject,
    )
    _check_collision_object(msg, obj, 2000)
