"""The parameters of ``tgn_node`` (ROS-free): name, default, description, range or choices,
which can change while the node runs, and what they configure (graph limits, input bounds, the
kinematic fallback).  ``tgn_ros.ros`` declares them with rclpy descriptors built from these.
The graph, history and velocity-source parameters (``MODEL_PARAMS``) default to the model's
own configuration (``model_parameters``); a value given explicitly overrides the model's
(``startup_overrides``), with a start-up warning naming both (``model_config_log``).
``model_classes`` names the classes the model predicts (the graph's ``vehicle_classes``; the
other tracked objects get the map-based predictor's paths, ``tgn_ros.predictor``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import AbstractSet, Dict, List, Mapping, Optional, Tuple

from msg_adapters.node_types import LIGHT_MESSAGE_TYPES, OBJECT_MESSAGE_TYPES

from ..config import GraphSpec, HistorySpec, PipelineConfig
from ..model.kinematic_fallback import FallbackSpec
from ..model.precision import PRECISIONS
from ..scene.driving_side import DRIVING_SIDE_CHOICES
from ..scene.lanelet2_map import PROJECTIONS
from ..scene.map_format import MapData
from ..tracking.input_checks import InputBounds
from .cycle_trigger import TRIGGERS


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: object
    description: str
    low: Optional[float] = None
    high: Optional[float] = None
    choices: Optional[tuple] = None


# in the description of the parameters of MODEL_PARAMS (their ParamSpec default: the shipped model's value)
FROM_MODEL = ("(default: the model's own value, from its metadata; a value given explicitly overrides it, with a "
              "start-up warning)")

PARAMS = (
    ParamSpec("model_path", "", "TorchScript model file (tgn export); empty = the shipped tgn_ros/data/model.pt"),
    ParamSpec("inference_backend", "auto", "auto (ONNX Runtime when the model runs on the CPU and an ONNX file of "
              "the same model lies beside model_path, model.pt -> model.onnx, as for the shipped model; else "
              "TorchScript), torchscript, or onnx: ONNX Runtime on the CPU runs model_path if it ends in .onnx, else "
              "the .onnx beside it (tgn export --format onnx)",
              choices=("auto", "torchscript", "onnx")),
    ParamSpec("device", "cpu", "where the TorchScript model runs: cpu, cuda, cuda:N (a CUDA build of torch on a "
              "machine with a GPU; the node stops at start-up when it has none) or auto (the first GPU if torch "
              "sees one, else cpu); the pipeline and the outputs stay on the CPU; inference_backend onnx: cpu only"),
    ParamSpec("map_path", "", "tgn_map file (.json / .json.gz), or a Lanelet2 map (.osm, as Autoware's "
              "lanelet2_map.osm): converted at start-up and cached (map_cache_dir), its coordinates from "
              "map_origin_lat / map_origin_lon or its local_x / local_y tags; empty = the shipped "
              "tgn_ros/data/demo_map.json.gz"),
    ParamSpec("map_origin_lat", 0.0, "deg: a Lanelet2 map_path's lat/lon are projected (map_projection) around "
              "map_origin_lat / map_origin_lon; both 0.0 = not set: the map's local_x / local_y tags (Autoware "
              "maps), and a map without them stops the node at start-up", -90.0, 90.0),
    ParamSpec("map_origin_lon", 0.0, "deg: the origin's longitude (map_origin_lat)", -180.0, 180.0),
    ParamSpec("map_projection", "local_cartesian", "projection of a Lanelet2 map_path's lat/lon around the "
              "origin: local_cartesian (lanelet2's LocalCartesianProjector) or utm (metres from the origin's UTM "
              "coordinates)", choices=PROJECTIONS),
    ParamSpec("map_cache_dir", "", "folder of the converted Lanelet2 maps (tgn_map files keyed by the .osm's "
              "content hash and the projection settings); empty = next to the .osm when its folder is writable, "
              "else $XDG_CACHE_HOME/tgn_ros (~/.cache/tgn_ros)"),
    ParamSpec("fixed_frame", "map", "frame of every input and output; inputs in other frames are dropped"),
    ParamSpec("rate_hz", 2.0, "prediction cycles per second (node clock); cycle_trigger objects: the most per second",
              0.01, 100.0),
    ParamSpec("cycle_trigger", "timer", "timer: a cycle every 1 / rate_hz s, stamped with the node clock; objects: "
              "a cycle when an objects message arrives, stamped with its stamp, at most rate_hz per second (a "
              "message stamped less than 1 / rate_hz, less 5 %, after the last cycle's stamp starts none)",
              choices=TRIGGERS),
    ParamSpec("max_light_age", HistorySpec.max_light_age, "s: a light state older than this counts as UNKNOWN "
              f"{FROM_MODEL}", 0.0, 3600.0),
    ParamSpec("max_track_age", HistorySpec.max_track_age, "s without an observation before a track expires "
              f"{FROM_MODEL}", 0.0, 3600.0),
    ParamSpec("use_input_velocity", HistorySpec.input_velocity, "use the tracker's velocity where the objects "
              "input carries one (Odometry, Autoware); false = estimate every velocity from the positions, as "
              f"the shipped model's training data does {FROM_MODEL}"),
    ParamSpec("ego_id", "", "track id of the self-driving vehicle (centre of the ego_radius filter): a track of "
              "~/input/objects, or the id ~/input/ego_odometry observations get; empty = none"),
    ParamSpec("qos_depth", 50, "history depth of the input subscriptions (50: 2.5 s of a 20 Hz input "
              "while a cycle holds the executor)", 1, 10000),
    ParamSpec("qos_reliability", "best_effort", "input subscription reliability: best_effort matches both "
              "RELIABLE and BEST_EFFORT publishers; reliable matches only RELIABLE ones",
              choices=("reliable", "best_effort")),
    ParamSpec("output_qos_depth", 10, "history depth of the output publishers (RELIABLE)", 1, 10000),
    ParamSpec("output_durability", "volatile", "durability of the four prediction outputs: transient_local "
              "keeps the latest output_qos_depth messages for late-joining TRANSIENT_LOCAL subscribers",
              choices=("volatile", "transient_local")),
    ParamSpec("torch_threads", 1, "torch intra-op threads for inference (0 = torch default)", 0, 256),
    ParamSpec("element_actor_radius", GraphSpec.element_actor_radius, "m: traffic element <-> actor edges when "
              f"closer than this {FROM_MODEL}", 0.0, 1e4),
    ParamSpec("ego_radius", GraphSpec.ego_radius, "m: actors farther than this from the ego vehicle are dropped "
              f"{FROM_MODEL}", 0.0, 1e6),
    ParamSpec("max_actors", GraphSpec.max_actors, "hard cap on actors per graph (nearest to the ego kept) "
              f"{FROM_MODEL}", 1, 100000),
    ParamSpec("position_margin", 1000.0, "m: objects farther than this outside the map's extent are dropped "
              "(implausible_position)", 0.0, 1e7),
    ParamSpec("max_object_size", 50.0, "m: objects longer or wider than this are dropped (implausible_size)",
              0.1, 1e4),
    ParamSpec("max_speed", 100.0, "m/s: objects with a faster input velocity are dropped (implausible_speed)",
              0.1, 1e5),
    ParamSpec("max_objects_per_message", 1000, "an objects message with more entries is rejected whole, "
              "before it is decoded (message_too_large); lights messages: this or twice the map's lights",
              1, 1000000),
    ParamSpec("max_stamp_skew", 0.5, "s: /diagnostics WARN when input stamps lag or lead the node clock by "
              "more than this; inputs stamped more than this ahead of it are dropped (future_stamp)", 0.0, 3600.0),
    ParamSpec("cycle_budget", 0.0, "s: when a cycle takes longer, the next cycles keep fewer actors (nearest "
              "to the ego first) until cycles fit again; 0 = off (every cycle keeps up to max_actors)", 0.0, 60.0),
    ParamSpec("objects_coalesce", False, "when objects messages wait in the input queue, decode only the newest "
              "(objects.coalesced): for one publisher sending snapshots of every track (a tracker); with "
              "several publishers or partial messages on the topic it would drop their tracks"),
    ParamSpec("objects_backlog_window", 0.3, "s: when objects messages wait in the input queue, those stamped more "
              "than this before the newest waiting one are skipped undecoded (objects.stale); 0 = off", 0.0, 60.0),
    ParamSpec("objects_type", "markers", "message type of ~/input/objects", choices=tuple(OBJECT_MESSAGE_TYPES)),
    ParamSpec("lights_type", "markers", "message type of ~/input/traffic_lights", choices=tuple(LIGHT_MESSAGE_TYPES)),
    ParamSpec("light_min_confidence", 0.0, "lights_type autoware: light elements less confident than this "
              "count as UNKNOWN (the model infers the state)", 0.0, 1.0),
    ParamSpec("node_bucket", 16, "the model runs on graphs padded to a multiple of this many nodes "
              "(new input shapes cost slow runs); 1 = no padding", 1, 4096),
    ParamSpec("edge_bucket", 128, "the same for edges (padding edges are self-loops on a padding node)", 1, 1 << 20),
    ParamSpec("serialize_outputs", True, "publish the outputs as CDR bytes built with numpy (msg_adapters.cdr, "
              "~20x faster); false = rclpy message objects (same content)"),
    ParamSpec("map_encoder_precision", "auto", "CNN precision: auto = bfloat16 where the CPU has AMX / "
              "AVX512-BF16, else float32", choices=PRECISIONS),
    ParamSpec("max_predicted_accel", FallbackSpec.max_accel, "m/s^2: a predicted path that gets farther than a "
              "vehicle accelerating at this rate is replaced by constant velocity (output.fallback_implausible); "
              "0 = off", 0.0, 100.0),
    ParamSpec("max_lateral_accel", FallbackSpec.max_lateral_accel, "m/s^2: a predicted path that turns harder "
              "than this at its speed (v |d heading / dt|) is replaced by constant velocity "
              "(output.fallback_implausible); 0 = off", 0.0, 100.0),
    ParamSpec("standing_speed", FallbackSpec.standing_speed, "m/s: a vehicle standing (slower than this, seen "
              "one cycle before too) with no traffic element in its graph is predicted to keep standing "
              "(output.fallback_standing); 0 = off", 0.0, 10.0),
    ParamSpec("mode_fallback_votes", FallbackSpec.mode_votes, "a K-mode model: a vehicle gets constant velocity "
              "when its most likely mode fails max_predicted_accel / max_lateral_accel or this many of its modes "
              "do (1 = any, 0 = the most likely alone); the failing modes of the others are dropped (the rest "
              "renormalised)", 0, 64),
    ParamSpec("model_classes", "", "comma-separated object classes the model predicts (its graph's actors, e.g. "
              "car,truck,bus); every other tracked object, and every one the graph leaves out (parked, beyond "
              "max_actors, dropped by its filters), gets the map-based predictor's paths; empty = the model's own "
              "vehicle classes (the shipped model's: " + ",".join(GraphSpec.vehicle_classes) + ")"),
    ParamSpec("cv_blend", True, "blend the model's paths with constant velocity by the speed-dependent weights "
              "fitted on validation and stored in the model (tgn fit-cv-blend); false = the model's own paths; "
              "a model without weights is not blended"),
    ParamSpec("off_map_fallback", FallbackSpec.off_map, "constant velocity for actors whose map raster shows "
              "no vehicle lane (output.fallback_off_map)"),
    ParamSpec("driving_side", "auto", "which side of the road traffic keeps to: auto (the map's driving_side), "
              "right or left (overrides the map's); on the left the model, trained on right-hand traffic, sees "
              "the scene mirrored (y -> -y) and its outputs are mirrored back into the map frame",
              choices=DRIVING_SIDE_CHOICES),
)


# node parameter -> (PipelineConfig section, field) of the model's configuration it sets: its
# default is the model's value (model_parameters); given explicitly, it overrides the model's
MODEL_PARAMS = {
    "element_actor_radius": ("graph", "element_actor_radius"),
    "ego_radius": ("graph", "ego_radius"),
    "max_actors": ("graph", "max_actors"),
    "max_light_age": ("history", "max_light_age"),
    "max_track_age": ("history", "max_track_age"),
    "use_input_velocity": ("history", "input_velocity"),
}


# parameters a running node accepts through the parameter service; the others are read-only
# (they shape the subscriptions, the model or the history buffers: restart the node)
RUNTIME_PARAMS = frozenset({
    "rate_hz", "ego_id", "element_actor_radius", "ego_radius", "max_actors", "position_margin",
    "max_object_size", "max_speed", "max_objects_per_message", "max_stamp_skew", "cycle_budget",
    "max_predicted_accel", "max_lateral_accel", "off_map_fallback", "standing_speed", "objects_backlog_window",
    "mode_fallback_votes",
})


def invalid_choice(prm: Mapping[str, object]) -> Optional[str]:
    """Why a parameter with choices has a value outside them (the first such), else None."""
    for p in PARAMS:
        if p.choices and prm[p.name] not in p.choices:
            return f"parameter {p.name!r}: {prm[p.name]!r} is not one of {list(p.choices)}"
    return None


def fallback_spec(prm: Mapping[str, object]) -> FallbackSpec:
    """The kinematic fallback of the node parameters ``max_predicted_accel`` / ``max_lateral_accel`` /
    ``off_map_fallback`` / ``standing_speed`` / ``mode_fallback_votes``."""
    return FallbackSpec(max_accel=float(prm["max_predicted_accel"]),
                        max_lateral_accel=float(prm["max_lateral_accel"]), off_map=bool(prm["off_map_fallback"]),
                        standing_speed=float(prm["standing_speed"]), mode_votes=int(prm["mode_fallback_votes"]))


def input_bounds(map_data: MapData, prm: Mapping[str, object]) -> InputBounds:
    """Plausibility bounds of observations: the map's extent plus ``position_margin``,
    ``max_object_size``, ``max_speed``."""
    return InputBounds.around(map_data.bounds(), float(prm["position_margin"]),
                              max_size=float(prm["max_object_size"]), max_speed=float(prm["max_speed"]))


def graph_config(config: PipelineConfig, prm: Mapping[str, object], cap: Optional[int]) -> PipelineConfig:
    """``config`` with the graph thresholds of ``prm`` and the actor cap (``cap``, None =
    ``max_actors``)."""
    g = dataclasses.replace(config.graph, element_actor_radius=float(prm["element_actor_radius"]),
                            ego_radius=float(prm["ego_radius"]),
                            max_actors=int(prm["max_actors"]) if cap is None else cap)
    return dataclasses.replace(config, graph=g)


def class_list(value: str) -> Tuple[str, ...]:
    """The class names of a comma-separated parameter value (lower case, blanks and repeats left out)."""
    return tuple(dict.fromkeys(c.strip().lower() for c in str(value).split(",") if c.strip()))


def model_parameters(config: PipelineConfig) -> Dict[str, object]:
    """The values of the ``MODEL_PARAMS`` parameters in a model's ``config`` (its metadata), typed
    as their ``ParamSpec`` defaults: the node declares them with these defaults; and
    ``model_classes``: the model's vehicle classes, comma-separated (``startup_overrides``
    compares a given ``model_classes`` with them)."""
    d = config.to_dict()
    kind = {p.name: type(p.default) for p in PARAMS}
    out = {name: kind[name](d[section][key]) for name, (section, key) in MODEL_PARAMS.items()}
    out["model_classes"] = ",".join(config.graph.vehicle_classes)
    return out


def startup_overrides(prm: Mapping[str, object], model_values: Mapping[str, object]) -> Dict[str, Dict[str, object]]:
    """The ``MODEL_PARAMS`` parameters of ``prm`` whose values differ from the model's
    (``model_values``, of ``model_parameters``) as ``{"graph_overrides": ..., "history_overrides":
    ...}`` for ``Predictor`` (empty dicts when the node keeps the model's configuration), and the
    graph's ``vehicle_classes`` when ``model_classes`` names other classes than the model's."""
    out: Dict[str, Dict[str, object]] = {"graph_overrides": {}, "history_overrides": {}}
    for name, (section, key) in MODEL_PARAMS.items():
        if prm[name] != model_values[name]:
            out[f"{section}_overrides"][key] = prm[name]
    classes = class_list(prm.get("model_classes", ""))
    if classes and set(classes) != set(class_list(model_values.get("model_classes", ""))):
        out["graph_overrides"]["vehicle_classes"] = classes  # the graph's actors: the classes given
    return out


def model_config_log(prm: Mapping[str, object], model_values: Mapping[str, object],
                     given: AbstractSet[str]) -> Tuple[List[str], str]:
    """The start-up log of the ``MODEL_PARAMS`` parameters: (one WARN line per parameter whose
    value differs from the model's, naming both; the INFO line of those that keep the model's
    value, saying which were given explicitly).  ``given``: the names in the node's parameter
    overrides (a params file, ``-p``, ``parameter_overrides``)."""
    warnings = [f"parameter {name}: {prm[name]!r} overrides the model's {model_values[name]!r} (the value in its "
                "metadata, which it was trained with)"
                for name in MODEL_PARAMS if prm[name] != model_values[name]]
    kept = [name for name in MODEL_PARAMS if prm[name] == model_values[name]]
    parts = [f"{name} {prm[name]!r}" + (" (given, the same)" if name in given else "") for name in kept]
    info = ("graph and history settings from the model's metadata: " + ", ".join(parts)) if parts else ""
    return warnings, info
