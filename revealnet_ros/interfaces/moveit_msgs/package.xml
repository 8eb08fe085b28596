<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>moveit_msgs</name>
  <version>2.6.0</version>
  <description>
    moveit_msgs subset (CollisionObject, as released for Jazzy), built from source by RevealNet.
  </description>
  <maintainer email="revealnet@example.org">RevealNet ROS maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <url type="repository">https://github.com/moveit/moveit_msgs</url>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>shape_msgs</depend>
  <depend>object_recognition_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
