<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>blf_agent</name>
  <version>0.1.0</version>
  <description>One rclpy node per quadcopter: subscribes to its own state and its graph neighbours' consensus topics, publishes its own consensus state and control (paper Section IV, Table 1).</description>
  <maintainer email="maintainers@blf-swarm.invalid">blf-swarm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>blf_swarm_msgs</exec_depend>
  <exec_depend>blf_core</exec_depend>
  <exec_depend>blf_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
