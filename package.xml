<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vessel_formation</name>
  <version>0.1.0</version>
  <description>
    Formation control of ocean surface vessels with finite-time disturbance estimation
    (Xiao, Yang and Huo, IEEE TIE 2017) as a ROS 2 node graph: 3-DOF vessel simulators,
    terminal sliding mode observers and comparators, PID formation control over a
    communication graph, rosbag2 MCAP recording and offline re-estimation.
  </description>
  <maintainer email="maintainers@vessel-formation.dev">vessel_formation maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS packages the nodes import (rclpy, message and parameter interfaces, the ament index) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- Python packages, by rosdep key (the pinned versions are in requirements.txt) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>

  <!-- tests only: pytest, isolated ROS domains, the mcap ROS 2 decoder as an independent reader -->
  <test_depend>python3-pytest</test_depend>
  <test_depend>domain_coordinator</test_depend>
  <test_depend>python3-mcap-ros2-support-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
