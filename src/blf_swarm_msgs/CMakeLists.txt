cmake_minimum_required(VERSION 3.8)
project(blf_swarm_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/AgentState.msg"
  "msg/ConsensusState.msg"
  "msg/AgentControl.msg"
  "msg/MissionCommand.msg"
  "msg/PlanUpdate.msg"
  "msg/PlanAck.msg"
  "msg/SwarmStatus.msg"
  "msg/TopologyChange.msg"
  "srv/Command.srv"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
