"""The node's input decoding and output encoding, ROS-free (``msg_adapters`` does the messages):
which decoder an input type takes, what a decoded message reports, and the five prediction
outputs of a cycle, as message objects or as serialized CDR bytes.
"""
from __future__ import annotations

import math
from typing import Dict, Iterable, Iterator, List, Mapping, Optional, Tuple

import numpy as np

from msg_adapters import cdr
from msg_adapters.autoware import decode_tracked_objects, decode_traffic_light_groups
from msg_adapters.autoware_cdr import decode_tracked_objects_cdr
from msg_adapters.autoware_outputs import encode_predicted_objects, serialize_predicted_objects
from msg_adapters.lights import decode_marker_lights
from msg_adapters.marker_cdr import decode_marker_lights_cdr, decode_marker_objects_cdr
from msg_adapters.objects import decode_marker_objects, decode_odometry
from msg_adapters.outputs import encode_interactions, encode_light_states, encode_markers, encode_trajectories

from ..predictions import Predictions, select_actors


def decode_objects(msg, objects_type: str, fixed_frame: str, now: float):
    """An objects message (``objects_type`` markers / autoware (message or CDR bytes) /
    odometry (message)) -> the decoder's result (``items``, ``observations``, ``drops``, ``warnings``;
    autoware: ``tracked``); ``now``: the stamp of entries without one."""
    if objects_type == "markers":
        decode = decode_marker_objects_cdr if isinstance(msg, bytes) else decode_marker_objects
        return decode(msg, fixed_frame, default_stamp=now)
    if objects_type == "autoware":
        decode = decode_tracked_objects_cdr if isinstance(msg, bytes) else decode_tracked_objects
        return decode(msg, fixed_frame, default_stamp=now)
    return decode_odometry(msg, fixed_frame, default_stamp=now)


def decode_ego_odometry(msg, ego_id: str, fixed_frame: str, now: float):
    """The ego vehicle's Odometry (``~/input/ego_odometry``, e.g. Autoware's
    ``/localization/kinematic_state``) -> the decoder's result: one observation of the track
    ``ego_id`` (class vehicle; the twist, in the body frame, rotated into the fixed frame);
    ``now``: the stamp of a message without one."""
    return decode_odometry(msg, fixed_frame, default_stamp=now, track_id=ego_id)


def without_actor(pred: Predictions, actor_id: Optional[str]) -> Predictions:
    """``pred``'s paths without those of ``actor_id`` (``pred`` itself when it holds none): the
    input of the PredictedObjects output, which leaves the ego vehicle out.  Edges and lights are
    kept as they are (that output reads only the paths)."""
    if actor_id is None or actor_id not in pred.actor_ids:
        return pred
    return select_actors(pred, [k for k, a in enumerate(pred.actor_ids) if a != actor_id])


def decode_lights(msg, lights_type: str, light_ids: Iterable[int], min_confidence: float, now: float):
    """A traffic-lights message (``lights_type`` markers (message or CDR bytes) / autoware) -> the
    decoder's result (``lights``, ``drops``, ``warnings``) for the map's ``light_ids``."""
    if lights_type == "autoware":
        return decode_traffic_light_groups(msg, light_ids, min_confidence, default_stamp=now)
    decode = decode_marker_lights_cdr if isinstance(msg, bytes) else decode_marker_lights
    return decode(msg, light_ids, default_stamp=now)


def stamp_lag(now: float, res) -> Optional[float]:
    """Node clock - the newest finite stamp of a decoded message (s; > 0: the input lags, < 0:
    it leads), None without one."""
    stamps = [i.stamp for i in res.items if math.isfinite(getattr(i, "stamp", math.nan))]
    return now - max(stamps) if stamps else None


def trigger_stamp_ns(res, now_ns: int) -> Optional[int]:
    """The stamp a decoded objects message gives an input-triggered cycle (``cycle_trigger:
    objects``): its newest header stamp (exact ns, ``res.stamp_ns``); the node clock at receipt
    (``now_ns``) for a message that carries none (an empty MarkerArray, zero stamps replaced by
    the node clock); None when every entry was dropped."""
    if res.stamp_ns is not None:
        return int(res.stamp_ns)
    return int(now_ns) if res.items or not res.drops else None


def decode_warnings(kind: str, res, fixed_frame: str) -> List[str]:
    """The log lines of one decoded message: entries in another frame, then the first other
    warning (with how many more)."""
    out = []
    if res.drops.get("wrong_frame"):
        out.append(f"{kind}: {res.drops['wrong_frame']} entries not in the fixed frame {fixed_frame!r} "
                   f"dropped (no tf2: publish in {fixed_frame!r})")
    other = [w for w in res.warnings if "(wrong_frame)" not in w]
    if other:
        out.append(f"{kind}: {other[0]}" + (f" (+{len(other) - 1} more)" if len(other) > 1 else ""))
    return out


OUTPUT_ORDER = ("trajectories", "objects", "interactions", "traffic_lights", "markers")


def encode_outputs(pred: Predictions, objects: Mapping[str, tuple],
                   element_positions: Mapping[int, Tuple[float, float]], serialize: bool,
                   ego_id: Optional[str] = None) -> Iterator[object]:
    """The five prediction outputs of a cycle, one at a time in ``OUTPUT_ORDER`` (the publish
    order: the predicted paths first, so that a planner gets them before the node encodes the
    interactions, light states and RViz markers): trajectories, Autoware predicted objects
    (``objects``: the live tracked objects of ``msg_adapters.autoware_outputs``), interactions,
    traffic lights, markers.  The paths are those of every object (``Predictions.every_object``:
    the model's actors and the map-based objects; the predicted objects carry every path of an
    object with its confidence, the trajectories and markers its most likely one).
    ``serialize``: CDR bytes (``msg_adapters.cdr``, same content as the message objects), else
    message objects.  Paths start from the objects' current poses when the Predictor set them.
    ``ego_id``: the ego vehicle's track, in every output under that id except the predicted
    objects (Autoware's objects are the others around the ego: a planner would take the ego's own
    entry for an obstacle)."""
    every = pred.every_object()
    initial_yaw = actor_xy = None
    current: Dict[str, Tuple[float, ...]] = {}
    if every.current_poses is not None:
        initial_yaw = every.current_poses[:, 2]
        actor_xy = {a: every.current_poses[k, :2] for k, a in enumerate(every.actor_ids)}
        current = {a: tuple(float(v) for v in every.current_poses[k]) for k, a in enumerate(every.actor_ids)}
    others = without_actor(every, ego_id)
    if ego_id is not None and ego_id in objects:  # the ego as a track of ~/input/objects
        objects = {tid: item for tid, item in objects.items() if tid != ego_id}
    if serialize:
        yield cdr.serialize_trajectories(every, initial_yaw=initial_yaw)
        yield serialize_predicted_objects(others, objects, current)
        yield cdr.serialize_interactions(pred)
        yield cdr.serialize_light_states(pred)
        yield cdr.serialize_markers(every, element_positions=element_positions, actor_positions=actor_xy)
        return
    yield encode_trajectories(every, initial_yaw=initial_yaw)
    yield encode_predicted_objects(others, objects, current)
    yield encode_interactions(pred)
    yield encode_light_states(pred)
    yield encode_markers(every, element_positions=element_positions, actor_positions=actor_xy)
