"""Cameras, rigid transforms, voxel grids and axis-aligned 3D boxes (torch, batched)."""

from revealnet_core.geometry.boxes import box_iou, box_volume, nms_3d
from revealnet_core.geometry.camera import check_intrinsics, project, unproject_depth
from revealnet_core.geometry.grid import Grid, voxel_centers, voxel_to_world, world_to_voxel
from revealnet_core.geometry.transforms import (
    check_rigid,
    invert_rigid,
    is_rigid,
    matrix_from_quaternion,
    pose_matrix,
    transform_points,
)

__all__ = [
    'Grid',
    'box_iou',
    'box_volume',
    'check_intrinsics',
    'check_rigid',
    'invert_rigid',
    'is_rigid',
    'matrix_from_quaternion',
    'nms_3d',
    'pose_matrix',
    'project',
    'transform_points',
    'unproject_depth',
    'voxel_centers',
    'voxel_to_world',
    'world_to_voxel',
]
