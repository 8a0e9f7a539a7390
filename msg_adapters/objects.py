"""Tracked objects: ``visualization_msgs/MarkerArray`` and ``nav_msgs/Odometry`` <-> core types.

Input conventions (decoders; documented for whoever feeds the node):

MarkerArray (one marker per tracked object, as trackers publish for RViz):

* ``marker.id``  -> track id (``str(id)``).  Ids must be unique across classes: RViz keys
  markers by (ns, id), the node keys tracks by id only.  A second marker with the same id in one
  array is dropped as ``duplicate_id``.
* ``marker.ns``  -> object class (``"vehicle"``, ...); an empty ns gives class ``"unknown"``.
* ``marker.pose`` in ``header.frame_id`` which must equal the fixed frame (a leading ``/`` is
  ignored); the yaw comes from the quaternion (normalised; roll/pitch ignored).
* ``scale.x`` / ``scale.y`` -> length / width; non-positive or non-finite scale falls back to the
  ``ObjectObservation`` defaults (with a warning, not a drop).
* stamp = ``marker.header.stamp`` (a MarkerArray has no header); the zero stamp falls back to the
  ``default_stamp`` argument (e.g. the node clock at receipt), else the marker is dropped
  (``zero_stamp``).
* velocity: a Marker has no velocity field and there is no common convention for carrying one,
  so ``vx``/``vy`` are None (the history buffer differentiates positions).  Use Odometry inputs
  when the tracker estimates velocity.
* ``action`` ADD/MODIFY -> ``ObjectObservation``; DELETE -> ``TrackEnd(id)``; DELETEALL with an
  empty ns -> ``TrackEnd(None)`` (every track); DELETEALL with an ns -> ``TrackEnd(None,
  object_class=ns)``: only the tracks of that class end, as RViz deletes only that namespace
  (ns ``unknown`` also ends the tracks of empty-ns markers, whose class is ``unknown``).
  DELETE/DELETEALL may carry an empty frame_id.
* only body shapes are objects (CUBE, SPHERE, CYLINDER, MESH_RESOURCE); text labels, arrows,
  lines in the same array are dropped as ``unsupported_type`` so they are never mistaken for
  vehicles.

Odometry (one message per tracked object):

* ``child_frame_id`` -> track id (or the ``track_id`` argument: the ego vehicle's odometry, whose
  child frame is its body frame), ``header.frame_id`` must be the fixed frame, class ``vehicle``
  (argument).
* ``twist`` is expressed in the child (body) frame (nav_msgs/Odometry documentation, REP 105);
  the decoder rotates it into the fixed frame with the pose yaw.  Pass
  ``twist_in_child_frame=False`` for sources that publish a fixed-frame twist.
* ``twist.covariance[0] == -1`` marks "no velocity estimate" (the sensor_msgs convention for
  unknown covariance; ``encode_odometry`` writes it when ``vx``/``vy`` are None) -> vx/vy None.

Drop reasons (``DecodeResult.drops`` keys): ``wrong_frame``, ``unknown_action``,
``unsupported_type``, ``non_finite``, ``bad_quaternion``, ``zero_stamp``, ``duplicate_id``,
``no_child_frame``.
"""
from __future__ import annotations

import collections
import math
import struct
from dataclasses import dataclass, field
from typing import Iterable, List, Optional, Sequence, Union

from geometry_msgs.msg import Point, Pose, Vector3
from nav_msgs.msg import Odometry
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from tgn_ros.types import LightObservation, ObjectObservation, TrackEnd

from .cdr_reader import header_stamp_ns
from .stamps import (from_time, is_zero_time, quaternion_norm, quaternion_to_yaw, time_to_ns, to_time,
                     yaw_to_quaternion)

Item = Union[ObjectObservation, TrackEnd, LightObservation]

OBJECT_MARKER_TYPES = frozenset({Marker.CUBE, Marker.SPHERE, Marker.CYLINDER, Marker.MESH_RESOURCE})
UNKNOWN_VELOCITY_COVARIANCE = -1.0
_DEFAULT_LENGTH = ObjectObservation.__dataclass_fields__["length"].default
_DEFAULT_WIDTH = ObjectObservation.__dataclass_fields__["width"].default


@dataclass
class DecodeResult:
    """What a decoder made of one message.

    * ``items``: decoded core objects in message order (order matters: a DELETEALL before ADDs
      in the same array ends the old tracks first).
    * ``drops``: reason -> number of dropped entries.
    * ``warnings``: one human-readable line per drop or repair (the node throttles them).
    * ``stamp_ns``: the newest header stamp of the entries decoded, in exact integer nanoseconds
      (None when none carried one: a zero stamp replaced by ``default_stamp`` does not count).
    """

    items: List[Item] = field(default_factory=list)
    drops: collections.Counter = field(default_factory=collections.Counter)
    warnings: List[str] = field(default_factory=list)
    stamp_ns: Optional[int] = None

    def note_stamp(self, header_stamp) -> None:
        """Keep ``header_stamp`` (``builtin_interfaces/Time`` or anything with ``sec`` /
        ``nanosec``) in ``stamp_ns`` if it is set and newer."""
        if not is_zero_time(header_stamp):
            ns = time_to_ns(header_stamp)
            if self.stamp_ns is None or ns > self.stamp_ns:
                self.stamp_ns = ns

    def drop(self, reason: str, detail: str) -> None:
        self.drops[reason] += 1
        self.warnings.append(f"dropped ({reason}): {detail}")

    def warn(self, detail: str) -> None:
        self.warnings.append(detail)

    @property
    def observations(self) -> List[ObjectObservation]:
        return [i for i in self.items if isinstance(i, ObjectObservation)]

    @property
    def ends(self) -> List[TrackEnd]:
        return [i for i in self.items if isinstance(i, TrackEnd)]

    @property
    def lights(self) -> List[LightObservation]:
        return [i for i in self.items if isinstance(i, LightObservation)]

    @property
    def dropped(self) -> int:
        return sum(self.drops.values())


def same_frame(frame_id: str, fixed_frame: str) -> bool:
    """Frame ids compare without a leading ``/`` (ROS 1 style ids still appear in the wild)."""
    return frame_id.lstrip("/") == fixed_frame.lstrip("/")


def all_finite(*vals: float) -> bool:
    """True when every value is finite (no NaN / inf)."""
    return all(math.isfinite(v) for v in vals)


def stamp_or_default(header_stamp, default_stamp: Optional[float]) -> Optional[float]:
    """A header stamp in seconds; ``default_stamp`` (None when not given) for a zero stamp."""
    if is_zero_time(header_stamp):
        return None if default_stamp is None else float(default_stamp)
    return from_time(header_stamp)


def pose_yaw(pose, res: DecodeResult, what: str) -> Optional[float]:
    """Yaw of a pose, or None after counting ``non_finite`` / ``bad_quaternion``."""
    p, q = pose.position, pose.orientation
    if not all_finite(p.x, p.y, p.z, q.x, q.y, q.z, q.w):
        res.drop("non_finite", f"{what}: position or orientation is NaN/inf")
        return None
    if quaternion_norm(q) < 1e-6:
        res.drop("bad_quaternion", f"{what}: orientation quaternion has zero norm")
        return None
    return quaternion_to_yaw(q)


def marker_array_length(data: bytes) -> int:
    """Number of markers in a CDR-serialized ``MarkerArray`` without deserializing it.

    The wire format starts with the 4-byte encapsulation header (byte 1: 0 = big, 1 = little
    endian; ``msg_adapters.cdr``), then the ``uint32`` length of the ``markers`` sequence.
    Raises ``ValueError`` for data too short or not plain CDR.
    """
    if len(data) < 8 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError(f"not a CDR-serialized MarkerArray ({len(data)} bytes)")
    return int(struct.unpack_from("<I" if data[1] == 1 else ">I", data, 4)[0])


def cdr_objects_stamp_ns(data: bytes, autoware: bool = False) -> Optional[int]:
    """Header stamp (ns) of a CDR-serialized objects message without deserializing it: a
    ``MarkerArray``'s first marker (None for an empty array; its header follows the ``uint32``
    marker count), or with ``autoware`` the header of a ``TrackedObjects``. Raises
    ``ValueError`` for data too short or not little-endian plain CDR."""
    if autoware:
        return header_stamp_ns(data)
    if marker_array_length(data) == 0:
        return None
    return header_stamp_ns(data[:4] + data[8:16])  # the encapsulation header, then the first marker's stamp


def object_count(msg) -> int:
    """Entries in an input message: markers of a MarkerArray, objects of a message with an
    ``objects`` sequence, else 1 (one message per object, e.g. Odometry)."""
    for attr in ("markers", "objects"):
        seq = getattr(msg, attr, None)
        if seq is not None:
            return len(seq)
    return 1


# ------------------------------------------------------------------------------ decoders

def decode_marker_objects(msg: MarkerArray, fixed_frame: str,
                          default_stamp: Optional[float] = None) -> DecodeResult:
    """MarkerArray of tracked objects -> ``ObjectObservation`` / ``TrackEnd`` (see module doc)."""
    res = DecodeResult()
    seen_ids = {}  # track id -> class of the track that a marker of this array added
    for k, m in enumerate(msg.markers):
        what = f"marker[{k}] id {m.id} ns {m.ns!r}"
        frame = m.header.frame_id
        if m.action in (Marker.DELETE, Marker.DELETEALL):
            if frame and not same_frame(frame, fixed_frame):
                res.drop("wrong_frame", f"{what}: frame {frame!r} is not the fixed frame {fixed_frame!r}")
                continue
            stamp = stamp_or_default(m.header.stamp, default_stamp)
            if stamp is None:
                res.drop("zero_stamp", f"{what}: header stamp is zero and no default stamp was given")
                continue
            res.note_stamp(m.header.stamp)
            # a later marker in this array may reuse an id that this DELETE / DELETEALL ended
            if m.action == Marker.DELETE:
                res.items.append(TrackEnd(str(m.id), stamp))
                seen_ids.pop(str(m.id), None)
            else:
                res.items.append(TrackEnd(None, stamp, object_class=m.ns or None))
                for tid in [t for t, cls in seen_ids.items() if not m.ns or cls == m.ns]:
                    del seen_ids[tid]
            continue
        if m.action != Marker.ADD:  # ADD == MODIFY == 0
            res.drop("unknown_action", f"{what}: action {m.action} is not ADD/MODIFY, DELETE or DELETEALL")
            continue
        if m.type not in OBJECT_MARKER_TYPES:
            res.drop("unsupported_type", f"{what}: marker type {m.type} is not an object shape "
                     "(CUBE, SPHERE, CYLINDER, MESH_RESOURCE)")
            continue
        if not same_frame(frame, fixed_frame):
            res.drop("wrong_frame", f"{what}: frame {frame!r} is not the fixed frame {fixed_frame!r}")
            continue
        yaw = pose_yaw(m.pose, res, what)
        if yaw is None:
            continue
        stamp = stamp_or_default(m.header.stamp, default_stamp)
        if stamp is None:
            res.drop("zero_stamp", f"{what}: header stamp is zero and no default stamp was given")
            continue
        track_id = str(m.id)
        if track_id in seen_ids:
            res.drop("duplicate_id", f"{what}: a marker with this id already appeared in this array")
            continue
        seen_ids[track_id] = m.ns or "unknown"
        length, width = float(m.scale.x), float(m.scale.y)
        if not (all_finite(length, width) and length > 0.0 and width > 0.0):
            res.warn(f"{what}: scale {length}x{width} is not a positive size; using the default "
                     f"{_DEFAULT_LENGTH}x{_DEFAULT_WIDTH} m")
            length, width = _DEFAULT_LENGTH, _DEFAULT_WIDTH
        res.note_stamp(m.header.stamp)
        res.items.append(ObjectObservation(
            track_id=track_id, object_class=m.ns or "unknown", stamp=stamp,
            x=float(m.pose.position.x), y=float(m.pose.position.y), yaw=yaw,
            length=length, width=width, vx=None, vy=None, frame_id=fixed_frame))
    return res


def decode_odometry(msg: Odometry, fixed_frame: str, object_class: str = "vehicle",
                    default_stamp: Optional[float] = None, twist_in_child_frame: bool = True,
                    length: float = _DEFAULT_LENGTH, width: float = _DEFAULT_WIDTH,
                    track_id: Optional[str] = None) -> DecodeResult:
    """One Odometry -> one ``ObjectObservation`` (velocity rotated into the fixed frame).

    ``track_id``: the observation's track id instead of ``child_frame_id`` (the ego vehicle's
    odometry, whose child frame is its body frame, e.g. Autoware's ``base_link``)."""
    res = DecodeResult()
    track_id = msg.child_frame_id if track_id is None else str(track_id)
    what = f"odometry child_frame_id {track_id!r}"
    if not same_frame(msg.header.frame_id, fixed_frame):
        res.drop("wrong_frame", f"{what}: frame {msg.header.frame_id!r} is not the fixed frame {fixed_frame!r}")
        return res
    if not track_id:
        res.drop("no_child_frame", "odometry without child_frame_id (the track id)")
        return res
    yaw = pose_yaw(msg.pose.pose, res, what)
    if yaw is None:
        return res
    stamp = stamp_or_default(msg.header.stamp, default_stamp)
    if stamp is None:
        res.drop("zero_stamp", f"{what}: header stamp is zero and no default stamp was given")
        return res
    vx = vy = None
    lin = msg.twist.twist.linear
    if msg.twist.covariance[0] == UNKNOWN_VELOCITY_COVARIANCE:
        pass  # the producer says it has no velocity estimate
    elif not all_finite(lin.x, lin.y):
        res.warn(f"{what}: twist is NaN/inf; velocity left unknown")
    elif twist_in_child_frame:
        c, s = math.cos(yaw), math.sin(yaw)
        vx, vy = c * lin.x - s * lin.y, s * lin.x + c * lin.y
    else:
        vx, vy = float(lin.x), float(lin.y)
    res.note_stamp(msg.header.stamp)
    res.items.append(ObjectObservation(
        track_id=track_id, object_class=object_class, stamp=stamp,
        x=float(msg.pose.pose.position.x), y=float(msg.pose.pose.position.y), yaw=yaw,
        length=float(length), width=float(width), vx=vx, vy=vy, frame_id=fixed_frame))
    return res


# ------------------------------------------------------------------------------ encoders

# marker colour per object class (RGB) and the box height (m) of the object encoders
CLASS_COLOURS = {
    "vehicle": (0.2, 0.4, 1.0),
    "pedestrian": (1.0, 0.6, 0.0),
    "bicycle": (0.0, 0.8, 0.8),
}
OBJECT_HEIGHT = 1.5


def _header(stamp: float, frame_id: str) -> Header:
    return Header(stamp=to_time(stamp), frame_id=frame_id)


def encode_marker_objects(observations: Sequence[ObjectObservation], stamp: float, frame_id: str,
                          ended: Iterable[str] = ()) -> MarkerArray:
    """Observations -> MarkerArray of CUBE markers (ns = class, id = ``int(track_id)``).

    All markers carry ``stamp`` (one message = one tracker snapshot; ``obs.stamp`` is not used)
    and ``frame_id``.  Velocity is not encoded (a Marker has no field for it; use
    ``encode_odometry``).  Each id in ``ended`` adds a DELETE marker (ns empty, since the class of
    an ended track is not known here).  Raises ``ValueError`` for a track id that is not an int
    (map such ids to ints before calling; SUMO ids are mapped by the recorder).
    """
    out = MarkerArray()
    header = _header(stamp, frame_id)
    for obs in observations:
        try:
            mid = int(obs.track_id)
        except ValueError:
            raise ValueError(f"track id {obs.track_id!r} is not an integer; Marker.id is int32") from None
        r, g, b = CLASS_COLOURS.get(obs.object_class, (0.7, 0.7, 0.7))
        out.markers.append(Marker(
            header=header, ns=obs.object_class, id=mid, type=Marker.CUBE, action=Marker.ADD,
            pose=Pose(position=Point(x=float(obs.x), y=float(obs.y), z=0.5 * OBJECT_HEIGHT),
                      orientation=yaw_to_quaternion(obs.yaw)),
            scale=Vector3(x=float(obs.length), y=float(obs.width), z=OBJECT_HEIGHT),
            color=ColorRGBA(r=r, g=g, b=b, a=0.8)))
    for tid in ended:
        try:
            mid = int(tid)
        except ValueError:
            raise ValueError(f"ended track id {tid!r} is not an integer; Marker.id is int32") from None
        out.markers.append(Marker(header=header, id=mid, action=Marker.DELETE))
    return out


def encode_odometry(obs: ObjectObservation, frame_id: Optional[str] = None) -> Odometry:
    """Observation -> Odometry (child frame = track id, twist rotated into the body frame).

    Unknown velocity (``vx``/``vy`` None) is written as a zero twist with
    ``twist.covariance[0] = -1`` (decoded back to None).
    """
    msg = Odometry()
    msg.header = _header(obs.stamp, frame_id or obs.frame_id)
    msg.child_frame_id = str(obs.track_id)
    msg.pose.pose = Pose(position=Point(x=float(obs.x), y=float(obs.y), z=0.0),
                         orientation=yaw_to_quaternion(obs.yaw))
    if obs.vx is None or obs.vy is None:
        cov = [0.0] * 36
        cov[0] = UNKNOWN_VELOCITY_COVARIANCE
        msg.twist.covariance = cov
    else:
        c, s = math.cos(obs.yaw), math.sin(obs.yaw)
        msg.twist.twist.linear = Vector3(x=c * obs.vx + s * obs.vy, y=-s * obs.vx + c * obs.vy, z=0.0)
    return msg
