"""Real recordings -> a map file and input bags the node, ``tgn replay`` and ``tgn build-dataset`` read.

``import_track_file`` turns one INTERACTION-format track file (plus, optionally, signal phases
with their lane links) into ``<out>.mcap`` + ``<out>.mcap.info.json`` next to a map file.
``import_tafbw`` does that for every recording of the TAF-BW dataset folder layout
(``datasets/maps/<location>_<date>.osm``, ``datasets/recorded_trackfiles/<location>_<date>/``
with ``meta_data.csv``, ``vehicle_tracks_NNN.csv`` and, where the signals were recorded,
``signal_phases_NNN.csv`` and ``<location>_map.kml``).

TAF-BW splits (``info["split"]``, read by ``tgn build-dataset``): the k729 recordings are
``val``, the k733 ones ``test``, so nothing is tuned on the intersection that is scored.

TAF-BW alignment (measured, left as recorded): moving vehicles (> 2 m/s) lie a median 0.93 m
(k729 2022-03-16) and 0.74 m (k733 2020-09-15) from the nearest vehicle centreline of the
dataset's Lanelet2 maps in the recordings' frame.  The offset is in the data, not the projection:
it grows with the distance from the published origin (k729: 0.2 m within 15 m, 1.4 m at 30-45 m),
the tracks fit the maps after a rotation about the origin of +1.4 degrees (k729) / +1.2 degrees
(k733 2020) and a shift under 0.7 m (fitted on half of the tracks, the other half then 0.37 m /
0.38 m from the centrelines), different per site, whereas the projections differ far less
(``utm`` instead of ``local_cartesian``: a 0.42 degree grid rotation, the same at both sites,
0.82 m / 0.65 m; the dataset's scaled spherical Mercator: scale within 0.2 %).  The importer keeps
the recorded frame (a rotation fitted on the scored data would tune to it).  The k733 2018-05-02
tracks fit their map worse still (a third within 5 m of a matching lane).
"""
from __future__ import annotations

import csv
import datetime as _dt
import glob
import os
from dataclasses import replace
from typing import Dict, List, Optional, Tuple

from lanelet2.core import GPSPoint
from lanelet2.io import Origin
from lanelet2.projection import LocalCartesianProjector

from msg_adapters.recording import InputFrame, write_input_bag

from ..config import GraphSpec
from ..scene.lanelet2_map import import_lanelet2
from ..scene.map_format import MapData, save_map
from .signal_phases import (SignalPhases, element_states, read_kml_lanes, read_signal_phases, signal_elements,
                            signal_elements_summary)
from .tracks_csv import check_tracks, read_tracks_csv, tracks_to_observations

INFO_FORMAT = "tgn_imported_recording"
TAFBW_SPLITS = {"k729": "val", "k733": "test"}
DEFAULT_EPOCH_S = 1_000_000_000.0


def read_meta(path: str) -> Dict[str, Dict[str, str]]:
    """``meta_data.csv`` rows by zero-padded recording id ("000")."""
    with open(path, newline="", encoding="utf-8") as f:
        return {str(r["id"]).zfill(3): r for r in csv.DictReader(f)}


def start_stamp(meta: Optional[Dict[str, str]]) -> float:
    """UNIX seconds of the recording start from ``date`` + ``startTime`` + ``timeZone`` (GMT+k),
    else ``DEFAULT_EPOCH_S``."""
    if not meta:
        return DEFAULT_EPOCH_S
    try:
        tz = str(meta.get("timeZone", "GMT+0")).upper().replace("GMT", "") or "+0"
        t = _dt.datetime.strptime(f"{meta['date']} {meta['startTime']}", "%Y-%m-%d %H:%M:%S.%f")
        t = t.replace(tzinfo=_dt.timezone(_dt.timedelta(hours=int(tz))))
        return t.timestamp()
    except (KeyError, ValueError):
        return DEFAULT_EPOCH_S


def local_projector(lat: float, lon: float):
    """``to_xy(lat, lon) -> (x, y)`` in the local Cartesian frame around (lat, lon)."""
    proj = LocalCartesianProjector(Origin(lat, lon))

    def to_xy(la: float, lo: float) -> Tuple[float, float]:
        p = proj.forward(GPSPoint(la, lo, 0.0))
        return float(p.x), float(p.y)

    return to_xy


def import_track_file(tracks_csv: str, map_data: MapData, map_file: str, out_bag: str,
                      start_stamp_s: float = DEFAULT_EPOCH_S, info: Optional[Dict[str, object]] = None,
                      phases: Optional[SignalPhases] = None, element_groups: Optional[Dict[int, List[int]]] = None,
                      objects_type: str = "markers") -> Dict[str, object]:
    """One track file -> ``out_bag`` (input topics; with ``phases`` also the light topics, the same
    states on the input and the ground-truth topic).  ``map_file``: the map's path relative to the
    bag's folder, recorded in the info.  Returns the info document (with ``warnings``)."""
    tbl = read_tracks_csv(tracks_csv)
    warnings = check_tracks(tbl, map_data)
    vehicle_classes = set(GraphSpec().vehicle_classes)
    if objects_type == "odometry":
        others = sorted({c for c in tbl.cls if c not in vehicle_classes})
        if others:
            warnings.append(f"{tracks_csv}: nav_msgs/Odometry carries no object class (the node reads every "
                            f"odometry track as a vehicle): {', '.join(others)} tracks left out")
    frames = []
    t0_ns = int(round(start_stamp_s * 1e9))
    for stamp_ns, obs, ended in tracks_to_observations(tbl, start_stamp_s, map_data.frame_id or "map"):
        if objects_type == "odometry":
            obs = [o for o in obs if o.object_class in vehicle_classes]
        fr = InputFrame(stamp_ns, obs, ended)
        if phases is not None and element_groups:
            states = element_states(element_groups, phases, (stamp_ns - t0_ns) / 1e6)
            fr = replace(fr, lights=states, true_lights=dict(states))
        frames.append(fr)
    doc = dict(info or {})
    doc.update({"format": INFO_FORMAT, "version": 1, "map_file": map_file,
                "frame_id": map_data.frame_id or "map", "source": os.path.basename(tracks_csv),
                "start_stamp_ns": frames[0].stamp_ns if frames else None,
                "tracks": int(len(set(tbl.track_id.tolist()))), "rows": len(tbl),
                "tracker_velocity": tbl.vx is not None, "objects_type": objects_type,
                "signals": phases is not None, "warnings": warnings})
    doc.setdefault("name", os.path.splitext(os.path.basename(out_bag))[0])
    positions = {e.id: (float(e.position[0]), float(e.position[1])) for e in map_data.elements}
    files = write_input_bag(out_bag, frames, doc, light_positions=positions, frame_id=map_data.frame_id or "map",
                            objects_type=objects_type)
    doc["files"] = files
    return doc


def import_tafbw(root: str, out_dir: str, objects_type: str = "markers",
                 only: Optional[List[str]] = None, log=print) -> List[Dict[str, object]]:
    """Every TAF-BW recording under ``root`` (the dataset's ``datasets`` folder or its parent)
    -> ``out_dir/<location>_<date>/{map.json.gz, vehicle_tracks_NNN.mcap}``; returns the infos."""
    base = os.path.join(root, "datasets") if os.path.isdir(os.path.join(root, "datasets")) else root
    rec_root = os.path.join(base, "recorded_trackfiles")
    if not os.path.isdir(rec_root):
        raise FileNotFoundError(f"{root!r}: no recorded_trackfiles folder (expected the TAF-BW 'datasets' layout)")
    infos = []
    for rec_dir in sorted(glob.glob(os.path.join(rec_root, "*"))):
        rec = os.path.basename(rec_dir)
        if only and rec not in only:
            continue
        location = rec.split("_")[0].lower()
        map_osm = os.path.join(base, "maps", rec + ".osm")
        meta = read_meta(os.path.join(rec_dir, "meta_data.csv"))
        first = next(iter(meta.values()))
        lat, lon = float(first["originLat"]), float(first["originLon"])
        m = import_lanelet2(map_osm, origin=(lat, lon), name=rec)
        groups = None
        phases_files = sorted(glob.glob(os.path.join(rec_dir, "signal_phases_*.csv")))
        kml = sorted(glob.glob(os.path.join(rec_dir, "*.kml")))
        if phases_files and kml:
            lanes = read_kml_lanes(kml[0], local_projector(lat, lon))
            first_id = max([e.id for e in m.elements], default=0) + 1
            elements, groups = signal_elements(lanes, first_id=first_id)
            m.elements.extend(elements)
            log(f"{rec}: {signal_elements_summary(elements, lanes, os.path.basename(kml[0]))}")
        out_rec = os.path.join(out_dir, rec)
        os.makedirs(out_rec, exist_ok=True)
        save_map(m, os.path.join(out_rec, "map.json.gz"))
        for csv_path in sorted(glob.glob(os.path.join(rec_dir, "vehicle_tracks_*.csv"))):
            num = os.path.splitext(csv_path)[0].rsplit("_", 1)[-1]
            phases = None
            ph = os.path.join(rec_dir, f"signal_phases_{num}.csv")
            if groups is not None and os.path.isfile(ph):
                phases = read_signal_phases(ph)
            info = {"name": f"{rec}_{num}", "dataset": "TAF-BW", "location": location,
                    "split": TAFBW_SPLITS.get(location, "test"), "recording": rec}
            doc = import_track_file(csv_path, m, "map.json.gz", os.path.join(out_rec, f"vehicle_tracks_{num}.mcap"),
                                    start_stamp(meta.get(num)), info, phases, groups, objects_type)
            for w in doc["warnings"]:
                log(f"warning: {w}")
            infos.append(doc)
            log(f"{rec}/{num}: {doc['tracks']} tracks, {doc['files']['messages']} messages, "
                f"signals {'yes' if phases is not None else 'no'}")
    return infos
