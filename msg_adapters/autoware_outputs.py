"""Autoware ``PredictedObjects`` from the core ``Predictions``.

``encode_predicted_objects`` (message objects) and ``serialize_predicted_objects`` (the same
content straight to CDR bytes, the node's fast path): header = prediction stamp + frame; one
``PredictedObject`` per predicted actor with its ``PredictedPath`` s (``time_step`` = ``pred.dt``,
0.5 s): a single-path model's actors one path of ``confidence`` 1.0; a K-mode model's actors
(their modes of probability > 0) and the map-based objects (``Predictions.path_sets``, of
``Predictions.every_object``) each of their paths, most likely first, confidences summing to 1.
Autoware reads ``path[i]`` as the pose at header stamp + ``i *
time_step``, so a path holds the actor's current pose followed by the ``T`` (12) predicted poses:
``T + 1`` poses; orientation = direction of the path segment that ends at the pose (steps
shorter than ``min_heading_speed * dt`` keep the previous heading; the current pose keeps the
current yaw).  UUID, existence probability, classification, shape and the kinematics (pose /
twist / acceleration with covariance) are those of the latest tracked object with that track id;
tracked objects without a predicted path follow with their kinematics and an empty
``predicted_paths``, so a planner still sees them (the node gives every live track a path).  A
path whose positions are not all finite is left out (the other paths' confidences renormalised).

The node keeps the latest tracked item per track id (``remember_objects`` / ``live_objects``):
a ``TrackedObject`` message, a ``CarriedObject`` (CDR input) or an ``ObjectObservation`` (other
inputs; its carried fields are those of ``autoware.tracked_object``).  It remembers only the
items its history buffer accepted (an observation it dropped -- implausible, future-stamped --
never reaches an output), at most ``max_tracks`` of them, and each cycle keeps only the live
tracks of the buffer (expired, future or evicted tracks leave) not older than the age limit.
"""
from __future__ import annotations

import math
import struct
from typing import Collection, Dict, Iterable, List, Mapping, Optional, Tuple

import numpy as np
from autoware_perception_msgs.msg import (ObjectClassification, PredictedObject, PredictedObjectKinematics,
                                          PredictedObjects, PredictedPath, Shape, TrackedObject)
from std_msgs.msg import Header

from tgn_ros.geometry import motion_headings
from tgn_ros.predictions import Predictions
from tgn_ros.types import ObjectObservation, TrackEnd

from .autoware import CLASS_LABELS, CarriedObject, TrackedItem, pose_from_yaw, track_uuid, tracked_object
from .cdr_writer import PAD, U32, CdrWriter
from .objects import OBJECT_HEIGHT, UNKNOWN_VELOCITY_COVARIANCE, all_finite
from .outputs import trajectory_arrays
from .stamps import split_seconds, to_duration, to_time

__all__ = ["PredictedObjects", "encode_predicted_objects", "live_objects", "object_path_arrays",
           "predicted_path_arrays", "remember_objects", "serialize_predicted_objects"]

_F32 = struct.Struct("<f")
_CLASS = struct.Struct("<B3xf")  # label, padding, probability (4-aligned start)
_TIME = struct.Struct("<iI")
_D7 = struct.Struct("<7d")
_D6 = struct.Struct("<6d")
_D3 = struct.Struct("<3d")


def _path_poses(points: np.ndarray, start: np.ndarray, dt: float,
                min_heading_speed: float) -> Tuple[np.ndarray, np.ndarray]:
    """Paths as Autoware reads them: ``points`` (P, T, 2) finite predicted positions, ``start``
    (P, 3) the current (x, y, yaw) of each path's object (NaN where not known: the path starts at
    its first predicted position with the heading of its first segment).  Returns positions
    (P, T + 1, 2) (current pose, then the T predicted positions) and yaw (P, T + 1) (module doc)."""
    P, T = points.shape[:2]
    out = np.zeros((P, T + 1, 2))
    if P == 0 or T == 0:
        return out, np.zeros((P, T + 1))
    out[:, 1:] = points
    known = np.isfinite(start).all(axis=1)
    out[:, 0] = np.where(known[:, None], start[:, :2], points[:, 0])
    seg = np.diff(out, axis=1)  # (P, T, 2): segment ending at path point k + 1
    init = np.where(known, start[:, 2], np.nan)
    yaw = np.zeros((P, T + 1))
    yaw[:, 1:] = motion_headings(seg, min_heading_speed * float(dt), init)
    yaw[:, 0] = np.where(known, init, yaw[:, 1])
    return out, yaw


def _starts(pred: Predictions, current: Mapping[str, Tuple[float, float, float]]) -> np.ndarray:
    """(A, 3) current (x, y, yaw) per actor of ``pred`` from ``current`` (NaN where missing or not finite)."""
    start = np.full((len(pred.actor_ids), 3), np.nan)
    for a, aid in enumerate(pred.actor_ids):
        cur = current.get(aid)
        if cur is not None and all_finite(*cur):
            start[a] = cur[:3]
    return start


def predicted_path_arrays(pred: Predictions, current: Mapping[str, Tuple[float, float, float]],
                          min_heading_speed: float = 0.5) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The most likely path of each predicted actor as Autoware reads it.

    ``current``: track id -> (x, y, yaw) at the prediction stamp (actors missing here start at
    their first predicted position with the heading of their first segment).  Returns
    ``positions`` (A, T + 1, 2) (current pose, then the T predicted positions), ``yaw`` (A, T + 1)
    along the path (module doc) and ``valid`` (A,) bool: all positions finite (zeros where not).
    """
    pos, _, A, T = trajectory_arrays(pred)
    valid = np.isfinite(pos).all(axis=(1, 2)) if A else np.zeros(0, bool)
    out, yaw = _path_poses(np.where(valid[:, None, None], pos, 0.0), _starts(pred, current), pred.dt,
                           min_heading_speed)
    return out, yaw, valid


def object_path_arrays(pred: Predictions, current: Mapping[str, Tuple[float, float, float]],
                       min_heading_speed: float = 0.5) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Every path of every predicted actor as Autoware reads it (``Predictions.paths_of``: a
    K-mode model's modes and a map-based object's paths, most likely first; else the one
    path).  Returns ``positions`` (P, T + 1, 2), ``yaw`` (P, T + 1) (as ``predicted_path_arrays``), ``owner`` (P,) int64 the
    actor row of each path and ``confidence`` (P,) (an actor's sum to 1); paths with a
    non-finite position are left out."""
    pos, _, A, T = trajectory_arrays(pred)
    multi = [a for a, aid in enumerate(pred.actor_ids)
             if aid in pred.path_sets or pred.mode_positions is not None]
    single = np.setdiff1d(np.arange(A), multi) if multi else np.arange(A)
    ok = np.isfinite(pos[single]).all(axis=(1, 2)) if len(single) else np.zeros(0, bool)
    pts, owner, conf = [pos[single[ok]]], [single[ok].astype(np.int64)], [np.ones(int(ok.sum()))]
    if multi:  # actors with several paths (or confidences of their own), all at once
        sets = [pred.paths_of(a) for a in multi]
        counts = np.array([len(np.asarray(c).reshape(-1)) for _, c in sets], np.int64)
        paths = np.concatenate([np.asarray(p, np.float64).reshape(-1, T, 2) for p, _ in sets])
        c = np.concatenate([np.asarray(c, np.float64).reshape(-1) for _, c in sets])
        who = np.repeat(np.asarray(multi, np.int64), counts)
        good = np.isfinite(paths).all(axis=(1, 2)) & np.isfinite(c) & (c >= 0)
        total = np.bincount(who[good], weights=c[good], minlength=A)
        n_good = np.bincount(who[good], minlength=A)
        w = who[good]
        conf.append(np.where(total[w] > 0, c[good] / np.where(total[w] > 0, total[w], 1.0),
                             1.0 / np.maximum(n_good[w], 1)))
        pts.append(paths[good])
        owner.append(w)
    owner_a = np.concatenate(owner)
    out, yaw = _path_poses(np.concatenate(pts).reshape(-1, T, 2), _starts(pred, current)[owner_a], pred.dt,
                           min_heading_speed)
    return out, yaw, owner_a, np.concatenate(conf)


def _rows_by_actor(owner: np.ndarray, count: int) -> List[List[int]]:
    """Per actor row the indices of its paths in the arrays of ``object_path_arrays``."""
    rows: List[List[int]] = [[] for _ in range(count)]
    for k, a in enumerate(owner.tolist()):
        rows[a].append(k)
    return rows


def _as_tracked(item: TrackedItem) -> TrackedObject:
    if isinstance(item, ObjectObservation):
        return tracked_object(item)
    if isinstance(item, CarriedObject):
        return item.to_message()
    return item


def _ordered_objects(pred: Predictions, objects: Mapping[str, TrackedItem]) -> List[Tuple[str, int]]:
    """(track id, actor row or -1): predicted actors first, then the other tracked objects."""
    rows = {aid: a for a, aid in enumerate(pred.actor_ids)}
    out = [(aid, a) for a, aid in enumerate(pred.actor_ids)]
    out += [(tid, -1) for tid in objects if tid not in rows]
    return out


def _placeholder(track_id: str, x: float, y: float, yaw: float) -> TrackedObject:
    """Carried fields for a predicted actor without a tracked object (class unknown, default box)."""
    return tracked_object(ObjectObservation(track_id=track_id, object_class="unknown", stamp=0.0,
                                            x=float(x), y=float(y), yaw=float(yaw)))


def encode_predicted_objects(pred: Predictions, objects: Mapping[str, TrackedItem],
                             current: Optional[Mapping[str, Tuple[float, float, float]]] = None,
                             min_heading_speed: float = 0.5) -> PredictedObjects:
    """Predictions + the tracked objects -> ``PredictedObjects`` (module doc).

    ``objects``: track id -> latest ``TrackedObject`` (Autoware input) or ``ObjectObservation``
    (other inputs; converted with ``tracked_object``); ``current``: track id -> (x, y, yaw) of the
    actors at ``pred.stamp`` (the model's current state).
    """
    paths, yaw, owner, conf = object_path_arrays(pred, current or {}, min_heading_speed)
    rows = _rows_by_actor(owner, len(pred.actor_ids))
    out = PredictedObjects(header=Header(stamp=to_time(pred.stamp), frame_id=str(pred.frame_id)))
    step = to_duration(pred.dt)
    for tid, a in _ordered_objects(pred, objects):
        item = objects.get(tid)
        if item is not None:
            src = _as_tracked(item)
        else:
            k = rows[a][0] if rows[a] else None
            src = _placeholder(tid, *(_actor_pose(pred, a) if k is None else (paths[k, 0, 0], paths[k, 0, 1], yaw[k, 0])))
        kin = src.kinematics
        po = PredictedObject(object_id=src.object_id, existence_probability=src.existence_probability,
                             classification=list(src.classification), shape=src.shape)
        pk = PredictedObjectKinematics(initial_pose_with_covariance=kin.pose_with_covariance,
                                       initial_twist_with_covariance=kin.twist_with_covariance,
                                       initial_acceleration_with_covariance=kin.acceleration_with_covariance)
        if a >= 0:
            pk.predicted_paths = [PredictedPath(path=[pose_from_yaw(x, y, h) for (x, y), h in zip(paths[k], yaw[k])],
                                                time_step=step, confidence=float(conf[k])) for k in rows[a]]
        po.kinematics = pk
        out.objects.append(po)
    return out


def _actor_pose(pred: Predictions, a: int) -> Tuple[float, float, float]:
    """(x, y, yaw) of an actor row without a finite path for its placeholder: the current pose, else zeros."""
    if pred.current_poses is not None and np.isfinite(pred.current_poses[a]).all():
        return tuple(float(v) for v in pred.current_poses[a])
    return 0.0, 0.0, 0.0


_ZERO_COV = bytes(36 * 8)
_UNKNOWN_TWIST_COV = struct.pack("<d", UNKNOWN_VELOCITY_COVARIANCE) + bytes(35 * 8)
_ZERO_TWIST = bytes(6 * 8)


def _head_from_observation(w: CdrWriter, obs: ObjectObservation) -> None:
    """The fields of ``tracked_object(obs)`` up to the acceleration, written without building the
    message (same values: one classification, zero covariances, object-frame twist)."""
    w.raw(track_uuid(obs.track_id))
    w.align(4)
    w.raw(_F32.pack(1.0))
    w.u32(1)
    w.raw(_CLASS.pack(CLASS_LABELS.get(str(obs.object_class).lower(), ObjectClassification.UNKNOWN), 1.0))
    yaw = float(obs.yaw)
    w.align(8)
    w.raw(_D7.pack(float(obs.x), float(obs.y), 0.0, 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)))
    w.raw(_ZERO_COV)
    if obs.vx is None or obs.vy is None:
        w.raw(_ZERO_TWIST)
        w.raw(_UNKNOWN_TWIST_COV)
    else:
        c, s = math.cos(obs.yaw), math.sin(obs.yaw)
        w.raw(_D6.pack(c * obs.vx + s * obs.vy, -s * obs.vx + c * obs.vy, 0.0, 0.0, 0.0, 0.0))
        w.raw(_ZERO_COV)
    w.raw(_ZERO_TWIST)  # acceleration
    w.raw(_ZERO_COV)


def _tail_from_observation(w: CdrWriter, obs: ObjectObservation) -> None:
    """``Shape`` of ``tracked_object(obs)``: bounding box, no footprint."""
    w.octet(Shape.BOUNDING_BOX)
    w.u32(0)
    w.align(8)
    w.raw(_D3.pack(float(obs.length), float(obs.width), OBJECT_HEIGHT))


def _head_from_tracked(w: CdrWriter, src: TrackedObject) -> None:
    """The fields of a ``TrackedObject`` carried into ``PredictedObject`` up to the acceleration."""
    w.raw(bytes(np.asarray(src.object_id.uuid, dtype=np.uint8)))  # uint8[16], no alignment
    w.align(4)
    w.raw(_F32.pack(src.existence_probability))
    w.u32(len(src.classification))
    for c in src.classification:
        w.align(4)
        w.raw(_CLASS.pack(int(c.label), c.probability))
    kin = src.kinematics
    _pose_cov(w, kin.pose_with_covariance.pose, kin.pose_with_covariance.covariance)
    _twist_cov(w, kin.twist_with_covariance.twist, kin.twist_with_covariance.covariance)
    _twist_cov(w, kin.acceleration_with_covariance.accel, kin.acceleration_with_covariance.covariance)


def _head_from_carried(w: CdrWriter, src: CarriedObject) -> None:
    w.raw(src.uuid)
    w.align(4)
    w.raw(_F32.pack(src.existence_probability))
    w.u32(len(src.classification))
    for label, prob in src.classification:
        w.raw(_CLASS.pack(label, prob))
    w.align(8)
    w.raw(src.kinematics)


def _tail_from_carried(w: CdrWriter, src: CarriedObject) -> None:
    w.octet(src.shape_type)
    w.u32(len(src.footprint) // 12)
    w.raw(src.footprint)  # float32s, 4-aligned after the count
    w.align(8)
    w.raw(_D3.pack(*src.dimensions))


def _tail_from_tracked(w: CdrWriter, src: TrackedObject) -> None:
    shape = src.shape
    w.octet(int(shape.type))
    pts = shape.footprint.points
    w.u32(len(pts))
    if len(pts):
        w.array(np.array([[p.x, p.y, p.z] for p in pts], dtype=np.float64), dtype="<f4")
    d = shape.dimensions
    w.array(np.array([d.x, d.y, d.z]))


# item type -> (head, tail) writer of its carried fields in serialize_predicted_objects
_WRITERS = {ObjectObservation: (_head_from_observation, _tail_from_observation),
            TrackedObject: (_head_from_tracked, _tail_from_tracked),
            CarriedObject: (_head_from_carried, _tail_from_carried)}

def _pose_cov(w: CdrWriter, pose, cov) -> None:
    """``geometry_msgs/PoseWithCovariance`` (8-aligned)."""
    p, q = pose.position, pose.orientation
    w.array(np.array([p.x, p.y, p.z, q.x, q.y, q.z, q.w]))
    w.array(np.asarray(cov, dtype=np.float64))


def _twist_cov(w: CdrWriter, twist, cov) -> None:
    """``geometry_msgs/TwistWithCovariance`` or ``AccelWithCovariance`` (8-aligned)."""
    lin, ang = twist.linear, twist.angular
    w.array(np.array([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z]))
    w.array(np.asarray(cov, dtype=np.float64))


def serialize_predicted_objects(pred: Predictions, objects: Mapping[str, TrackedItem],
                                current: Optional[Mapping[str, Tuple[float, float, float]]] = None,
                                min_heading_speed: float = 0.5) -> bytes:
    """The content of ``encode_predicted_objects`` as serialized CDR bytes (the node's fast path):
    ``deserialize_message(serialize_predicted_objects(...), PredictedObjects)`` equals the
    round trip of ``encode_predicted_objects(...)`` (``test/test_autoware.py``)."""
    paths, yaw, owner, conf = object_path_arrays(pred, current or {}, min_heading_speed)
    rows = _rows_by_actor(owner, len(pred.actor_ids))
    N, P = paths.shape[:2]
    poses = np.zeros((N, P, 7))
    poses[:, :, 0:2] = paths
    half = (0.5 * yaw).ravel().tolist()
    poses[:, :, 5] = np.fromiter(map(math.sin, half), np.float64, N * P).reshape(N, P)
    poses[:, :, 6] = np.fromiter(map(math.cos, half), np.float64, N * P).reshape(N, P)
    step = _TIME.pack(*split_seconds(pred.dt))
    count = U32.pack(P)
    pose_b, n_pose = poses.tobytes(), P * 7 * 8
    conf_b = [_F32.pack(c) for c in conf.tolist()]
    w = CdrWriter()
    w.time(pred.stamp)
    w.string(str(pred.frame_id))
    order = _ordered_objects(pred, objects)
    w.u32(len(order))
    for tid, a in order:
        src = objects.get(tid)
        if src is None:  # as _placeholder
            k = rows[a][0] if rows[a] else None
            x, y, h = _actor_pose(pred, a) if k is None else (paths[k, 0, 0], paths[k, 0, 1], yaw[k, 0])
            src = ObjectObservation(track_id=tid, object_class="unknown", stamp=0.0, x=float(x), y=float(y),
                                    yaw=float(h))
        head, tail = _WRITERS[type(src)]
        head(w, src)
        mine = rows[a] if a >= 0 else []
        w.u32(len(mine))
        buf = w.buf
        for k in mine:  # PredictedPath: pose sequence (8-aligned doubles), time_step, confidence
            w.align(4)
            buf += count
            buf += PAD[-(len(buf) - 4) % 8]
            buf += pose_b[k * n_pose:(k + 1) * n_pose]
            buf += step
            buf += conf_b[k]
        tail(w, src)
    return w.getvalue()


def live_objects(objects: Dict[str, Tuple[float, TrackedItem]], stamp: float, max_age: float,
                 live: Optional[Collection[str]] = None) -> Dict[str, TrackedItem]:
    """Prune ``objects`` (track id -> (stamp, item)) in place to the items not older than
    ``max_age`` at ``stamp`` and, when ``live`` is given, whose track id is in ``live`` (the
    history buffer's tracks after its expiry at ``stamp``: no future-stamped, expired or evicted
    track); return track id -> item."""
    keep = None if live is None else set(live)
    for tid in [t for t, (s, _) in objects.items() if stamp - s > max_age or (keep is not None and t not in keep)]:
        del objects[tid]
    return {tid: item for tid, (_, item) in objects.items()}


def remember_objects(objects: Dict[str, Tuple[float, TrackedItem]], items: Iterable,
                     tracked: Mapping[str, TrackedObject], max_tracks: Optional[int] = None) -> None:
    """Update ``objects`` (track id -> (stamp, TrackedObject or ObjectObservation)) from the
    items the history buffer accepted (``Predictor.admit_objects``): observations replace the
    entry (with the ``TrackedObject`` from ``tracked`` when there is one), a ``TrackEnd`` removes
    its track (all tracks, or those of one class, for a DELETEALL).  ``max_tracks``: a new track
    beyond this many replaces the entry with the oldest stamp."""
    for it in items:
        if isinstance(it, ObjectObservation):
            if max_tracks is not None and it.track_id not in objects and len(objects) >= max_tracks:
                del objects[min(objects, key=lambda t: objects[t][0])]
            objects[it.track_id] = (it.stamp, tracked.get(it.track_id, it))
        elif isinstance(it, TrackEnd):
            if it.track_id is not None:
                objects.pop(it.track_id, None)
            else:
                for tid in [t for t, (_, o) in objects.items()
                            if it.object_class is None or getattr(o, "object_class", None) == it.object_class]:
                    del objects[tid]
