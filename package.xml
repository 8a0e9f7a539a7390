<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tgn_ros</name>
  <version>0.1.0</version>
  <description>TrafficGraphNet interaction-based trajectory prediction over a hybrid traffic graph, as a ROS 2 node.</description>
  <maintainer email="tgn_ros@example.com">tgn_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- the node (tgn_node): the ROS client library, parameters and every message package it
       reads or writes -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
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
  <!-- the node's Python libraries: arrays, the map raster, the model (TorchScript and ONNX
       Runtime, the default backend); rosdep installs the last two with pip.  The tested
       versions: setup.py's install_requires and requirements.txt -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-pytorch-pip</exec_depend>
  <exec_depend>python3-onnxruntime-pip</exec_depend>
  <!-- the tgn command: bag message definitions, parameter files, progress bars, pictures -->
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- without a rosdep key, from pip: mcap (bags: tgn replay, demo, datasets; in setup.py's
       install_requires) and setup.py's "tools" extra for tgn simulate / import / export
       (eclipse-sumo, libsumo, sumolib, lanelet2, commonroad-io, foxglove-sdk, onnx):
       pip install mcap, or pip install -r requirements.txt -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
