# control_msgs, only the four interfaces motion_control uses, for machines without a ROS
# distribution (scripts/build_interfaces.sh builds it into the venv). COLCON_IGNORE keeps a
# colcon workspace on the system's control_msgs.
cmake_minimum_required(VERSION 3.16)
project(control_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/JointTolerance.msg"
  "msg/JointComponentTolerance.msg"
  "msg/JointTrajectoryControllerState.msg"
  "action/FollowJointTrajectory.action"
  DEPENDENCIES builtin_interfaces std_msgs trajectory_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
