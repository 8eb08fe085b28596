"""
The interface packages of revealnet_ros/interfaces: released type hashes, built types, CDR bytes.

The expected RIHS01 hashes are those of the released Jazzy packages, taken from public sources
independent of this repository: tf2_msgs/TFMessage, vision_msgs/Detection3DArray and Detection3D
from public ROS 2 clients, and all of them from the C code that rosidl generated for the real
packages in public workspaces (``*__description.c`` / ``*__struct.h``). Checked: rosbags' own
RIHS01 implementation over the shipped .msg texts (no ROS needed) and the type hash of a
publisher of each built type (rclpy); and rclpy and rosbags write the same CDR bytes (up to
alignment padding).
The tests that import rclpy are marked ``ros`` at collection (test/conftest.py); the others need
only the built packages (``make setup``) or nothing.
"""

import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from revealnet_ros import interfaces
from revealnet_ros.interfaces import build as interfaces_build

RELEASED_HASHES = {
    'tf2_msgs/msg/TFMessage': (
        'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'
    ),
    'tf2_msgs/msg/TF2Error': (
        'RIHS01_db2485e7d6a0ec75bf087e058ee45df682acc3a621ca7780503d10aac141809a'
    ),
    'vision_msgs/msg/Detection3DArray': (
        'RIHS01_793f5eab9595ac1c0da07873cc859db42eae51f0ee76056db8562515d830e018'
    ),
    'vision_msgs/msg/Detection3D': (
        'RIHS01_ddd703be132ab0b69d33121f1bb034132bfbb3b0ac5f9fb1516005ba1c8a265b'
    ),
    'vision_msgs/msg/ObjectHypothesisWithPose': (
        'RIHS01_41c12344c0396c48b81df12467c192d99b2a0eb1463c5c37194e4223251c80bc'
    ),
    'vision_msgs/msg/ObjectHypothesis': (
        'RIHS01_51da43cec11c01957a64d1e05a24acd18aae7745ec30b74348ad5f6d634f7f90'
    ),
    'vision_msgs/msg/BoundingBox3D': (
        'RIHS01_bbb73a65c163d7f9bb29009c7bde9f7faa576bd2d23299c4511d19230dab4698'
    ),
    'vision_msgs/msg/LabelInfo': (
        'RIHS01_3d37df4015cdf660cc851c51897f2acd957e1ca6205ba0a99aebffb9406b0783'
    ),
    'vision_msgs/msg/VisionClass': (
        'RIHS01_1e4a11f0fed50b5623cb8ff26ca0e37952a48a9c074d16f804b44e9164c2037a'
    ),
    'object_recognition_msgs/msg/ObjectType': (
        'RIHS01_5eb3ee3976403366d7c50d7dbee8bec96b3bced1e752674a7194a35841632134'
    ),
    'moveit_msgs/msg/CollisionObject': (
        'RIHS01_74b0acd6d56be032bf4f764b2c2633f50588b5fb2bd71e97206c59052747cf7e'
    ),
}
NOT_BUILT = 'the interface packages are built into the venv by `make setup`'


def jazzy_typestore():
    from rosbags.typesys import get_typestore, Stores

    return interfaces.register_bag_types(get_typestore(Stores.ROS2_JAZZY))


def message_class(name: str):
    import importlib

    package, _, type_name = name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), type_name)


def test_every_shipped_message_has_a_released_hash():
    assert sorted(interfaces.message_definitions()) == sorted(RELEASED_HASHES)


def test_rosbags_hashes_of_the_shipped_msg_texts_are_the_released_ones():
    typestore = jazzy_typestore()
    hashes = {name: typestore.hash_rihs01(name) for name in RELEASED_HASHES}
    assert hashes == RELEASED_HASHES


def test_register_bag_types_returns_the_store_and_can_run_twice():
    from rosbags.typesys import get_typestore, Stores

    typestore = get_typestore(Stores.ROS2_JAZZY)
    assert interfaces.register_bag_types(typestore) is typestore
    assert interfaces.register_bag_types(typestore) is typestore
    assert 'vision_msgs/msg/Detection3DArray' in typestore.fielddefs


def test_built_packages_import_in_a_plain_venv_python(tmp_path):
    """No LD_LIBRARY_PATH, PYTHONPATH or AMENT_PREFIX_PATH: the venv's Python finds everything."""
    unset = {
        'LD_LIBRARY_PATH',
        'PYTHONPATH',
        'AMENT_PREFIX_PATH',
        '_ROS_WHEELS_BOOTSTRAP_COMPLETE',
    }
    env = {k: v for k, v in os.environ.items() if k not in unset}
    code = (
        'import importlib, sys\n'
        'for name in sys.argv[1:]:\n'
        '    package, _, type_name = name.split("/")\n'
        '    cls = getattr(importlib.import_module(package + ".msg"), type_name)\n'
        '    type(cls).__import_type_support__()\n'
        '    assert cls._TYPE_SUPPORT is not None, name\n'
        'print("ok")\n'
    )
    result = subprocess.run(
        [sys.executable, '-c', code, *RELEASED_HASHES],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, f'{NOT_BUILT}\n{result.stderr[-2000:]}'
    assert result.stdout.strip() == 'ok'


def test_built_packages_are_in_the_ament_index(monkeypatch):
    from ament_index_python import get_resource
    from ament_index_python.packages import get_package_share_directory

    monkeypatch.setenv('AMENT_PREFIX_PATH', sys.prefix)
    for name in RELEASED_HASHES:
        package, _, type_name = name.split('/')
        assert get_resource('packages', package)[1] == sys.prefix, NOT_BUILT
        interfaces_listed, _ = get_resource('rosidl_interfaces', package)
        assert f'msg/{type_name}.idl' in interfaces_listed.split(), name
        share = Path(get_package_share_directory(package))
        assert (share / 'msg' / f'{type_name}.msg').read_text() == (
            interfaces.INTERFACES_DIR / package / 'msg' / f'{type_name}.msg'
        ).read_text()


def test_build_after_setup_has_nothing_to_do(monkeypatch, tmp_path):
    def no_build(*args, **kwargs):
        raise AssertionError(f'would rebuild {args[0]}: {NOT_BUILT}')

    monkeypatch.setattr(interfaces_build, 'build_package', no_build)
    done = interfaces_build.build(
        prefix=Path(sys.prefix), build_root=tmp_path, echo=lambda *a: None
    )
    assert list(done) == list(interfaces.PACKAGES)
    for package, what in done.items():
        assert what == 'up to date' or what.startswith('provided by the environment'), package


def test_package_digest_follows_the_package_files():
    digests = {p: interfaces_build.package_digest(p) for p in interfaces.PACKAGES}
    assert len(set(digests.values())) == len(digests)
    assert interfaces_build.package_digest('vision_msgs') == digests['vision_msgs']


def test_wheel_cmake_paths_are_patched_once(tmp_path):
    cmake_dir = tmp_path / 'share' / 'geometry_msgs' / 'cmake'
    cmake_dir.mkdir(parents=True)
    exported = cmake_dir / 'export_geometry_msgs__rosidl_generator_pyExport.cmake'
    exported.write_text(
        'INTERFACE_INCLUDE_DIRECTORIES '
        f'"{interfaces_build.WHEEL_PYTHON_INCLUDE};{interfaces_build.WHEEL_NUMPY_INCLUDE}"\n'
    )
    other = cmake_dir / 'other.cmake'
    other.write_text('set(x 1)\n')
    assert interfaces_build.patch_wheel_cmake_paths(tmp_path, sys.executable) == 1
    text = exported.read_text()
    assert '/opt/python' not in text
    assert np.get_include() in text
    assert interfaces_build.patch_wheel_cmake_paths(tmp_path, sys.executable) == 0
    assert exported.read_text() == text
    assert other.read_text() == 'set(x 1)\n'


def test_missing_cmake_is_reported_clearly(monkeypatch):
    monkeypatch.setattr(interfaces_build.shutil, 'which', lambda name: None)
    with pytest.raises(interfaces_build.BuildError, match='cmake not found'):
        interfaces_build.find_tools()


def test_missing_build_requirements_are_reported_clearly(tmp_path):
    with pytest.raises(interfaces_build.BuildError, match='requirements/ros_build.txt'):
        interfaces_build.check_build_requirements(tmp_path)


def test_built_types_publish_with_the_released_hashes(ros_env):
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node(f'revealnet_interfaces_{os.getpid()}', context=context)
        hashes = {}
        for i, name in enumerate(RELEASED_HASHES):
            topic = f'/revealnet_interfaces_test_{i}'
            node.create_publisher(message_class(name), topic, 1)
            (info,) = node.get_publishers_info_by_topic(topic)
            assert info.topic_type == name
            hashes[name] = str(info.topic_type_hash)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert hashes == RELEASED_HASHES


def _to_rosbags(msg, typestore):
    """The rosbags message with the values of the rclpy message ``msg``."""
    from rosbags.interfaces import Nodetype

    cls = type(msg)
    name = f'{cls.__module__.split(".")[0]}/msg/{cls.__name__}'
    _, fields = typestore.fielddefs[name]

    def convert(value, node):
        nodetype, details = node
        if nodetype == Nodetype.NAME:
            return _to_rosbags(value, typestore)
        if nodetype in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (subtype, subdetails), _ = details
            if subtype == Nodetype.BASE and subdetails[0] != 'string':
                return np.asarray(value)
            return [convert(item, (subtype, subdetails)) for item in value]
        if isinstance(value, bytes):  # rclpy's byte is a 1-byte bytes, rosbags' an int
            return value[0]
        return value

    values = {field: convert(getattr(msg, field), node) for field, node in fields}
    return typestore.types[name](**values)


def _detection3d_array():
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Point, Pose, PoseWithCovariance, Quaternion, Vector3
    from std_msgs.msg import Header
    from vision_msgs.msg import (
        BoundingBox3D,
        Detection3D,
        Detection3DArray,
        ObjectHypothesis,
        ObjectHypothesisWithPose,
    )

    header = Header(stamp=Time(sec=1712345678, nanosec=123456789), frame_id='camera_color')
    detections = []
    for i in range(2):
        pose = Pose(
            position=Point(x=0.1 * i, y=-0.2, z=1.5 + i),
            orientation=Quaternion(x=0.0, y=0.0, z=0.3826834, w=0.9238795),
        )
        results = [
            ObjectHypothesisWithPose(
                hypothesis=ObjectHypothesis(class_id=label, score=score),
                pose=PoseWithCovariance(pose=pose, covariance=np.arange(36.0) * (i + 1)),
            )
            for label, score in (('chair', 0.875), ('table', 0.125))
        ]
        bbox = BoundingBox3D(center=pose, size=Vector3(x=0.5, y=0.4, z=0.9 + i))
        detections.append(Detection3D(header=header, results=results, bbox=bbox, id=f'inst{i}'))
    return Detection3DArray(header=header, detections=detections)


def _collision_object():
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import Point, Pose, Quaternion
    from moveit_msgs.msg import CollisionObject
    from object_recognition_msgs.msg import ObjectType
    from shape_msgs.msg import Mesh, MeshTriangle, Plane, SolidPrimitive
    from std_msgs.msg import Header

    pose = Pose(position=Point(x=1.0, y=2.0, z=0.25), orientation=Quaternion(w=1.0))
    offset = Pose(position=Point(x=0.0, y=0.0, z=0.1), orientation=Quaternion(z=1.0))
    return CollisionObject(
        header=Header(stamp=Time(sec=5, nanosec=6), frame_id='map'),
        pose=pose,
        id='chair_3',
        type=ObjectType(key='chair', db='{"type": "revealnet"}'),
        primitives=[SolidPrimitive(type=SolidPrimitive.BOX, dimensions=[0.5, 0.4, 0.9])],
        primitive_poses=[offset],
        meshes=[
            Mesh(
                triangles=[MeshTriangle(vertex_indices=[0, 1, 2])],
                vertices=[Point(x=0.0), Point(x=1.0), Point(y=1.0)],
            )
        ],
        mesh_poses=[pose],
        planes=[Plane(coef=[0.0, 0.0, 1.0, -0.5])],
        plane_poses=[offset],
        subframe_names=['seat'],
        subframe_poses=[offset],
        operation=CollisionObject.APPEND,
    )


@pytest.mark.parametrize('make', [_detection3d_array, _collision_object], ids=lambda f: f.__name__)
def test_rclpy_and_rosbags_cdr_bytes_are_identical(make):
    """
    The same CDR bytes both ways, up to alignment padding.

    Fast CDR (rclpy) leaves the padding bytes before an aligned field as they were in its buffer
    (not zeroed; they differ run to run), rosbags writes zeros there. So the bytes must have the
    same length, differ only where rosbags has a zero, and decode to the same message each way.
    """
    from rclpy.serialization import deserialize_message, serialize_message

    typestore = jazzy_typestore()
    msg = make()
    name = f'{type(msg).__module__.split(".")[0]}/msg/{type(msg).__name__}'
    ros_bytes = serialize_message(msg)
    bag_bytes = bytes(typestore.serialize_cdr(_to_rosbags(msg, typestore), name))
    assert len(ros_bytes) == len(bag_bytes)
    differ = [i for i, (a, b) in enumerate(zip(ros_bytes, bag_bytes, strict=True)) if a != b]
    assert all(bag_bytes[i] == 0 for i in differ), differ
    assert deserialize_message(bag_bytes, type(msg)) == msg
    # Decoding skips only padding (and string terminators): a differing value byte would show.
    from_ros = typestore.deserialize_cdr(ros_bytes, name)
    assert bytes(typestore.serialize_cdr(from_ros, name)) == bag_bytes
