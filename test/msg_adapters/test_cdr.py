"""CDR bytes built from numpy deserialise, with rclpy, to the messages rclpy builds itself."""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2
import trimesh
from visualization_msgs.msg import Marker, MarkerArray

from msg_adapters.cdr import cdr_types, serialize
from msg_adapters.mesh import mesh_marker_from_trimesh
from msg_adapters.objects import (
    marker_array_from_objects,
    MarkerConfig,
    point_cloud_from_objects,
    TRIANGLE_LIST,
)
from msg_adapters.types import rclpy_types
from revealnet_core.objects import CompletedObject


def _same_message(cdr_msg, rclpy_msg, cls):
    """
    Our bytes and rclpy's deserialise to equal messages and have the same length.

    (The bytes themselves may differ in CDR padding, which rclpy leaves uninitialised, and the
    rclpy message compares equal only after its float32 fields went through float32.)
    """
    data, expected = serialize(cdr_msg), serialize_message(rclpy_msg)
    assert len(data) == len(expected)
    assert deserialize_message(data, cls) == deserialize_message(expected, cls)


def _objects(rng):
    objects = []
    for i, dims in enumerate([(3, 2, 1), (4, 4, 5), (1, 1, 1)]):
        occ = rng.random(dims) < 0.6
        occ.flat[0] = True
        objects.append(
            CompletedObject(
                id=10 + i,
                class_id=i + 1,
                score=float(rng.random()),
                box_min_m=np.array([i, 0.0, 0.0]),
                box_max_m=np.array([i + 0.3, 0.2, 0.1]),
                origin_m=np.array([i, 0.0, 0.0]),
                voxel_size_m=0.05,
                occupancy=occ,
                observed=occ & (rng.random(dims) < 0.5),
            )
        )
    return objects


def test_default_marker():
    _same_message(cdr_types().new('visualization_msgs/msg/Marker'), Marker(), Marker)


@pytest.mark.parametrize('ns', ['', 'a', 'abc', 'scene/mesh'])  # string lengths move padding
def test_mesh_marker(ns):
    mesh = trimesh.creation.icosphere(2)
    mesh.visual.vertex_colors = np.random.default_rng(0).integers(0, 256, (len(mesh.vertices), 4))
    args = dict(frame_id='map', stamp_ns=1_234_567_890_123, ns=ns, max_triangles=200)
    expected = mesh_marker_from_trimesh(mesh, **args)
    got = mesh_marker_from_trimesh(mesh, types=cdr_types(), **args)
    assert expected.type == TRIANGLE_LIST and len(expected.points) == 600
    _same_message(got, expected, Marker)


@pytest.mark.parametrize('box_style', ['lines', 'cube'])
def test_object_markers_and_points(box_style):
    objects = _objects(np.random.default_rng(1))
    config = MarkerConfig(box_style=box_style, max_marker_voxels=30)
    _same_message(
        marker_array_from_objects(objects, 'odom', 5, config, types=cdr_types()),
        marker_array_from_objects(objects, 'odom', 5, config),
        MarkerArray,
    )
    _same_message(
        point_cloud_from_objects(objects, 'odom', 5, types=cdr_types()),
        point_cloud_from_objects(objects, 'odom', 5, types=rclpy_types()),
        PointCloud2,
    )
    _same_message(
        marker_array_from_objects([], 'odom', 5, types=cdr_types()),
        marker_array_from_objects([], 'odom', 5),
        MarkerArray,
    )


def test_bad_messages():
    types = cdr_types()
    with pytest.raises(ValueError, match='has no field'):
        types.new('visualization_msgs/msg/Marker', colour=1)
    with pytest.raises(ValueError, match='not in the typestore'):
        types.new('nope_msgs/msg/Nothing')
    marker = types.new('visualization_msgs/msg/Marker', points=np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r'shape \(N, fields\)'):
        serialize(marker)


def test_unset_fixed_arrays_serialise_as_zeros_like_rclpy():
    from geometry_msgs.msg import PoseWithCovariance

    data = serialize(cdr_types().new('geometry_msgs/msg/PoseWithCovariance'))
    assert data == serialize_message(PoseWithCovariance())  # 36 float64 covariance zeros
