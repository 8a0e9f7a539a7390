"""CommonRoad scenario XML (format 2020a, read with ``commonroad-io``) -> a map file and an input bag.

``import_commonroad(xml, out_dir)`` writes ``<scenario id>.mcap`` + ``<scenario id>.mcap.info.json``
(``msg_adapters.recording.write_input_bag``) and ``<scenario id>.map.json.gz`` (``tgn_ros.scene.map_format``)
into ``out_dir``.  Coordinates are the scenario's own metric frame (CommonRoad scenarios are
Cartesian already; nothing is projected); the map's ``frame_id`` is ``map``.

The lanelet network becomes the map (``tgn_ros.importers.commonroad_map``: lanes, turn regions,
light and sign elements); the dynamic obstacles become the tracks and the light cycles the light
states of every frame (``tgn_ros.importers.commonroad_scenario``).

Plausibility checks (``tracks_csv.check_tracks`` on the tracks): orientation against the direction
of motion over moving samples (an error naming degrees-as-radians when that explains it), and a
warning with the share of vehicle samples far outside the map.  A non-finite or missing position /
orientation is an error naming the obstacle and time step.  Every problem is a
``CommonRoadImportError`` naming the file; nothing is written then.

Info document (``<bag>.info.json`` and ``/scenario/info``): the keys of
``tgn_ros.importers.recording.import_track_file`` plus ``dataset`` ("NGSIM (CommonRoad)" for the
NGSIM maps US101 / Lankershim / Peachtree, else "CommonRoad"), ``location`` (from the scenario
id's map name), ``scenario_id``, ``dt``, ``split`` (when given; ``tgn build-dataset`` reads a
missing split as train); the returned document also has ``bag`` (its path) and ``files``.
"""
from __future__ import annotations

import math
import os
from dataclasses import replace
from typing import Dict, Optional, Tuple

from msg_adapters.recording import OBJECTS_TYPES, InputFrame, write_input_bag

from ..scene.map_format import save_map
from .commonroad_map import convert_map
from .commonroad_scenario import CommonRoadImportError, light_states, obstacle_table, read_scenario_xml
from .recording import DEFAULT_EPOCH_S, INFO_FORMAT
from .tracks_csv import TrackCsvError, check_tracks, tracks_to_observations

NGSIM_LOCATIONS = {"US101": "US101", "Lanker": "Lankershim", "Lankershim": "Lankershim",
                   "Peach": "Peachtree", "Peachtree": "Peachtree"}


def _location(scenario) -> Tuple[str, str]:
    """(dataset, location) from the scenario id's map name."""
    name = str(getattr(scenario.scenario_id, "map_name", "") or "")
    if name in NGSIM_LOCATIONS:
        return "NGSIM (CommonRoad)", NGSIM_LOCATIONS[name]
    return "CommonRoad", name


def import_commonroad(xml_path: str, out_dir: str, objects_type: str = "markers",
                      split: Optional[str] = None) -> dict:
    """One CommonRoad scenario -> ``out_dir/<id>.mcap`` (+ ``.mcap.info.json``) and ``<id>.map.json.gz``.

    Returns the info document (module docstring) with ``bag`` (the bag path) and ``warnings``;
    raises ``CommonRoadImportError`` (nothing is written then).
    """
    if objects_type not in OBJECTS_TYPES:
        raise CommonRoadImportError(f"objects_type must be one of {sorted(OBJECTS_TYPES)}, got {objects_type!r}")
    scenario, _ = read_scenario_xml(xml_path)
    dt = float(scenario.dt)
    if not (math.isfinite(dt) and dt > 0):
        raise CommonRoadImportError(f"CommonRoad scenario {xml_path!r}: time step size {dt!r} is not positive")
    map_data, warnings, light_state_of = convert_map(xml_path, scenario)
    tbl, obs_warnings = obstacle_table(xml_path, scenario)
    warnings += obs_warnings
    try:
        warnings += check_tracks(tbl, map_data)
        observations = tracks_to_observations(tbl, DEFAULT_EPOCH_S, map_data.frame_id)
    except TrackCsvError as exc:
        raise CommonRoadImportError(str(exc)) from None
    light_ids = map_data.light_ids()
    base_ns = int(round(DEFAULT_EPOCH_S * 1e9))
    frames = []
    for stamp_ns, obs, ended in observations:
        fr = InputFrame(stamp_ns, obs, ended)
        if light_ids:
            step = int(round((stamp_ns - base_ns) * 1e-9 / dt))
            states = light_states(scenario, light_state_of, step)
            fr = replace(fr, lights=states, true_lights=dict(states))
        frames.append(fr)
    sid = str(scenario.scenario_id)
    os.makedirs(out_dir, exist_ok=True)
    bag = os.path.join(out_dir, f"{sid}.mcap")
    map_file = f"{sid}.map.json.gz"
    dataset, location = _location(scenario)
    doc: Dict[str, object] = {
        "format": INFO_FORMAT, "version": 1, "name": sid, "scenario_id": sid, "dataset": dataset,
        "location": location, "map_file": map_file, "frame_id": map_data.frame_id,
        "source": os.path.basename(xml_path), "dt": dt, "start_stamp_ns": frames[0].stamp_ns,
        "tracks": int(len(set(tbl.track_id.tolist()))), "rows": len(tbl), "tracker_velocity": tbl.vx is not None,
        "objects_type": objects_type, "signals": bool(light_ids),
        "light_state_map": "green GREEN, yellow YELLOW, red and red_yellow RED, inactive UNKNOWN",
        "warnings": warnings}
    if split is not None:
        doc["split"] = split
    save_map(map_data, os.path.join(out_dir, map_file))
    positions = {e.id: (float(e.position[0]), float(e.position[1])) for e in map_data.elements}
    doc["files"] = write_input_bag(bag, frames, doc, light_positions=positions, frame_id=map_data.frame_id,
                                   objects_type=objects_type)
    doc["bag"] = bag
    return doc
