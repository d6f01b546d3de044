<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>led_ros</name>
  <version>0.1.0</version>
  <description>
    Learning by experience and demonstration for small robot controllers (Pagliuca and Nolfi 2015):
    xNES, backprop on a demonstrator, and their integration (E and D), on fast compiled engines and a
    pymunk simulation, with a ROS 2 node graph.
  </description>
  <maintainer email="maintainers@led-ros.org">led_ros maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosdep's key for it installs with pip, and brings mcap along. -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- pymunk, threadpoolctl and cma (pycma) have no rosdep keys (rosdistro rosdep/python.yaml): pip install
       them (see README). -->

  <test_depend>ament_index_python</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
