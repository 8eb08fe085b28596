"""Completed objects -> MarkerArray / PointCloud2, and the fused mesh -> TRIANGLE_LIST."""

import numpy as np
import pytest
import trimesh

from msg_adapters.mesh import mesh_marker_from_trimesh
from msg_adapters.objects import (
    colors_from_marker,
    CUBE,
    CUBE_LIST,
    DELETEALL,
    LINE_LIST,
    marker_array_from_objects,
    marker_voxel_budget,
    MarkerConfig,
    point_cloud_from_objects,
    points_from_marker,
    points_from_point_cloud,
    TEXT_VIEW_FACING,
    TRIANGLE_LIST,
    voxel_colors,
)
from msg_adapters.types import rclpy_types, rosbags_types
from revealnet_core.classes import CLASS_COLORS
from revealnet_core.objects import CompletedObject

FAMILIES = [rclpy_types, rosbags_types]


def _objects():
    occ_a = np.zeros((2, 2, 1), bool)
    occ_a[0, 0, 0] = occ_a[1, 0, 0] = occ_a[1, 1, 0] = True
    obs_a = np.zeros_like(occ_a)
    obs_a[0, 0, 0] = True
    a = CompletedObject(
        id=3,
        class_id=5,
        score=0.876,
        box_min_m=np.array([1.0, 2.0, 0.0]),
        box_max_m=np.array([1.2, 2.2, 0.1]),
        origin_m=np.array([1.0, 2.0, 0.0]),
        voxel_size_m=0.1,
        occupancy=occ_a,
        observed=obs_a,
    )
    occ_b = np.ones((1, 1, 2), bool)
    b = CompletedObject(
        id=7,
        class_id=1,
        score=0.5,
        box_min_m=np.array([-1.0, -1.0, 0.0]),
        box_max_m=np.array([-0.9, -0.9, 0.2]),
        origin_m=np.array([-1.0, -1.0, 0.0]),
        voxel_size_m=0.1,
        occupancy=occ_b,
        observed=occ_b.copy(),
    )
    return [a, b]


@pytest.mark.parametrize('family', FAMILIES)
def test_marker_array_agrees_with_objects(family):
    objects = _objects()
    msg = marker_array_from_objects(objects, 'map', 42, types=family())
    markers = msg.markers
    assert markers[0].action == DELETEALL
    assert len(markers) == 1 + 3 * len(objects)
    for obj, (box, label, voxels) in zip(objects, zip(*[iter(markers[1:])] * 3)):
        assert (box.type, label.type, voxels.type) == (LINE_LIST, TEXT_VIEW_FACING, CUBE_LIST)
        assert box.id == label.id == voxels.id == obj.id
        assert box.header.frame_id == 'map' and box.header.stamp.nanosec == 42
        assert voxels.pose.orientation.w == 1.0
        edges = points_from_marker(box)
        assert edges.shape == (24, 3)
        np.testing.assert_allclose(edges.min(0), obj.box_min_m)
        np.testing.assert_allclose(edges.max(0), obj.box_max_m)
        lengths = np.linalg.norm(edges[1::2] - edges[0::2], axis=1)
        np.testing.assert_allclose(
            np.sort(lengths), np.sort(np.repeat(obj.box_max_m - obj.box_min_m, 4))
        )
        assert label.text == f'{obj.class_name} {obj.score:.2f}'
        centers, observed = obj.voxel_centers_m()
        np.testing.assert_allclose(points_from_marker(voxels), centers, atol=1e-6)
        np.testing.assert_allclose(voxels.scale.x, 0.09)
        colors = colors_from_marker(voxels)
        np.testing.assert_allclose(colors, voxel_colors(obj.class_id, observed))
    # hand-computed: object a, voxel (0, 0, 0) observed, (1, 0, 0) predicted
    first_voxels = markers[3]
    np.testing.assert_allclose(
        points_from_marker(first_voxels)[:2], [[1.05, 2.05, 0.05], [1.15, 2.05, 0.05]], atol=1e-6
    )
    chair = np.array(CLASS_COLORS[5], np.float32)
    np.testing.assert_allclose(colors_from_marker(first_voxels)[0], [*chair, 1.0])
    np.testing.assert_allclose(
        colors_from_marker(first_voxels)[1], [*(chair + (1 - chair) * 0.5), 0.6], atol=1e-6
    )
    assert markers[2].text == 'chair 0.88'


def test_cube_boxes_and_voxel_cap():
    objects = _objects()
    config = MarkerConfig(box_style='cube', box_alpha=0.3, max_marker_voxels=2)
    msg = marker_array_from_objects(objects, 'map', 0, config, types=rosbags_types())
    box = msg.markers[1]
    assert box.type == CUBE and box.color.a == pytest.approx(0.3)
    np.testing.assert_allclose([box.pose.position.x, box.scale.x, box.scale.z], [1.1, 0.2, 0.1])
    # 3 + 2 voxels capped to 2 in total: 3 * 2 // 5 = 1 and 2 * 2 // 5 = 0 (omitted)
    assert marker_voxel_budget([3, 2], 2) == [1, 0]
    voxel_markers = [m for m in msg.markers if m.type == CUBE_LIST]
    assert [len(m.points) for m in voxel_markers] == [1]
    assert marker_voxel_budget([3, 2], 10) == [3, 2]


@pytest.mark.parametrize('family', FAMILIES)
def test_point_cloud_agrees_with_objects(family):
    objects = _objects()
    msg = point_cloud_from_objects(objects, 'map', 5, types=family())
    assert [f.name for f in msg.fields] == [
        'x',
        'y',
        'z',
        'instance',
        'class',
        'score',
        'observed',
    ]
    assert [f.datatype for f in msg.fields] == [7, 7, 7, 4, 2, 7, 2]
    assert msg.point_step == 20 and msg.width == 5 and msg.height == 1
    assert len(msg.data) == 100
    points = points_from_point_cloud(msg)
    expected_xyz = np.concatenate([o.voxel_centers_m()[0] for o in objects])
    np.testing.assert_allclose(
        np.stack([points['x'], points['y'], points['z']], 1), expected_xyz, atol=1e-6
    )
    assert points['instance'].tolist() == [3, 3, 3, 7, 7]
    assert points['class'].tolist() == [5, 5, 5, 1, 1]
    assert points['observed'].tolist() == [1, 0, 0, 1, 1]
    np.testing.assert_allclose(points['score'], [0.876] * 3 + [0.5] * 2, rtol=1e-6)


def test_point_cloud_through_cdr_and_rclpy_serialization():
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import PointCloud2

    types = rosbags_types()
    msg = point_cloud_from_objects(_objects(), 'map', 5, types=types)
    raw = types.typestore.serialize_cdr(msg, 'sensor_msgs/msg/PointCloud2')
    back = deserialize_message(bytes(raw), PointCloud2)
    assert points_from_point_cloud(back)['instance'].tolist() == [3, 3, 3, 7, 7]


def test_empty_objects():
    msg = marker_array_from_objects([], 'map', 0, types=rosbags_types())
    assert len(msg.markers) == 1 and msg.markers[0].action == DELETEALL
    cloud = point_cloud_from_objects([], 'map', 0, types=rclpy_types())
    assert cloud.width == 0 and len(points_from_point_cloud(cloud)) == 0


@pytest.mark.parametrize('family', FAMILIES)
def test_mesh_marker(family):
    mesh = trimesh.Trimesh(
        vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
        faces=[[0, 1, 2], [0, 1, 3], [0, 2, 3]],
        process=False,
    )
    mesh.visual.vertex_colors = np.array(
        [[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 255, 255], [255, 255, 255, 255]], np.uint8
    )
    marker = mesh_marker_from_trimesh(mesh, 'map', 9, types=family())
    assert marker.type == TRIANGLE_LIST
    points = points_from_marker(marker)
    np.testing.assert_allclose(points, mesh.vertices[mesh.faces.reshape(-1)])
    colors = colors_from_marker(marker)
    np.testing.assert_allclose(colors[:3], [[1, 0, 0, 1], [0, 1, 0, 1], [0, 0, 1, 1]])
    thinned = mesh_marker_from_trimesh(mesh, 'map', 9, max_triangles=1, types=family())
    assert len(thinned.points) == 3
    empty = mesh_marker_from_trimesh(trimesh.Trimesh(), 'map', 0, types=family())
    assert len(empty.points) == 0
