<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.0</version>
  <description>
    tf2_msgs/msg/TFMessage alone, with the upstream definition, for a venv of the ROS 2 Jazzy wheels
    (which have no tf2_msgs): scripts/build_tf2_msgs.sh builds it there. A ROS workspace uses its own
    tf2_msgs (COLCON_IGNORE keeps colcon and rosdep off this folder).
  </description>
  <maintainer email="maintainers@led-ros.org">led_ros maintainers</maintainer>
  <license>MIT</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
