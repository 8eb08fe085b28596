"""
Launch the revealnet node with the shipped parameters and shared-memory Fast DDS profile.

For ROS 2 installs that have ``launch`` and ``launch_ros`` (the PyPI wheels do not). The default
remappings fit a RealSense driver publishing depth aligned to colour; camera poses come from
/tf (``world_frame`` <- the depth image's frame), or from a pose topic:

    ros2 launch revealnet revealnet.launch.py camera:=/camera/camera
    ros2 launch revealnet revealnet.launch.py pose_source:=topic pose:=/camera_pose
    ros2 launch revealnet revealnet.launch.py collision_object_topic:=''   # no MoveIt objects

With MoveIt 2 running, the completed objects appear in its planning scene: the node publishes
``moveit_msgs/CollisionObject`` on ``/collision_object`` (the planning scene monitor's topic), in
``world_frame``, which must be a frame of the robot's tf tree (e.g. ``map`` or ``odom``).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description():
    share = get_package_share_directory('revealnet')
    camera = LaunchConfiguration('camera')
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                'params_file',
                default_value=os.path.join(share, 'config', 'revealnet.yaml'),
                description='Node parameters (every parameter is listed in the shipped file).',
            ),
            DeclareLaunchArgument(
                'camera',
                default_value='/camera/camera',
                description='Namespace of the RGB-D driver topics.',
            ),
            DeclareLaunchArgument(
                'pose_source',
                default_value='tf',
                description='tf (/tf + /tf_static) or topic (the pose argument).',
            ),
            DeclareLaunchArgument(
                'pose',
                default_value='/camera_pose',
                description='With pose_source topic: T_world_cam of the depth optical frame.',
            ),
            DeclareLaunchArgument(
                'collision_object_topic',
                default_value='/collision_object',
                description="MoveIt CollisionObjects of the completed objects ('' = off).",
            ),
            SetEnvironmentVariable(
                'FASTRTPS_DEFAULT_PROFILES_FILE', os.path.join(share, 'config', 'fastdds_shm.xml')
            ),
            Node(
                package='revealnet',
                executable='revealnet_node',
                name='revealnet',
                output='screen',
                parameters=[
                    LaunchConfiguration('params_file'),
                    {
                        'pose_source': LaunchConfiguration('pose_source'),
                        'collision_object_topic': LaunchConfiguration('collision_object_topic'),
                    },
                ],
                remappings=[
                    ('color/image', [camera, '/color/image_raw']),
                    ('color/camera_info', [camera, '/color/camera_info']),
                    ('depth/image', [camera, '/aligned_depth_to_color/image_raw']),
                    ('depth/camera_info', [camera, '/aligned_depth_to_color/camera_info']),
                    ('pose', LaunchConfiguration('pose')),
                ],
            ),
        ]
    )
