<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>blf_ros</name>
  <version>0.1.0</version>
  <description>ROS glue shared by the blf-swarm nodes: topic names, QoS and parameters (interface), the lockstep messages as CDR bytes (wire, cdr), the LeanExecutor (executor), node process life (runtime).</description>
  <maintainer email="maintainers@blf-swarm.invalid">blf-swarm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- blf_ros.swarm reads the goal states of the /swarm/fly action -->
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <!-- blf_ros.share finds the installed configs through the ament index -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>blf_swarm_msgs</exec_depend>
  <exec_depend>blf_core</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
