"""The only package that knows ROS message classes: decoders, encoders and MCAP bags.

Everything past this package is ROS-free (``tgn_ros.types``, ``tgn_ros.predictions``).  Decoders
never raise on bad content: they return a ``DecodeResult`` with the decoded items, a
``drops`` Counter (reason -> count) and ``warnings``.  Serialization needs no ``rclpy`` context.

Inputs
    ``decode_marker_objects(MarkerArray, fixed_frame, default_stamp=None)``
    ``decode_odometry(Odometry, fixed_frame, object_class="vehicle", ...)``
    ``decode_marker_lights(MarkerArray, known_light_ids, default_stamp=None)``
    ``encode_marker_objects`` / ``encode_odometry`` / ``encode_marker_lights`` (recorders, tests)
Outputs (from ``Predictions``)
    ``encode_trajectories`` (MultiDOFJointTrajectory) and ``decode_trajectories``,
    ``encode_interactions`` / ``encode_light_states`` / ``encode_diagnostics`` (DiagnosticArray),
    ``encode_markers`` (RViz MarkerArray)
Fast paths and readers
    ``msg_adapters.cdr``: the node's outputs as CDR bytes (built with ``msg_adapters.cdr_writer``);
    ``msg_adapters.input_cdr``: the objects input as CDR bytes (the latency probe);
    ``msg_adapters.output_readers``: header stamps, ``PredictedObjects`` positions and
    ``/diagnostics`` values read back (the probe)
Autoware (``autoware_perception_msgs``, vendored in ``interfaces/``)
    ``msg_adapters.autoware``: ``TrackedObjects`` / ``TrafficLightGroupArray`` in (and encoders);
    ``msg_adapters.autoware_outputs``: ``PredictedObjects`` out
Bags
    ``BagWriter`` / ``BagReader`` / ``BagReadError`` (rosbag2-compatible MCAP, CDR); their schema
    texts, type hashes and QoS metadata: ``msg_adapters.bag_schemas``.  Imported on first use of
    these names (``_LAZY``), so the node, which reads no bags, does not load ``mcap``.
Stamps
    ``msg_adapters.stamps``: float seconds <-> Time / nanoseconds, quaternion <-> yaw
Start-up
    ``msg_adapters.ros_libraries``: this environment's ROS libraries on ``LD_LIBRARY_PATH``
    whatever the parent process set (run first, before any ROS import)
"""
from .ros_libraries import ensure_library_path

ensure_library_path()  # before the first ROS import: this environment's ROS libraries (ros_libraries)

import importlib  # noqa: E402

from .lights import decode_marker_lights, encode_marker_lights
from .objects import (DecodeResult, decode_marker_objects, decode_odometry, encode_marker_objects,
                      encode_odometry)
from .outputs import (LEVEL_ERROR, LEVEL_OK, LEVEL_STALE, LEVEL_WARN, decode_trajectories,
                      decode_trajectory_headings, encode_diagnostics, encode_interactions,
                      encode_light_states, encode_markers, encode_trajectories, level_bytes)
from .stamps import from_time, quaternion_to_yaw, to_time, yaw_to_quaternion

# name -> submodule: the bag names load their module (and mcap) when first used
_LAZY = {"BagNotFoundError": "bag", "BagReadError": "bag", "BagReader": "bag", "BagWriter": "bag",
         "message_class": "bag_schemas", "type_string": "bag_schemas"}


def __getattr__(name: str):
    """The bag names of ``_LAZY``, imported from their submodule on first use (PEP 562)."""
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "BagNotFoundError", "BagReadError", "BagReader", "BagWriter", "message_class", "type_string",
    "decode_marker_lights", "encode_marker_lights",
    "DecodeResult", "decode_marker_objects", "decode_odometry", "encode_marker_objects", "encode_odometry",
    "LEVEL_ERROR", "LEVEL_OK", "LEVEL_STALE", "LEVEL_WARN", "decode_trajectories",
    "decode_trajectory_headings", "encode_diagnostics", "encode_interactions", "encode_light_states",
    "encode_markers", "encode_trajectories", "level_bytes",
    "from_time", "quaternion_to_yaw", "to_time", "yaw_to_quaternion",
]
