<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>blf_sim</name>
  <version>0.1.0</version>
  <description>Simulator node: integrates every quadcopter (eqs. 6-8) in lockstep with the agent nodes, publishes states, /clock, poses and markers, writes the run record.</description>
  <maintainer email="maintainers@blf-swarm.invalid">blf-swarm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>blf_swarm_msgs</exec_depend>
  <exec_depend>blf_core</exec_depend>
  <exec_depend>blf_ros</exec_depend>
  <!-- started as processes by blf-launch and blf-bench, not imported -->
  <exec_depend>blf_agent</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>domain_coordinator</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the mcap Python library (PyPI "mcap") has no rosdep key: requirements/tools.txt installs it -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
