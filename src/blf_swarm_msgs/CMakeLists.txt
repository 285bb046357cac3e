cmake_minimum_required(VERSION 3.8)
project(blf_swarm_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/AgentState.msg"
  "msg/ConsensusState.msg"
  "msg/AgentControl.msg"
  "msg/MissionCommand.msg"
  "msg/PlanUpdate.msg"
  "msg/PlanAck.msg"
  "msg/SwarmStatus.msg"
  "msg/TopologyChange.msg"
  "msg/SwarmProgress.msg"
  "msg/CommandOutcome.msg"
  "srv/Command.srv"
  "action/Fly.action"
  DEPENDENCIES std_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
