<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>object_recognition_msgs</name>
  <version>2.0.0</version>
  <description>
    object_recognition_msgs subset (ObjectType, as released for Jazzy), built from source by RevealNet.
  </description>
  <maintainer email="revealnet@example.org">RevealNet ROS maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <url type="repository">https://github.com/wg-perception/object_recognition_msgs</url>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>


  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
