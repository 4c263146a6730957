cmake_minimum_required(VERSION 3.8)
project(hubbeam_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  # Frozen (see contract/INTERFACES.md): text and field order stay as they are.
  "msg/StrainGauges.msg"
  "msg/PsdSpot.msg"
  "msg/MotorCommand.msg"
  # Project interfaces.
  "msg/PlantTruth.msg"
  "msg/PointingStatus.msg"
  "msg/StageCommand.msg"
  "msg/StageRequest.msg"
  "msg/DaqSample.msg"
  "srv/Point.srv"
  DEPENDENCIES builtin_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)

ament_package()
