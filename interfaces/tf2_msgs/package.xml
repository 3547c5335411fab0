<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <!-- The message part of ROS 2 Jazzy's tf2_msgs (TFMessage, TF2Error; same definitions, so the same
       type hashes), built into the pip venv by launch_scripts/build_tf2_msgs.sh, which PyPI lacks.
       A full ROS install uses its own tf2_msgs and never builds this. -->
  <name>tf2_msgs</name>
  <version>0.36.0</version>
  <description>tf2_msgs messages (TFMessage, TF2Error) for the fpc_ros pip venv</description>
  <maintainer email="fpc_ros@example.com">fpc_ros</maintainer>
  <license>BSD-3-Clause</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
