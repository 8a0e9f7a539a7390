"""Recorded input bags: the node's input topics from core types, as ``tgn simulate`` and
``tgn import`` write them and ``read_scenario`` / ``tgn replay`` read them.

Topics (log time = header stamp):

* ``/scenario/info`` std_msgs/msg/String, once, the info document (JSON), also written as
  ``<bag>.info.json`` next to the bag;
* ``/tgn_node/input/objects`` visualization_msgs/msg/MarkerArray per frame (``objects_type``
  ``markers``: velocity is not carried), or nav_msgs/msg/Odometry per object and frame
  (``odometry``: the tracker's velocity is carried in the twist; a track ends by expiry);
* ``/tgn_node/input/traffic_lights`` MarkerArray per frame that has input light states;
* ``/ground_truth/traffic_lights`` MarkerArray per frame that has true light states.

``write_input_bag`` writes to a temporary name and renames at the end, so an existing bag is a
complete one.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

from tgn_ros.types import LightState, ObjectObservation

from .bag import BagWriter
from .lights import encode_marker_lights
from .objects import encode_marker_objects, encode_odometry
from .scenario import TOPIC_INFO, TOPIC_LIGHTS, TOPIC_OBJECTS, TOPIC_TRUE_LIGHTS, encode_scenario_info

OBJECTS_TYPES = {"markers": "visualization_msgs/msg/MarkerArray", "odometry": "nav_msgs/msg/Odometry"}
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"


@dataclass
class InputFrame:
    """One tracker snapshot at ``stamp_ns``: objects, tracks that ended, light states.

    ``lights`` / ``true_lights``: map light id -> state; None = no message this frame.
    """

    stamp_ns: int
    objects: List[ObjectObservation]
    ended: List[str] = field(default_factory=list)
    lights: Optional[Dict[int, LightState]] = None
    true_lights: Optional[Dict[int, LightState]] = None


def bag_topics(objects_type: str = "markers", info: bool = True, lights: bool = True,
               true_lights: bool = True) -> Dict[str, str]:
    """Topic -> type of an input bag."""
    if objects_type not in OBJECTS_TYPES:
        raise ValueError(f"objects_type must be one of {sorted(OBJECTS_TYPES)}, got {objects_type!r}")
    out = {TOPIC_INFO: "std_msgs/msg/String"} if info else {}
    out[TOPIC_OBJECTS] = OBJECTS_TYPES[objects_type]
    if lights:
        out[TOPIC_LIGHTS] = MARKER_ARRAY
    if true_lights:
        out[TOPIC_TRUE_LIGHTS] = MARKER_ARRAY
    return out


def write_input_bag(bag_path: str, frames: Sequence[InputFrame], info: Mapping[str, object],
                    light_positions: Optional[Mapping[int, Tuple[float, float]]] = None,
                    frame_id: str = "map", objects_type: str = "markers") -> Dict[str, int]:
    """Write ``frames`` (sorted by stamp) and ``info`` to ``bag_path`` (+ ``<bag>.info.json``).

    Returns ``{"bag_bytes", "messages"}``.  Raises ``ValueError`` for unsorted frames or an
    unknown ``objects_type``; an exception leaves no file under ``bag_path``.
    """
    stamps = [f.stamp_ns for f in frames]
    if any(b < a for a, b in zip(stamps, stamps[1:])):
        raise ValueError("write_input_bag: frames must be sorted by stamp")
    has_lights = any(f.lights is not None for f in frames)
    has_true = any(f.true_lights is not None for f in frames)
    topics = bag_topics(objects_type, info=True, lights=has_lights, true_lights=has_true)
    os.makedirs(os.path.dirname(os.path.abspath(bag_path)), exist_ok=True)
    tmp_bag = bag_path + ".partial"
    for stale in (tmp_bag, tmp_bag + ".part"):
        if os.path.exists(stale):
            os.remove(stale)
    text = json.dumps(dict(info), sort_keys=True)
    n = 0
    with BagWriter(tmp_bag) as writer:  # an exception leaves <tmp>.part behind, never the bag
        for topic, type_str in topics.items():
            writer.add_topic(topic, type_str)
        if frames:
            writer.write(TOPIC_INFO, encode_scenario_info(text), frames[0].stamp_ns)
            n += 1
        for fr in frames:
            t = fr.stamp_ns * 1e-9
            if objects_type == "markers":
                writer.write(TOPIC_OBJECTS, encode_marker_objects(fr.objects, t, frame_id, ended=fr.ended),
                             fr.stamp_ns)
                n += 1
            else:
                for obs in fr.objects:
                    writer.write(TOPIC_OBJECTS, encode_odometry(obs, frame_id), fr.stamp_ns)
                    n += 1
            if fr.lights is not None:
                writer.write(TOPIC_LIGHTS, encode_marker_lights(fr.lights, t, frame_id, positions=light_positions),
                             fr.stamp_ns)
                n += 1
            if fr.true_lights is not None:
                writer.write(TOPIC_TRUE_LIGHTS,
                             encode_marker_lights(fr.true_lights, t, frame_id, positions=light_positions),
                             fr.stamp_ns)
                n += 1
    info_path = bag_path + ".info.json"
    with open(info_path + ".tmp", "w", encoding="utf-8") as f:
        json.dump(dict(info), f, indent=1, sort_keys=True)
    os.replace(info_path + ".tmp", info_path)
    size = os.path.getsize(tmp_bag)
    os.replace(tmp_bag, bag_path)
    return {"bag_bytes": size, "messages": n}
