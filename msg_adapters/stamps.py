"""ROS time <-> float seconds / integer nanoseconds, and quaternion <-> yaw.

The core works in float seconds (``tgn_ros.types``); ROS messages carry
``builtin_interfaces/Time`` (``int32 sec`` + ``uint32 nanosec``, nanosec always in [0, 1e9)).

* Negative times are normalised the ROS way: -0.25 s is ``sec=-1, nanosec=750000000``.
* Rounding to the nearest nanosecond never produces ``nanosec == 1e9`` (it carries into sec).
* Float seconds of epoch stamps (~1.7e9) hold ~0.24 us resolution; the split keeps everything a
  float64 can hold (``sec`` from floor, the fraction is exact).

Everything here raises ``ValueError`` on non-finite or out-of-range input: these helpers are for
encoders/tests; the decoders check their inputs and count drops instead of calling them blindly.
"""
from __future__ import annotations

import math
from typing import Tuple

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Quaternion

NS_PER_S = 1_000_000_000
_INT32_MIN, _INT32_MAX = -(2 ** 31), 2 ** 31 - 1


def split_seconds(t: float) -> Tuple[int, int]:
    """Float seconds -> ``(sec, nanosec)`` with ``0 <= nanosec < 1e9`` (nearest nanosecond)."""
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"time must be finite, got {t!r}")
    sec = math.floor(t)
    nanosec = int(round((t - sec) * NS_PER_S))
    if nanosec >= NS_PER_S:  # rounding carried into the next second
        sec += 1
        nanosec -= NS_PER_S
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise ValueError(f"time {t!r} s does not fit builtin_interfaces int32 sec")
    return int(sec), nanosec


def join_seconds(sec: int, nanosec: int) -> float:
    """``(sec, nanosec)`` -> float seconds."""
    return float(sec) + float(nanosec) * 1e-9


def to_time(t: float) -> Time:
    """Float seconds -> ``builtin_interfaces/Time``."""
    sec, nanosec = split_seconds(t)
    return Time(sec=sec, nanosec=nanosec)


def from_time(msg) -> float:
    """``builtin_interfaces/Time`` (or ``Duration``) -> float seconds."""
    return join_seconds(msg.sec, msg.nanosec)


def to_duration(t: float) -> Duration:
    """Float seconds -> ``builtin_interfaces/Duration`` (same normalisation as ``to_time``)."""
    sec, nanosec = split_seconds(t)
    return Duration(sec=sec, nanosec=nanosec)


def is_zero_time(msg) -> bool:
    """True for the unset stamp ``0 s 0 ns`` (publishers that never filled the header)."""
    return msg.sec == 0 and msg.nanosec == 0


def seconds_to_ns(t: float) -> int:
    """Float seconds -> integer nanoseconds (bag log times)."""
    sec, nanosec = split_seconds(t)
    return sec * NS_PER_S + nanosec


def ns_to_seconds(ns: int) -> float:
    """Integer nanoseconds -> float seconds."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return join_seconds(sec, nanosec)


def time_to_ns(msg) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds (exact)."""
    return int(msg.sec) * NS_PER_S + int(msg.nanosec)


def ns_to_time(ns: int) -> Time:
    """Integer nanoseconds -> ``builtin_interfaces/Time`` (exact)."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise ValueError(f"{ns} ns does not fit builtin_interfaces int32 sec")
    return Time(sec=sec, nanosec=nanosec)


# ---------------------------------------------------------------- quaternion <-> yaw (planar)

def yaw_to_quaternion(yaw: float) -> Quaternion:
    """Rotation about +z by ``yaw`` rad (map x-axis CCW) as ``geometry_msgs/Quaternion``."""
    yaw = float(yaw)
    if not math.isfinite(yaw):
        raise ValueError(f"yaw must be finite, got {yaw!r}")
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


def quaternion_norm(q) -> float:
    return math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)


def quaternion_to_yaw(q) -> float:
    """Yaw (rad, in (-pi, pi]) of the heading vector of ``q`` (body x-axis) in the xy-plane.

    The quaternion is normalised first, so a non-unit but valid one gives the right yaw; the
    caller must reject non-finite or zero-norm quaternions (``ValueError`` here).
    """
    n = quaternion_norm(q)
    if not math.isfinite(n):
        raise ValueError("quaternion is not finite")
    if n < 1e-9:
        raise ValueError("quaternion has zero norm")
    x, y, z, w = q.x / n, q.y / n, q.z / n, q.w / n
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
