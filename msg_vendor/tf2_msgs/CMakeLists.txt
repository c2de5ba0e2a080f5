# tf2_msgs/TFMessage only, from ros2/geometry2 (tf2_msgs 0.39.1, BSD-3-Clause: LICENSE). Built by tools/build_msgs.py
# when tf2_msgs is not importable (the ROS 2 wheels on PyPI do not include it); a full ROS install brings its own.
cmake_minimum_required(VERSION 3.8)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
