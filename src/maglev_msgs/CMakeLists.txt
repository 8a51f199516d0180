cmake_minimum_required(VERSION 3.8)
project(maglev_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/RawSample.msg"
  "msg/ActuatorCommand.msg"
  "msg/StateEstimate.msg"
  "msg/GroundTruth.msg"
  "msg/ControllerStatus.msg"
  "msg/MoveProgress.msg"
  "srv/Move.srv"
  "srv/SetMode.srv"
  "srv/InjectDisturbance.srv"
  "srv/Calibrate.srv"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
