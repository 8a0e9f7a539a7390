<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tgn_ros</name>
  <version>0.1.0</version>
  <description>TrafficGraphNet interaction-based trajectory prediction over a hybrid traffic graph, as a ROS 2 node.</description>
  <maintainer email="tgn_ros@example.com">tgn_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>unique_identifier_msgs</exec_depend>
  <!-- vendored in interfaces/ (built by make venv, or by colcon with the interfaces folder as a base path) -->
  <exec_depend>autoware_perception_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
