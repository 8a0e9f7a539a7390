"""Recorded scenarios: the ``/scenario/info`` String and a whole bag decoded into core types.

``read_scenario(bag)`` is how dataset building reads a recorded bag: every input message goes
through the same decoders the node uses (``decode_marker_objects`` or ``decode_odometry``,
``decode_marker_lights``),
so training sees exactly what the node sees.  The result is a ROS-free
``tgn_ros.training.dataset.ScenarioRecord``.
"""
from __future__ import annotations

import collections
import json
import os
from typing import Dict, List, Optional, Tuple

import numpy as np
from std_msgs.msg import String

from tgn_ros.tracking.recording import ScenarioRecord
from tgn_ros.scene.map_format import load_map

from .bag import BagReader
from .lights import decode_marker_lights
from .node_types import Odometry
from .objects import decode_marker_objects, decode_odometry

TOPIC_INFO = "/scenario/info"
TOPIC_OBJECTS = "/tgn_node/input/objects"
TOPIC_LIGHTS = "/tgn_node/input/traffic_lights"
TOPIC_TRUE_LIGHTS = "/ground_truth/traffic_lights"


def encode_scenario_info(text: str) -> String:
    """The info document (JSON text) as std_msgs/String."""
    return String(data=str(text))


def decode_scenario_info(msg: String) -> Dict[str, object]:
    """std_msgs/String JSON -> dict; raises ValueError with the reason for bad JSON."""
    try:
        doc = json.loads(msg.data)
    except json.JSONDecodeError as exc:
        raise ValueError(f"scenario info is not JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise ValueError("scenario info is not a JSON object")
    return doc


def _side_info(bag_path: str) -> Optional[Dict[str, object]]:
    for cand in (bag_path + ".info.json", os.path.splitext(bag_path)[0] + ".info.json"):
        if os.path.isfile(cand):
            with open(cand) as f:
                return json.load(f)
    return None


def map_path_for(bag_path: str, info: Optional[Dict[str, object]] = None) -> str:
    """The map recorded with a bag: ``info['map_file']`` (relative to the bag) or ``<stem>.map.json.gz``."""
    d = os.path.dirname(os.path.abspath(bag_path))
    if info and info.get("map_file"):
        p = str(info["map_file"])
        return p if os.path.isabs(p) else os.path.join(d, p)
    return os.path.splitext(os.path.abspath(bag_path))[0] + ".map.json.gz"


def read_scenario(bag_path: str, map_path: Optional[str] = None) -> ScenarioRecord:
    """Decode a whole recorded bag (raises ``BagReadError`` for a damaged bag, ``MapFormatError``
    for a bad map)."""
    reader = BagReader(bag_path)
    info = _side_info(bag_path)
    raw: List[Tuple[str, object, int]] = list(reader.messages())
    for topic, msg, _ in raw:
        if topic == TOPIC_INFO:
            info = decode_scenario_info(msg)
            break
    info = dict(info or {})
    mpath = map_path or map_path_for(bag_path, info)
    info["map_path"] = mpath
    map_data = load_map(mpath)
    frame = map_data.frame_id or "map"
    light_ids = set(map_data.light_ids())
    drops: collections.Counter = collections.Counter()
    events = []
    tracks: Dict[str, List[Tuple[float, float, float]]] = collections.defaultdict(list)
    true_lights = []
    for topic, msg, log_ns in raw:
        t = log_ns * 1e-9
        if topic == TOPIC_OBJECTS:
            res = (decode_odometry(msg, frame, default_stamp=t) if isinstance(msg, Odometry)
                   else decode_marker_objects(msg, frame, default_stamp=t))
            drops.update({f"objects.{k}": v for k, v in res.drops.items()})
            events.append((t, "objects", res.items))
            for o in res.observations:
                tracks[o.track_id].append((o.stamp, o.x, o.y))
        elif topic == TOPIC_LIGHTS:
            res = decode_marker_lights(msg, light_ids, default_stamp=t)
            drops.update({f"lights.{k}": v for k, v in res.drops.items()})
            events.append((t, "lights", res.items))
        elif topic == TOPIC_TRUE_LIGHTS:
            res = decode_marker_lights(msg, light_ids, default_stamp=t)
            true_lights.append((t, {o.light_id: o.state for o in res.lights}))
    events.sort(key=lambda e: e[0])  # stable: same-stamp messages keep file order
    true_lights.sort(key=lambda e: e[0])
    track_arrays = {}
    for tid, rows in tracks.items():
        a = np.array(sorted(rows), dtype=np.float64)
        keep = np.concatenate([[True], np.diff(a[:, 0]) > 0])
        a = a[keep]
        track_arrays[tid] = (a[:, 0], a[:, 1:3])
    name = str(info.get("name") or os.path.splitext(os.path.basename(bag_path))[0])
    return ScenarioRecord(name=name, info=info, map_data=map_data, events=events, tracks=track_arrays,
                          true_lights=true_lights, decode_drops=dict(drops))
