"""
Pure conversions between ROS messages and numpy / ``revealnet_core`` types.

No Node, clock or logger: frame ids and stamps are passed in. Readers accept rclpy messages and
``rosbags`` deserialized messages alike; builders take a ``types`` family (rclpy by default, or
:func:`msg_adapters.types.rosbags_types` to write bags without ROS).
"""

from msg_adapters.camera_info import (
    camera_from_info,
    camera_info_from_intrinsics,
    CameraModel,
    intrinsics_from_camera_info,
    undistort_image,
    undistortion_maps,
)
from msg_adapters.collision import (
    collision_mesh,
    collision_object_from_object,
    collision_remove,
    meshes_from_collision_object,
)
from msg_adapters.detections import (
    classes_from_label_info,
    detection3d_array_from_objects,
    label_info_from_classes,
    objects_from_detection3d_array,
)
from msg_adapters.image import (
    array_from_image,
    depth_m_from_image,
    image_from_array,
    image_from_depth_m,
    rgb_from_image,
)
from msg_adapters.mesh import mesh_marker_from_trimesh
from msg_adapters.objects import (
    marker_array_from_objects,
    MarkerConfig,
    point_cloud_from_objects,
    point_cloud_from_points,
    POINT_DTYPE,
    points_from_objects,
    points_from_point_cloud,
)
from msg_adapters.pose import (
    matrix_from_odometry,
    matrix_from_pose,
    matrix_from_pose_stamped,
    matrix_from_transform_stamped,
    POSE_READERS,
    pose_stamped_from_matrix,
    transform_stamped_from_matrix,
)
from msg_adapters.types import header_stamp_ns, jazzy_typestore, rclpy_types, rosbags_types

__all__ = [
    'CameraModel',
    'MarkerConfig',
    'POINT_DTYPE',
    'POSE_READERS',
    'array_from_image',
    'camera_from_info',
    'camera_info_from_intrinsics',
    'classes_from_label_info',
    'collision_mesh',
    'collision_object_from_object',
    'collision_remove',
    'depth_m_from_image',
    'detection3d_array_from_objects',
    'header_stamp_ns',
    'image_from_array',
    'image_from_depth_m',
    'intrinsics_from_camera_info',
    'jazzy_typestore',
    'label_info_from_classes',
    'marker_array_from_objects',
    'matrix_from_odometry',
    'matrix_from_pose',
    'matrix_from_pose_stamped',
    'matrix_from_transform_stamped',
    'mesh_marker_from_trimesh',
    'meshes_from_collision_object',
    'objects_from_detection3d_array',
    'point_cloud_from_objects',
    'point_cloud_from_points',
    'points_from_objects',
    'points_from_point_cloud',
    'pose_stamped_from_matrix',
    'rclpy_types',
    'rgb_from_image',
    'rosbags_types',
    'transform_stamped_from_matrix',
    'undistort_image',
    'undistortion_maps',
]
