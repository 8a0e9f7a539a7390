"""What ``tgn replay`` reads besides the messages: the side map and scenario info of a bag, and the
check that the bag's input topics can feed the node (``ReplayInputError`` otherwise).

Topic names are those of ``msg_adapters.scenario``; ``INPUT_TYPE_PARAMS`` maps a recorded input
type to the node parameter that makes the node subscribe with it.
"""
from __future__ import annotations

import json
import os
from typing import Dict, List, Optional

from msg_adapters.bag import BagReader, BagReadError
from msg_adapters.scenario import TOPIC_INFO, TOPIC_LIGHTS, TOPIC_OBJECTS, decode_scenario_info, map_path_for

# recorded input type -> the node parameter that makes the node subscribe with it
INPUT_TYPE_PARAMS = {
    (TOPIC_OBJECTS, "nav_msgs/msg/Odometry"): ("objects_type", "odometry"),
    (TOPIC_OBJECTS, "autoware_perception_msgs/msg/TrackedObjects"): ("objects_type", "autoware"),
    (TOPIC_LIGHTS, "autoware_perception_msgs/msg/TrafficLightGroupArray"): ("lights_type", "autoware"),
}
NS = 1_000_000_000


def map_candidates(bag: str, info: Optional[Dict[str, object]] = None) -> List[str]:
    """Side map files of a bag: the info's ``map_file``, ``<stem>.map.json.gz``, ``<bag>.map.json.gz``."""
    stem = bag[:-5] if bag.endswith(".mcap") else bag
    out = [map_path_for(bag, info), stem + ".map.json.gz", bag + ".map.json.gz"]
    return list(dict.fromkeys(out))


def resolve_map(bag: str, explicit: Optional[str], info: Optional[Dict[str, object]] = None) -> str:
    """``--map`` if given, else the bag's side map, else "" (= the node's shipped map)."""
    if explicit:
        return explicit
    for c in map_candidates(bag, info):
        if os.path.isfile(c):
            return c
    return ""


def read_info(bag: str) -> Dict[str, object]:
    """Scenario info: ``<bag>.info.json`` next to the bag, else ``/scenario/info`` in it, else {}."""
    side = bag + ".info.json"
    if os.path.isfile(side):
        try:
            with open(side, encoding="utf-8") as f:
                doc = json.load(f)
            return doc if isinstance(doc, dict) else {}
        except (OSError, ValueError):
            return {}
    try:
        for _, msg, _ in BagReader(bag).messages(topics=[TOPIC_INFO]):
            return decode_scenario_info(msg)
    except (BagReadError, ValueError, AttributeError):
        pass
    return {}


class ReplayInputError(ValueError):
    """The bag cannot feed the node: no input topic, or an input topic of another type."""


def _type_name(cls) -> str:
    """``pkg/msg/Type`` of a ROS message class (its module is ``pkg.msg._type``)."""
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


def check_input_topics(bag_topics: Dict[str, str], inputs: Dict[str, type]) -> None:
    """Raise ``ReplayInputError`` when ``bag_topics`` (topic -> ``pkg/msg/Type``) has none of the
    node's ``inputs`` (topic -> message class) or has one of them with another type."""
    present = [t for t in sorted(inputs) if t in bag_topics]
    if not present:
        raise ReplayInputError(f"the bag has none of the node's input topics ({', '.join(sorted(inputs))}); "
                               f"its topics: {', '.join(sorted(bag_topics)) or 'none'}")
    for topic in present:
        want = _type_name(inputs[topic])
        if bag_topics[topic] != want:
            raise ReplayInputError(f"input topic {topic} has type {bag_topics[topic]} in the bag; the node "
                                   f"expects {want} there (see the objects_type parameter)")
