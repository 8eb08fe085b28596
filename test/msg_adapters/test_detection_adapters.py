"""Completed objects -> vision_msgs Detection3DArray / LabelInfo, and back."""

import numpy as np
import pytest

from msg_adapters.detections import (
    classes_from_label_info,
    detection3d_array_from_objects,
    label_info_from_classes,
    objects_from_detection3d_array,
)
from msg_adapters.types import header_stamp_ns, jazzy_typestore, rosbags_types
from revealnet_core.classes import CLASS_NAMES
from revealnet_core.objects import CompletedObject

STAMP_NS = 1_700_000_000_123_456_789


def _objects():
    occ = np.ones((2, 3, 1), bool)
    return [
        CompletedObject(
            id=12,
            class_id=5,
            score=0.875,
            box_min_m=np.array([1.0, 2.0, 0.0]),
            box_max_m=np.array([1.5, 2.25, 0.9]),
            origin_m=np.array([1.0, 2.0, 0.0]),
            voxel_size_m=0.05,
            occupancy=occ,
            observed=occ,
        ),
        CompletedObject(
            id=3,
            class_id=1,
            score=0.5,
            box_min_m=np.array([-2.0, -1.0, 0.1]),
            box_max_m=np.array([-1.0, 0.5, 0.8]),
            origin_m=np.array([-2.0, -1.0, 0.1]),
            voxel_size_m=0.05,
            occupancy=occ,
            observed=occ,
        ),
    ]


def _check_detections(msg, objects, frame_id='map'):
    assert msg.header.frame_id == frame_id and header_stamp_ns(msg) == STAMP_NS
    assert len(msg.detections) == len(objects)
    for det, obj in zip(msg.detections, objects):
        assert det.header.frame_id == frame_id and header_stamp_ns(det) == STAMP_NS
        assert det.id == str(obj.id)
        center = (obj.box_min_m + obj.box_max_m) / 2
        pose = det.bbox.center
        np.testing.assert_allclose([pose.position.x, pose.position.y, pose.position.z], center)
        q = pose.orientation
        assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0)
        size = det.bbox.size
        np.testing.assert_allclose([size.x, size.y, size.z], obj.box_max_m - obj.box_min_m)
        assert len(det.results) == 1
        result = det.results[0]
        assert result.hypothesis.class_id == obj.class_name
        assert result.hypothesis.score == pytest.approx(obj.score)
        p = result.pose.pose
        np.testing.assert_allclose([p.position.x, p.position.y, p.position.z], center)
        assert p.orientation.w == 1.0
        np.testing.assert_array_equal(np.asarray(result.pose.covariance), np.zeros(36))


def _check_read_back(msg, objects):
    read = objects_from_detection3d_array(msg)
    assert [d['id'] for d in read] == [obj.id for obj in objects]
    assert [d['class_name'] for d in read] == [obj.class_name for obj in objects]
    for d, obj in zip(read, objects):
        assert d['score'] == pytest.approx(obj.score)
        np.testing.assert_allclose(d['box_min_m'], obj.box_min_m, atol=1e-12)
        np.testing.assert_allclose(d['box_max_m'], obj.box_max_m, atol=1e-12)


def test_detection3d_array_fields_and_reader():
    objects = _objects()
    msg = detection3d_array_from_objects(objects, 'map', STAMP_NS, types=rosbags_types())
    _check_detections(msg, objects)
    _check_read_back(msg, objects)


def test_detection3d_array_rosbags_cdr_round_trip():
    objects = _objects()
    typestore = jazzy_typestore()
    msgtype = 'vision_msgs/msg/Detection3DArray'
    msg = detection3d_array_from_objects(objects, 'odom', STAMP_NS, types=rosbags_types())
    back = typestore.deserialize_cdr(typestore.serialize_cdr(msg, msgtype), msgtype)
    _check_detections(back, objects, 'odom')
    _check_read_back(back, objects)


def test_empty_detection3d_array():
    msg = detection3d_array_from_objects([], 'map', STAMP_NS, types=rosbags_types())
    assert list(msg.detections) == [] and objects_from_detection3d_array(msg) == []


def test_reader_takes_the_hull_of_a_rotated_box_and_the_best_hypothesis():
    types = rosbags_types()
    s = np.sqrt(0.5)
    pose = types.new(
        'geometry_msgs/msg/Pose',
        position=types.new('geometry_msgs/msg/Point', x=1.0, y=2.0, z=3.0),
        orientation=types.new('geometry_msgs/msg/Quaternion', x=0.0, y=0.0, z=s, w=s),
    )

    def hypothesis(name, score):
        return types.new(
            'vision_msgs/msg/ObjectHypothesisWithPose',
            hypothesis=types.new('vision_msgs/msg/ObjectHypothesis', class_id=name, score=score),
        )

    det = types.new(
        'vision_msgs/msg/Detection3D',
        results=[hypothesis('table', 0.25), hypothesis('chair', 0.75)],
        bbox=types.new(
            'vision_msgs/msg/BoundingBox3D',
            center=pose,
            size=types.new('geometry_msgs/msg/Vector3', x=2.0, y=4.0, z=6.0),
        ),
        id='track-a',
    )
    bare = types.new('vision_msgs/msg/Detection3D', id='')
    msg = types.new('vision_msgs/msg/Detection3DArray', detections=[det, bare])
    first, second = objects_from_detection3d_array(msg)
    assert first['id'] == 'track-a' and first['class_name'] == 'chair'
    assert first['score'] == 0.75
    np.testing.assert_allclose(first['box_min_m'], [-1.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(first['box_max_m'], [3.0, 3.0, 6.0], atol=1e-12)
    assert second['class_name'] == '' and second['score'] == 0.0


def test_label_info():
    types = rosbags_types()
    msg = label_info_from_classes('map', STAMP_NS, threshold=0.4, types=types)
    assert msg.header.frame_id == 'map' and header_stamp_ns(msg) == STAMP_NS
    assert classes_from_label_info(msg) == dict(enumerate(CLASS_NAMES))
    assert msg.threshold == pytest.approx(0.4)
    assert label_info_from_classes('map', 0, types=types).threshold == 0.0
    typestore = jazzy_typestore()
    msgtype = 'vision_msgs/msg/LabelInfo'
    back = typestore.deserialize_cdr(typestore.serialize_cdr(msg, msgtype), msgtype)
    assert classes_from_label_info(back) == dict(enumerate(CLASS_NAMES))
    assert back.threshold == pytest.approx(0.4)
    with pytest.raises(ValueError, match='threshold'):
        label_info_from_classes('map', 0, threshold=1.5, types=types)


def test_rclpy_and_cdr_families_give_the_same_messages():
    from rclpy.serialization import deserialize_message, serialize_message
    from vision_msgs.msg import Detection3DArray, LabelInfo

    from msg_adapters.cdr import cdr_types, serialize
    from msg_adapters.types import rclpy_types

    objects = _objects()
    typestore = rosbags_types().typestore
    cases = [
        (Detection3DArray, detection3d_array_from_objects, (objects, 'map', STAMP_NS)),
        (LabelInfo, label_info_from_classes, ('map', STAMP_NS, 0.3)),
    ]
    for cls, build, args in cases:
        msgtype = f'vision_msgs/msg/{cls.__name__}'
        ours = build(*args, types=rclpy_types())
        assert isinstance(ours, cls)
        data = serialize_message(ours)
        expected = deserialize_message(data, cls)  # float32 fields through float32
        from_bags = typestore.serialize_cdr(build(*args, types=rosbags_types()), msgtype)
        assert deserialize_message(bytes(from_bags), cls) == expected
        from_cdr = serialize(build(*args, types=cdr_types()))
        assert len(from_cdr) == len(data)
        assert deserialize_message(from_cdr, cls) == expected
    msg = deserialize_message(
        serialize_message(detection3d_array_from_objects(objects, 'map', STAMP_NS)),
        Detection3DArray,
    )
    _check_detections(msg, objects)
    _check_read_back(msg, objects)
