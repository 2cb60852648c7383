cmake_minimum_required(VERSION 3.8)
project(dsn_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

# Listed explicitly (no glob) so that adding a message is a visible change here and CMake
# reconfigures on it.
set(msg_files
  "msg/Consensus.msg"
  "msg/Control.msg"
  "msg/Estimate.msg"
  "msg/GroundTruth.msg"
  "msg/Measurement.msg"
  "msg/MissionEnd.msg"
  "msg/Ready.msg"
  "msg/Reconfiguration.msg"
  "msg/Report.msg"
  "msg/Start.msg"
  "msg/StepTiming.msg"
  "msg/TaskSwitch.msg"
  "msg/TriggerStatus.msg"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)

ament_package()
