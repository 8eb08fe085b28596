# moveit_msgs for environments whose ROS distribution lacks it: built by
# revealnet_ros/interfaces/build.py (make setup). The .msg files are the released Jazzy ones, so
# the type hashes (RIHS01) are those of the real package.
cmake_minimum_required(VERSION 3.8)
project(moveit_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(shape_msgs REQUIRED)
find_package(object_recognition_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/CollisionObject.msg"
  DEPENDENCIES std_msgs geometry_msgs shape_msgs object_recognition_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
