# tf2_msgs/msg/TFMessage, built into a venv of the ROS 2 Jazzy wheels by scripts/build_tf2_msgs.sh.
cmake_minimum_required(VERSION 3.14)  # FindPython3's NumPy component
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(rosidl_default_generators REQUIRED)
# The wheels were built in a manylinux image and their Python targets name that image's CPython and
# NumPy headers (/opt/python/cp311-cp311/...); point the ones this package links to at this venv's.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
foreach(pkg builtin_interfaces std_msgs geometry_msgs)
  set_property(TARGET ${pkg}::${pkg}__rosidl_generator_py PROPERTY
    INTERFACE_INCLUDE_DIRECTORIES ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME} "msg/TFMessage.msg" DEPENDENCIES geometry_msgs)
ament_export_dependencies(rosidl_default_runtime)
ament_package()
