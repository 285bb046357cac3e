<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>blf_sim</name>
  <version>0.1.0</version>
  <description>Simulator node: integrates every quadcopter (eqs. 6-8) in lockstep with the agent nodes, publishes states, /clock, poses and markers, writes the run record.</description>
  <maintainer email="maintainers@blf-swarm.invalid">blf-swarm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>domain_coordinator</exec_depend>
  <exec_depend>blf_swarm_msgs</exec_depend>
  <exec_depend>blf_core</exec_depend>
  <exec_depend>blf_ros</exec_depend>
  <!-- not imported: blf-launch starts `python -m blf_agent.agent_node` processes -->
  <exec_depend>blf_agent</exec_depend>
  <!-- launch/*.launch.py (installed to share/blf_sim/launch) run under `ros2 launch` -->
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- swarm.launch.py starts rviz2 (with config/swarm.rviz) only with rviz:=true -->
  <exec_depend>rviz2</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- mcap (the MCAP writer of blf_sim.bag_node, PyPI "mcap") has no rosdep key
       (ros/rosdistro rosdep/python.yaml has only mcap-ros2-support, another pip
       package); a real install gets it with pip: requirements/tools.txt on a system
       ROS 2 (scripts/bootstrap.sh installs it), requirements/lock.txt otherwise -->

  <test_depend>python3-pytest</test_depend>
  <!-- test/ros/test_mcap_complete.py reads run.mcap with rosbags (a pip rosdep key) -->
  <test_depend>python3-rosbags-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
