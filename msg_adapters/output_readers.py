"""Reading the node's outputs the way the probes need them (``tgn bench-latency``, ``tgn bench-input-limit``).

* ``predicted_object_positions(data, limit)``: track UUID (32 hex digits) and map position of the
  first ``limit`` objects of a CDR-serialized Autoware ``PredictedObjects`` (the node's
  ``~/output/objects``; their ``initial_pose_with_covariance`` is the pose of the newest input
  observation of that track the node had when the cycle built its graph).
* ``diagnostic_values(msg, name)``: (header stamp ns, level, message, key -> value) of the
  status ``name`` in a ``DiagnosticArray`` message, None when it has no such status.
* ``trajectory_ids_finite(data)``: the actor ids of a CDR-serialized ``MultiDOFJointTrajectory``
  (the node's ``~/output/trajectories``) and whether every translation and velocity is finite.
* ``diagnostic_numbers_finite(data)``: whether every value of a CDR-serialized
  ``DiagnosticArray`` that reads as a number is finite (``~/output/interactions`` and
  ``~/output/traffic_lights`` carry the probabilities as text).

The header stamp of every output comes from ``msg_adapters.cdr_reader.header_stamp_ns``. The byte
readers raise ``ValueError`` on bytes that are not well-formed (little-endian plain CDR
only, as rclpy writes on x86 / ARM).
"""
from __future__ import annotations

import math
import struct
from typing import Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message
from trajectory_msgs.msg import MultiDOFJointTrajectory

from .cdr_reader import F32, TIME, CdrReader

_XY = struct.Struct("<2d")
# PredictedObject, after the classifications: initial pose (7 doubles) + covariance (36), then the
# twist and the acceleration (6 doubles + 36 covariance each)
_POSE_COV_BYTES = (7 + 36) * 8
_TWIST_COV_BYTES = (6 + 36) * 8


def predicted_object_positions(data: bytes, limit: int) -> List[Tuple[str, float, float]]:
    """(UUID hex, x, y) of the first ``limit`` objects of a serialized ``PredictedObjects``."""
    r = CdrReader(bytes(data))
    r.unpack(TIME, 4)                # header stamp
    r.take(r.count(1))               # header frame_id (length includes the NUL)
    out: List[Tuple[str, float, float]] = []
    n = r.count(16)
    for _ in range(min(n, int(limit))):
        uuid_b = r.data[r.take(16):r.pos]
        r.unpack(F32, 4)             # existence_probability
        for _ in range(r.count(8)):  # classification: uint8 label, float32 probability
            r.take(1)
            r.unpack(F32, 4)
        pose = r.take(_POSE_COV_BYTES, 8)
        x, y = _XY.unpack_from(r.data, pose)
        out.append((uuid_b.hex(), float(x), float(y)))
        r.take(2 * _TWIST_COV_BYTES, 8)   # twist, acceleration (with covariances)
        for _ in range(r.count(4)):       # predicted_paths
            k = r.count(56)
            if k:
                r.take(56 * k, 8)         # path: Pose[]
            r.unpack(TIME, 4)             # time_step
            r.unpack(F32, 4)              # confidence
        r.take(1)                         # shape.type
        k = r.count(12)
        if k:
            r.take(12 * k, 4)             # footprint: Point32[]
        r.take(24, 8)                     # dimensions
    return out


def diagnostic_values(msg, name: str) -> Optional[Tuple[int, int, str, Dict[str, str]]]:
    """(header stamp ns, level, message, key -> value) of the first status called ``name`` in a
    ``DiagnosticArray``."""
    for st in msg.status:
        if st.name == name:
            level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
            stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            return stamp, int(level), str(st.message), {kv.key: kv.value for kv in st.values}
    return None


def trajectory_ids_finite(data: bytes) -> Tuple[List[str], bool]:
    """(joint names, every translation and velocity finite) of a serialized ``MultiDOFJointTrajectory``."""
    msg = deserialize_message(bytes(data), MultiDOFJointTrajectory)
    finite = all(math.isfinite(v) for pt in msg.points for tf in pt.transforms
                 for v in (tf.translation.x, tf.translation.y, tf.translation.z))
    finite = finite and all(math.isfinite(v) for pt in msg.points for tw in pt.velocities
                            for v in (tw.linear.x, tw.linear.y, tw.linear.z))
    return list(msg.joint_names), finite


def diagnostic_numbers_finite(data: bytes) -> bool:
    """Every value of every status of a serialized ``DiagnosticArray`` that reads as a number
    (``float()``, which reads "nan" and "inf" too) is finite."""
    msg = deserialize_message(bytes(data), DiagnosticArray)
    for st in msg.status:
        for kv in st.values:
            try:
                v = float(kv.value)
            except ValueError:
                continue
            if not math.isfinite(v):
                return False
    return True
