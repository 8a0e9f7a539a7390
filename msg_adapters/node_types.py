"""The ROS message classes ``tgn_ros.node`` (and replay) need, re-exported so the node never
imports a ROS message package itself (``test_layout``: only ``msg_adapters`` does).

Nothing here touches rclpy's node API; the few helpers are plain message construction.
"""
from __future__ import annotations

from typing import Dict, Iterable, Tuple

from autoware_perception_msgs.msg import PredictedObjects, TrackedObjects, TrafficLightGroupArray
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from .stamps import to_time

__all__ = [
    "Clock", "DiagnosticArray", "DiagnosticStatus", "FloatingPointRange", "Header", "IntegerRange",
    "KeyValue", "Marker", "MarkerArray", "MultiDOFJointTrajectory", "Odometry", "ParameterDescriptor",
    "ParameterType", "DIAG_OK", "DIAG_WARN", "DIAG_ERROR", "clock_msg", "diagnostic_status",
    "OBJECT_MESSAGE_TYPES", "LIGHT_MESSAGE_TYPES", "PredictedObjects", "TrackedObjects", "TrafficLightGroupArray",
]

# DiagnosticStatus.level is a one-byte ``bytes`` in rclpy (byte field)
DIAG_OK = DiagnosticStatus.OK
DIAG_WARN = DiagnosticStatus.WARN
DIAG_ERROR = DiagnosticStatus.ERROR

# ``objects_type`` parameter value -> message class of ``~/input/objects``
OBJECT_MESSAGE_TYPES = {"markers": MarkerArray, "odometry": Odometry, "autoware": TrackedObjects}
# ``lights_type`` parameter value -> message class of ``~/input/traffic_lights``
LIGHT_MESSAGE_TYPES = {"markers": MarkerArray, "autoware": TrafficLightGroupArray}


def clock_msg(t: float) -> Clock:
    """``rosgraph_msgs/Clock`` at float seconds ``t``."""
    return Clock(clock=to_time(t))


def diagnostic_status(name: str, level: bytes, message: str, values: Iterable[Tuple[str, object]],
                      hardware_id: str = "") -> DiagnosticStatus:
    """One ``DiagnosticStatus``; values are stringified (floats with 6 significant digits)."""
    kvs = []
    for k, v in values:
        text = f"{v:.6g}" if isinstance(v, float) else str(v)
        kvs.append(KeyValue(key=str(k), value=text))
    return DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id, values=kvs)


def diagnostic_values(status: DiagnosticStatus) -> Dict[str, str]:
    """key -> value of a status (tests, replay summaries)."""
    return {kv.key: kv.value for kv in status.values}
