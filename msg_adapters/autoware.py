"""Autoware perception messages (``autoware_perception_msgs`` 1.12.0) <-> core types.

Inputs (decoders; conventions for whoever feeds the node):

``TrackedObjects`` (``decode_tracked_objects``), one message = the tracker's whole object list:

* ``object_id.uuid`` (16 bytes) -> track id = its 32-character lower-case hex string.  A second
  object with the same UUID in one message is dropped (``duplicate_id``).
* ``classification``: the entry with the highest ``probability`` gives the class name
  (``CLASS_NAMES``: CAR -> ``car``, TRUCK -> ``truck``, BUS, TRAILER, MOTORCYCLE, BICYCLE,
  PEDESTRIAN, ...; an empty list gives ``unknown``).  The graph takes car, truck, bus, trailer and
  motorcycle as vehicles (``GraphSpec.vehicle_classes``).
* ``header.frame_id`` must be the fixed frame (leading ``/`` ignored), else every object is dropped
  (``wrong_frame``); stamp = ``header.stamp`` (zero -> ``default_stamp``, else ``zero_stamp``).
* ``kinematics.pose_with_covariance.pose`` -> x, y and the yaw of the quaternion (normalised;
  ``non_finite`` / ``bad_quaternion`` drop the object).
* ``kinematics.twist_with_covariance.twist.linear`` is in the object's own frame (x forward, as
  Autoware's trackers publish it): rotated into the map frame with the yaw.  A twist covariance
  ``[0] == -1`` means "no velocity estimate" (the project's convention, as for Odometry;
  ``encode_tracked_objects`` writes it for unknown velocities) -> ``vx``/``vy`` None; a
  non-finite twist also gives None (with a warning).
* ``shape``: BOUNDING_BOX -> length = ``dimensions.x``, width = ``dimensions.y``; CYLINDER ->
  both = ``dimensions.x`` (the diameter); POLYGON -> the extent of the ``footprint`` along the
  object's x / y axes (``dimensions`` when the footprint has fewer than 3 finite points).  A
  non-positive or non-finite size falls back to the ``ObjectObservation`` defaults (a warning).
* ``existence_probability`` is not an input of the model; it and the whole message of each
  object are kept in ``TrackedDecodeResult.tracked`` so ``PredictedObjects`` can carry them.
* ``autoware_cdr.decode_tracked_objects_cdr`` applies the same rules to the serialized message (the node's
  raw subscription) without building rclpy message objects; its ``tracked`` holds
  ``CarriedObject`` (the carried fields as CDR pieces).  Malformed bytes: ``bad_cdr``.

``TrafficLightGroupArray`` (``decode_traffic_light_groups``):

* ``traffic_light_group_id`` = the map's traffic-light element id (a Lanelet2 regulatory element
  id; groups the map does not have are dropped as ``unknown_light_id``, duplicates as
  ``duplicate_id``).
* state of a group from its ``elements``: elements that are SOLID_OFF, or whose ``confidence``
  is below ``min_confidence``, or whose colour is UNKNOWN / WHITE (no meaning for vehicles) are
  ignored; of the rest the most confident CIRCLE (or UNKNOWN-shape) element decides, else the most
  confident arrow; RED -> RED, AMBER -> YELLOW, GREEN -> GREEN; no usable element -> UNKNOWN.
* every light of the map is reported in every message (lights the message lacks come back
  UNKNOWN), like ``decode_marker_lights``; stamp = ``msg.stamp`` (zero -> ``default_stamp``).

Output: ``msg_adapters.autoware_outputs`` (``PredictedObjects``).
"""
from __future__ import annotations

import functools
import math
import uuid
from dataclasses import dataclass, field
from typing import Dict, Mapping, Optional, Sequence, Set, Tuple, Union

import numpy as np
from autoware_perception_msgs.msg import (ObjectClassification, Shape, TrackedObject, TrackedObjectKinematics,
                                          TrackedObjects, TrafficLightElement, TrafficLightGroup,
                                          TrafficLightGroupArray)
from geometry_msgs.msg import Point, Point32, Pose, Vector3
from std_msgs.msg import Header

from tgn_ros.types import LightObservation, LightState, ObjectObservation

from .objects import (OBJECT_HEIGHT, UNKNOWN_VELOCITY_COVARIANCE, DecodeResult, all_finite, pose_yaw, same_frame,
                      stamp_or_default)
from .stamps import from_time, is_zero_time, to_time, yaw_to_quaternion

__all__ = [
    "CLASS_LABELS", "CLASS_NAMES", "CarriedObject", "TrackedDecodeResult", "TrackedItem", "decode_tracked_objects",
    "decode_traffic_light_groups", "decode_views", "encode_tracked_objects",
    "encode_traffic_light_groups", "group_state", "pose_from_yaw", "track_uuid", "tracked_object", "uuid_hex",
    "TrackedObjects", "TrafficLightGroupArray",
]

# ObjectClassification.label -> class name used in the core (lower case)
CLASS_NAMES = {
    ObjectClassification.UNKNOWN: "unknown", ObjectClassification.CAR: "car",
    ObjectClassification.TRUCK: "truck", ObjectClassification.BUS: "bus",
    ObjectClassification.TRAILER: "trailer", ObjectClassification.MOTORCYCLE: "motorcycle",
    ObjectClassification.BICYCLE: "bicycle", ObjectClassification.PEDESTRIAN: "pedestrian",
    ObjectClassification.ANIMAL: "animal", ObjectClassification.HAZARD: "hazard",
    ObjectClassification.OVER_DRIVABLE: "over_drivable", ObjectClassification.UNDER_DRIVABLE: "under_drivable",
}
# class name of the core -> ObjectClassification.label (the encoders)
CLASS_LABELS = {name: label for label, name in CLASS_NAMES.items()}
CLASS_LABELS.update({"vehicle": ObjectClassification.CAR, "passenger": ObjectClassification.CAR})

_DEFAULT_LENGTH = ObjectObservation.__dataclass_fields__["length"].default
_DEFAULT_WIDTH = ObjectObservation.__dataclass_fields__["width"].default
# track ids that are not already 32 hex digits get a name-based UUID (RFC 4122 version 5) in this namespace
_TRACK_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "tgn_ros/track_id")

_LIGHT_FROM_COLOUR = {TrafficLightElement.RED: LightState.RED, TrafficLightElement.AMBER: LightState.YELLOW,
                      TrafficLightElement.GREEN: LightState.GREEN}
_COLOUR_FROM_LIGHT = {LightState.RED: TrafficLightElement.RED, LightState.YELLOW: TrafficLightElement.AMBER,
                      LightState.GREEN: TrafficLightElement.GREEN, LightState.UNKNOWN: TrafficLightElement.UNKNOWN}
_MAIN_SHAPES = (TrafficLightElement.CIRCLE, TrafficLightElement.UNKNOWN)

TrackedItem = Union[TrackedObject, "CarriedObject", ObjectObservation]


# ------------------------------------------------------------------------------ ids

def uuid_hex(msg_uuid) -> str:
    """``unique_identifier_msgs/UUID`` -> 32 lower-case hex digits (the core's track id)."""
    return bytes(np.asarray(msg_uuid.uuid, dtype=np.uint8)).hex()


@functools.lru_cache(maxsize=4096)
def track_uuid(track_id: str) -> bytes:
    """Track id -> 16 UUID bytes: the id itself when it is 32 hex digits (a decoded Autoware id),
    else the version-5 UUID of the id (stable: the same id always gets the same UUID; the last
    4,096 ids are cached, as the outputs ask for every live track's UUID each cycle)."""
    tid = str(track_id)
    if len(tid) == 32:
        try:
            return bytes.fromhex(tid)
        except ValueError:
            pass
    return uuid.uuid5(_TRACK_NAMESPACE, tid).bytes


# ------------------------------------------------------------------------------ decoders

@dataclass
class TrackedDecodeResult(DecodeResult):
    """``DecodeResult`` plus ``tracked``: track id -> the ``TrackedObject`` message of each
    decoded observation (for ``PredictedObjects``)."""

    tracked: Dict[str, TrackedObject] = field(default_factory=dict)


def _best_class(classification) -> str:
    best, best_p = None, -math.inf
    for c in classification:
        p = float(c.probability)
        if math.isfinite(p) and p > best_p:
            best, best_p = c, p
    if best is None:
        return "unknown"
    return CLASS_NAMES.get(int(best.label), "unknown")


def _shape_size(shape, res: DecodeResult, what: str) -> Tuple[float, float]:
    d = shape.dimensions
    if shape.type == Shape.CYLINDER:
        length = width = float(d.x)
    elif shape.type == Shape.POLYGON:
        pts = [(p.x, p.y) for p in shape.footprint.points if all_finite(p.x, p.y)]
        if len(pts) >= 3:
            xs, ys = [p[0] for p in pts], [p[1] for p in pts]
            length, width = float(max(xs) - min(xs)), float(max(ys) - min(ys))
        else:
            length, width = float(d.x), float(d.y)
    else:
        length, width = float(d.x), float(d.y)
    if not (all_finite(length, width) and length > 0.0 and width > 0.0):
        res.warn(f"{what}: shape size {length}x{width} is not a positive size; using the default "
                 f"{_DEFAULT_LENGTH}x{_DEFAULT_WIDTH} m")
        return _DEFAULT_LENGTH, _DEFAULT_WIDTH
    return length, width


def decode_tracked_objects(msg: TrackedObjects, fixed_frame: str,
                           default_stamp: Optional[float] = None) -> TrackedDecodeResult:
    """``TrackedObjects`` -> one ``ObjectObservation`` per valid object (see module doc)."""
    views = [(uuid_hex(o.object_id), o.kinematics.pose_with_covariance.pose,
              o.kinematics.twist_with_covariance.twist.linear, o.kinematics.twist_with_covariance.covariance[0],
              o.shape, o.classification, o) for o in msg.objects]
    return decode_views(views, msg.header.frame_id, msg.header.stamp, fixed_frame, default_stamp)


def decode_views(views, frame: str, header_stamp, fixed_frame: str,
                  default_stamp: Optional[float]) -> TrackedDecodeResult:
    """The decoding rules of the module doc over ``(track id, pose, twist linear, twist covariance
    [0], shape, classification, carried)`` per object (from message objects or CDR bytes)."""
    res = TrackedDecodeResult()
    n = len(views)
    if not n:
        if same_frame(frame, fixed_frame):
            res.note_stamp(header_stamp)  # an empty snapshot: no objects at this stamp
        return res
    if not same_frame(frame, fixed_frame):
        res.drops["wrong_frame"] += n
        res.warnings.append(f"dropped (wrong_frame): {n} tracked objects in frame {frame!r}, "
                            f"not the fixed frame {fixed_frame!r}")
        return res
    stamp = stamp_or_default(header_stamp, default_stamp)
    if stamp is None:
        res.drops["zero_stamp"] += n
        res.warnings.append(f"dropped (zero_stamp): {n} tracked objects; header stamp is zero and "
                            "no default stamp was given")
        return res
    res.note_stamp(header_stamp)
    for k, (track_id, pose, lin, twist_cov0, shape, classification, carried) in enumerate(views):
        what = f"tracked object[{k}] {track_id}"
        if track_id in res.tracked:
            res.drop("duplicate_id", f"{what}: an object with this UUID already appeared in this message")
            continue
        yaw = pose_yaw(pose, res, what)
        if yaw is None:
            continue
        length, width = _shape_size(shape, res, what)
        vx = vy = None
        if twist_cov0 == UNKNOWN_VELOCITY_COVARIANCE:
            pass  # the producer says it has no velocity estimate
        elif not all_finite(lin.x, lin.y):
            res.warn(f"{what}: twist is NaN/inf; velocity left unknown")
        else:
            c, s = math.cos(yaw), math.sin(yaw)
            vx, vy = c * lin.x - s * lin.y, s * lin.x + c * lin.y
        res.items.append(ObjectObservation(
            track_id=track_id, object_class=_best_class(classification), stamp=stamp,
            x=float(pose.position.x), y=float(pose.position.y), yaw=yaw, length=length, width=width,
            vx=vx, vy=vy, frame_id=fixed_frame))
        res.tracked[track_id] = carried
    return res


@dataclass(frozen=True)
class CarriedObject:
    """The fields of one ``TrackedObject`` that ``PredictedObjects`` carries, kept as decoded from
    CDR (``decode_tracked_objects_cdr``): ``kinematics`` = the 127 little-endian float64 of pose,
    pose covariance, twist, twist covariance, acceleration, acceleration covariance (contiguous
    in both messages); ``footprint`` = the polygon's Point32 (3 x float32 each)."""

    uuid: bytes
    existence_probability: float
    classification: Tuple[Tuple[int, float], ...]
    kinematics: bytes
    shape_type: int
    footprint: bytes
    dimensions: Tuple[float, float, float]
    orientation_availability: int = 0
    is_stationary: bool = False

    def to_message(self) -> TrackedObject:
        """The same fields as a ``TrackedObject`` message (for the message encoders)."""
        o = TrackedObject()
        o.object_id.uuid = np.frombuffer(self.uuid, dtype=np.uint8).copy()
        o.existence_probability = self.existence_probability
        o.classification = [ObjectClassification(label=l, probability=p) for l, p in self.classification]
        v = np.frombuffer(self.kinematics, dtype="<f8")
        kin = o.kinematics
        p = kin.pose_with_covariance.pose
        p.position.x, p.position.y, p.position.z = (float(x) for x in v[0:3])
        p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = (float(x) for x in v[3:7])
        kin.pose_with_covariance.covariance = v[7:43].copy()
        for target, field_name, start in ((kin.twist_with_covariance, "twist", 43),
                                          (kin.acceleration_with_covariance, "accel", 85)):
            t = getattr(target, field_name)
            t.linear.x, t.linear.y, t.linear.z = (float(x) for x in v[start:start + 3])
            t.angular.x, t.angular.y, t.angular.z = (float(x) for x in v[start + 3:start + 6])
            target.covariance = v[start + 6:start + 42].copy()
        kin.orientation_availability = self.orientation_availability
        kin.is_stationary = self.is_stationary
        pts = np.frombuffer(self.footprint, dtype="<f4").reshape(-1, 3)
        o.shape = Shape(type=self.shape_type, dimensions=Vector3(x=self.dimensions[0], y=self.dimensions[1],
                                                                 z=self.dimensions[2]))
        o.shape.footprint.points = [Point32(x=float(a), y=float(b), z=float(c)) for a, b, c in pts]
        return o


def group_state(elements, min_confidence: float = 0.0) -> LightState:
    """State of one traffic-light group from its elements (rule in the module doc)."""
    best: Dict[bool, Tuple[float, LightState]] = {}
    for e in elements:
        conf = float(e.confidence)
        state = _LIGHT_FROM_COLOUR.get(int(e.color))
        if state is None or e.status == TrafficLightElement.SOLID_OFF:
            continue
        if not math.isfinite(conf) or conf < min_confidence:
            continue
        main = int(e.shape) in _MAIN_SHAPES
        if main not in best or conf > best[main][0]:
            best[main] = (conf, state)
    for main in (True, False):
        if main in best:
            return best[main][1]
    return LightState.UNKNOWN


def decode_traffic_light_groups(msg: TrafficLightGroupArray, known_light_ids: Set[int],
                                min_confidence: float = 0.0,
                                default_stamp: Optional[float] = None) -> DecodeResult:
    """``TrafficLightGroupArray`` -> one ``LightObservation`` per known light (see module doc)."""
    res = DecodeResult()
    known = {int(i) for i in known_light_ids}
    if is_zero_time(msg.stamp):
        stamp = None if default_stamp is None else float(default_stamp)
    else:
        stamp = from_time(msg.stamp)
    if stamp is None:
        if msg.traffic_light_groups or known:
            res.warn("traffic light message has a zero stamp and no default stamp was given; ignored")
        return res
    states: Dict[int, LightState] = {}
    for k, g in enumerate(msg.traffic_light_groups):
        gid = int(g.traffic_light_group_id)
        what = f"traffic light group[{k}] id {gid}"
        if gid not in known:
            res.drop("unknown_light_id", f"{what}: the map has no traffic light with this id")
            continue
        if gid in states:
            res.drop("duplicate_id", f"{what}: group already reported in this message; first one kept")
            continue
        states[gid] = group_state(g.elements, min_confidence)
    for lid in sorted(known):
        res.items.append(LightObservation(lid, states.get(lid, LightState.UNKNOWN), stamp))
    return res


# ------------------------------------------------------------------------------ encoders (recorders, tests)

def pose_from_yaw(x: float, y: float, yaw: float, z: float = 0.0) -> Pose:
    """``geometry_msgs/Pose`` at (x, y, z) heading ``yaw`` (rad)."""
    return Pose(position=Point(x=float(x), y=float(y), z=float(z)), orientation=yaw_to_quaternion(yaw))


def tracked_object(obs: ObjectObservation, existence_probability: float = 1.0) -> TrackedObject:
    """One observation as a ``TrackedObject`` (UUID ``track_uuid``, one classification with
    probability 1, bounding box, twist in the object frame or covariance[0] = -1 when unknown)."""
    o = TrackedObject()
    o.object_id.uuid = np.frombuffer(track_uuid(obs.track_id), dtype=np.uint8).copy()
    o.existence_probability = float(existence_probability)
    label = CLASS_LABELS.get(str(obs.object_class).lower(), ObjectClassification.UNKNOWN)
    o.classification = [ObjectClassification(label=label, probability=1.0)]
    kin = TrackedObjectKinematics()
    kin.pose_with_covariance.pose = pose_from_yaw(obs.x, obs.y, obs.yaw)
    if obs.vx is None or obs.vy is None:
        cov = np.zeros(36)
        cov[0] = UNKNOWN_VELOCITY_COVARIANCE
        kin.twist_with_covariance.covariance = cov
    else:
        c, s = math.cos(obs.yaw), math.sin(obs.yaw)
        kin.twist_with_covariance.twist.linear = Vector3(x=c * obs.vx + s * obs.vy, y=-s * obs.vx + c * obs.vy, z=0.0)
    kin.orientation_availability = TrackedObjectKinematics.AVAILABLE
    o.kinematics = kin
    o.shape = Shape(type=Shape.BOUNDING_BOX,
                    dimensions=Vector3(x=float(obs.length), y=float(obs.width), z=OBJECT_HEIGHT))
    return o


def encode_tracked_objects(observations: Sequence[ObjectObservation], stamp: float,
                           frame_id: str) -> TrackedObjects:
    """Observations -> ``TrackedObjects`` (``tracked_object`` each; ``obs.stamp`` is not used:
    one message = one tracker snapshot at ``stamp``)."""
    return TrackedObjects(header=Header(stamp=to_time(stamp), frame_id=frame_id),
                          objects=[tracked_object(o) for o in observations])


def encode_traffic_light_groups(states: Mapping[int, LightState], stamp: float) -> TrafficLightGroupArray:
    """Light states -> ``TrafficLightGroupArray``: one group per light (id = map light id) with one
    solid CIRCLE element of the state's colour, confidence 1 (UNKNOWN: colour UNKNOWN, confidence 0)."""
    out = TrafficLightGroupArray(stamp=to_time(stamp))
    for lid in sorted(states):
        state = LightState(states[lid])
        known = state != LightState.UNKNOWN
        el = TrafficLightElement(color=_COLOUR_FROM_LIGHT[state], shape=TrafficLightElement.CIRCLE,
                                 status=TrafficLightElement.SOLID_ON if known else TrafficLightElement.UNKNOWN,
                                 confidence=1.0 if known else 0.0)
        out.traffic_light_groups.append(TrafficLightGroup(traffic_light_group_id=int(lid), elements=[el]))
    return out
