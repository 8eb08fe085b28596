"""
Completed objects -> ``vision_msgs`` (4.x, Jazzy) ``Detection3DArray`` and ``LabelInfo``.

One ``Detection3D`` per object, in the world frame ``frame_id`` (metres): its ``id`` is the
persistent object id (``str(obj.id)``, the same across messages for the same object), its
``bbox`` the object's axis-aligned box (centre pose with identity orientation, ``size`` = the
extents), and one hypothesis whose ``class_id`` is the class *name* (vision_msgs 4.x class ids
are strings) with the object's score and the box centre as pose (covariance zeros: unknown).
``LabelInfo`` maps the class indices of :data:`revealnet_core.classes.CLASS_NAMES` to their
names, for consumers that key on integers.

The readers duck-type on field names, so they take rclpy and rosbags messages alike.
"""

import numpy as np

from msg_adapters.types import make_header, rclpy_types
from revealnet_core.classes import CLASS_NAMES


def _pose(types, position, quaternion_xyzw=(0.0, 0.0, 0.0, 1.0)):
    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in quaternion_xyzw)
    return types.new(
        'geometry_msgs/msg/Pose',
        position=types.new('geometry_msgs/msg/Point', x=x, y=y, z=z),
        orientation=types.new('geometry_msgs/msg/Quaternion', x=qx, y=qy, z=qz, w=qw),
    )


def detection3d_from_object(obj, header, types=None):
    """
    One ``vision_msgs/Detection3D`` of a ``CompletedObject`` (box in the header's frame).

    ``bbox.center`` is the box centre with identity orientation (boxes are axis-aligned in the
    world frame) and ``bbox.size`` the extents ``box_max_m - box_min_m`` (metres, clipped at 0);
    ``results`` holds one hypothesis: ``class_id`` = class name, ``score``, and the box centre as
    ``pose.pose`` with a zero covariance.
    """
    types = rclpy_types() if types is None else types
    lo = np.asarray(obj.box_min_m, np.float64).reshape(3)
    hi = np.asarray(obj.box_max_m, np.float64).reshape(3)
    center = (lo + hi) / 2
    sx, sy, sz = (float(v) for v in np.maximum(hi - lo, 0.0))
    hypothesis = types.new(
        'vision_msgs/msg/ObjectHypothesisWithPose',
        hypothesis=types.new(
            'vision_msgs/msg/ObjectHypothesis',
            class_id=str(obj.class_name),
            score=float(obj.score),
        ),
        pose=types.new(
            'geometry_msgs/msg/PoseWithCovariance',
            pose=_pose(types, center),
            covariance=np.zeros(36, np.float64),
        ),
    )
    bbox = types.new(
        'vision_msgs/msg/BoundingBox3D',
        center=_pose(types, center),
        size=types.new('geometry_msgs/msg/Vector3', x=sx, y=sy, z=sz),
    )
    return types.new(
        'vision_msgs/msg/Detection3D',
        header=header,
        results=[hypothesis],
        bbox=bbox,
        id=str(int(obj.id)),
    )


def detection3d_array_from_objects(objects, frame_id: str, stamp_ns: int, types=None):
    """
    A ``vision_msgs/Detection3DArray`` of ``objects`` (``CompletedObject`` list, world frame).

    The array and every detection carry the same header (``frame_id``, ``stamp_ns`` nanoseconds);
    detections are in the order of ``objects`` (see :func:`detection3d_from_object`).
    """
    types = rclpy_types() if types is None else types
    header = make_header(types, frame_id, stamp_ns)
    return types.new(
        'vision_msgs/msg/Detection3DArray',
        header=header,
        detections=[detection3d_from_object(obj, header, types) for obj in objects],
    )


def label_info_from_classes(frame_id: str, stamp_ns: int, threshold: float = 0.0, types=None):
    """
    A ``vision_msgs/LabelInfo``: ``class_map`` = (index, name) of every class of
    :data:`~revealnet_core.classes.CLASS_NAMES` in order, ``threshold`` = the score threshold of
    the published detections (in [0, 1]).
    """
    threshold = float(threshold)
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f'threshold must be in [0, 1], got {threshold}')
    types = rclpy_types() if types is None else types
    class_map = [
        types.new('vision_msgs/msg/VisionClass', class_id=index, class_name=name)
        for index, name in enumerate(CLASS_NAMES)
    ]
    return types.new(
        'vision_msgs/msg/LabelInfo',
        header=make_header(types, frame_id, stamp_ns),
        class_map=class_map,
        threshold=threshold,
    )


def classes_from_label_info(msg) -> dict[int, str]:
    """``{class_id: class_name}`` of a ``LabelInfo``."""
    return {int(c.class_id): str(c.class_name) for c in msg.class_map}


def _rotation_matrix(q) -> np.ndarray:
    """``(3, 3)`` rotation of a ``geometry_msgs/Quaternion`` (normalised; zero -> identity)."""
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    n = x * x + y * y + z * z + w * w
    if n == 0.0:
        return np.eye(3)
    s = 2.0 / n
    return np.array(
        [
            [1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
            [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
            [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)],
        ]
    )


def objects_from_detection3d_array(msg) -> list[dict]:
    """
    Plain descriptions of a ``Detection3DArray``'s detections, in order.

    Each is ``{'id', 'class_name', 'score', 'box_min_m', 'box_max_m'}``: ``id`` the detection id
    as an int when it is a decimal number (ours are), else the string; class name and score of
    the best-scoring hypothesis (``''`` and 0.0 without one); the box as ``(3,)`` float64 corners
    in the message frame (metres), the axis-aligned hull of the oriented ``bbox`` (exact for
    identity orientation, which is what :func:`detection3d_array_from_objects` writes).
    """
    out = []
    for det in msg.detections:
        center = det.bbox.center
        c = np.array([center.position.x, center.position.y, center.position.z], np.float64)
        half = np.array([det.bbox.size.x, det.bbox.size.y, det.bbox.size.z], np.float64) / 2
        half = np.abs(_rotation_matrix(center.orientation)) @ half
        best = max(det.results, key=lambda r: float(r.hypothesis.score), default=None)
        text = str(det.id)
        out.append(
            {
                'id': int(text) if text.isdecimal() else text,
                'class_name': '' if best is None else str(best.hypothesis.class_id),
                'score': 0.0 if best is None else float(best.hypothesis.score),
                'box_min_m': c - half,
                'box_max_m': c + half,
            }
        )
    return out
