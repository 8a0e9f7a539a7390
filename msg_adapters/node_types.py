"""The ROS message classes ``tgn_ros.ros`` (and replay) need, re-exported so the node never
imports a ROS message package itself (``test_layout``: only ``msg_adapters`` does).

Nothing here touches rclpy's node API.
"""
from __future__ import annotations

from autoware_perception_msgs.msg import PredictedObjects, TrackedObjects, TrafficLightGroupArray
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

__all__ = [
    "Clock", "DiagnosticArray", "DiagnosticStatus", "FloatingPointRange", "Header", "IntegerRange",
    "KeyValue", "Marker", "MarkerArray", "MultiDOFJointTrajectory", "Odometry", "ParameterDescriptor",
    "ParameterType", "SetParametersResult", "OBJECT_MESSAGE_TYPES", "LIGHT_MESSAGE_TYPES", "PredictedObjects",
    "TrackedObjects", "TrafficLightGroupArray",
]

# ``objects_type`` parameter value -> message class of ``~/input/objects``
OBJECT_MESSAGE_TYPES = {"markers": MarkerArray, "odometry": Odometry, "autoware": TrackedObjects}
# ``lights_type`` parameter value -> message class of ``~/input/traffic_lights``
LIGHT_MESSAGE_TYPES = {"markers": MarkerArray, "autoware": TrafficLightGroupArray}
