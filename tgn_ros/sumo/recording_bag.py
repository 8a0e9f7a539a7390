"""A ``Recording`` of ``tgn_ros.sumo.record`` -> MCAP bag, map file and info side file.

Bag topics (log time = header stamp; stamps = ``record.EPOCH_S`` + a per-scenario offset + sim time):

* ``/scenario/info`` std_msgs/msg/String, once, JSON (see ``scenario_info``), also written as
  ``<bag>.info.json`` next to the bag;
* ``/tgn_node/input/objects`` visualization_msgs/msg/MarkerArray, every step;
* ``/tgn_node/input/traffic_lights`` MarkerArray, every step (occluded lights UNKNOWN);
* ``/ground_truth/traffic_lights`` MarkerArray, every step (true states).

The map is written as ``<bag stem>.map.json.gz`` (``map_format.save_map``).  Everything is written
to temporary names and renamed at the end, the bag last, so an existing bag means a complete
scenario.
"""
from __future__ import annotations

import json
import os
from typing import Dict

from msg_adapters.bag import BagWriter
from msg_adapters.lights import encode_marker_lights
from msg_adapters.objects import encode_marker_objects
from msg_adapters.scenario import TOPIC_INFO, TOPIC_LIGHTS, TOPIC_OBJECTS, TOPIC_TRUE_LIGHTS, encode_scenario_info
from msg_adapters.stamps import seconds_to_ns

from ..scene.map_format import save_map
from .convert_map import ConvertedMap
from .networks import NetworkSpec
from .scenario import Recording

TOPIC_TYPES = {
    TOPIC_INFO: "std_msgs/msg/String",
    TOPIC_OBJECTS: "visualization_msgs/msg/MarkerArray",
    TOPIC_LIGHTS: "visualization_msgs/msg/MarkerArray",
    TOPIC_TRUE_LIGHTS: "visualization_msgs/msg/MarkerArray",
}
INFO_FORMAT = "tgn_sumo_scenario"
INFO_VERSION = 1


def scenario_info(rec: Recording, net_spec: NetworkSpec, conv: ConvertedMap, map_file: str) -> Dict:
    """The ``/scenario/info`` JSON document."""
    spec = rec.spec
    return {
        "format": INFO_FORMAT, "version": INFO_VERSION,
        "name": spec.scenario_name, "network": net_spec.name, "split": net_spec.split,
        "seed": int(spec.seed), "density": spec.density, "halt_share": spec.halt_share,
        "generator": net_spec.generator, "network_seed": net_spec.seed,
        "duration_s": spec.duration, "warmup_s": spec.warmup, "step_s": 0.1,
        "start_stamp_ns": rec.frames[0].stamp_ns if rec.frames else None,
        "ego_track_id": rec.ego_track_id,
        "map_file": map_file, "frame_id": "map", "net_offset": list(conv.net_offset),
        "occlusion": {"fraction": spec.occlusion.fraction, "episode_s": spec.occlusion.episode_s,
                      "episodes": [{"start_ns": s, "hidden": ids} for s, ids in rec.episodes]},
        "vehicle_ids": dict(rec.vehicle_ids),
        "vehicle_types": dict(rec.vehicle_types),
        "lights": {str(lid): {"tls": l.tls_id, "edge": l.edge, "links": l.links, "through": l.through}
                   for lid, l in sorted(conv.lights.items())},
        "topics": dict(TOPIC_TYPES),
        "stats": rec.stats,
    }


def write_recording(rec: Recording, conv: ConvertedMap, net_spec: NetworkSpec, bag_path: str) -> Dict:
    """Write map, info side file and bag (temp names, renamed at the end, bag last).

    Returns the info dict (with ``bag_bytes``/``map_bytes``/``messages`` added under ``files``).
    """
    stem = bag_path[:-5] if bag_path.endswith(".mcap") else bag_path
    map_path, info_path = stem + ".map.json.gz", bag_path + ".info.json"
    os.makedirs(os.path.dirname(os.path.abspath(bag_path)), exist_ok=True)
    save_map(conv.map, map_path)
    info = scenario_info(rec, net_spec, conv, os.path.basename(map_path))
    text = json.dumps(info, sort_keys=True)
    tmp_bag = bag_path + ".partial"
    for stale in (tmp_bag, tmp_bag + ".part"):
        if os.path.exists(stale):
            os.remove(stale)
    positions = {e.id: (float(e.position[0]), float(e.position[1])) for e in conv.map.elements}
    light_pos = {lid: positions[lid] for lid in conv.lights}
    n_msgs = 0
    info_msg = encode_scenario_info(text)
    with BagWriter(tmp_bag) as writer:  # an exception leaves <tmp>.part behind, never the bag
        for topic, type_str in TOPIC_TYPES.items():
            if topic != TOPIC_INFO or info_msg is not None:
                writer.add_topic(topic, type_str)
        if info_msg is not None and rec.frames:
            writer.write(TOPIC_INFO, info_msg, seconds_to_ns(rec.frames[0].stamp))
            n_msgs += 1
        for fr in rec.frames:
            t = fr.stamp
            log_ns = seconds_to_ns(t)  # exactly the header stamp the encoders write
            writer.write(TOPIC_OBJECTS, encode_marker_objects(fr.objects, t, "map", ended=fr.ended), log_ns)
            writer.write(TOPIC_LIGHTS, encode_marker_lights(rec.input_lights(fr), t, "map", positions=light_pos), log_ns)
            writer.write(TOPIC_TRUE_LIGHTS, encode_marker_lights(fr.lights, t, "map", positions=light_pos), log_ns)
            n_msgs += 3
    info["files"] = {"bag_bytes": os.path.getsize(tmp_bag), "map_bytes": os.path.getsize(map_path),
                     "messages": n_msgs, "info_topic": info_msg is not None}
    with open(info_path + ".tmp", "w", encoding="utf-8") as f:
        json.dump(info, f, indent=1, sort_keys=True)
    os.replace(info_path + ".tmp", info_path)
    os.replace(tmp_bag, bag_path)
    return info


