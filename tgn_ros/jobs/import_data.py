"""``tgn import``: real maps and recordings -> the project's map format and input bags.

    tgn import lanelet2 MAP.osm --out MAP.json.gz [--origin LAT,LON] [--projection local_cartesian|utm]
    tgn import opendrive MAP.xodr --out MAP.json.gz
    tgn import tracks TRACKS.csv --map MAP.json.gz --out BAG.mcap [--signals PHASES.csv --lane-links LANES.kml
                      --origin LAT,LON] [--objects-type markers|odometry] [--start-stamp S]
    tgn import tafbw DATASET_DIR --out DIR [--only k729_2022-03-16 ...] [--objects-type ...]
    tgn import commonroad SCENARIO.xml [...] --out DIR [--split S]
    tgn import ngsim NGSIM_DIR --out DIR [--splits train val test]

The bags carry the node's input topics (``msg_adapters.recording``) and a ``<bag>.info.json``
that names the map, so ``tgn replay BAG --metrics`` and ``tgn build-dataset --bags DIR`` work on
them as on simulated bags.  Problems with the input are errors naming the file and the check
(``tgn_ros.importers.tracks_csv``); doubts are printed as warnings.
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import List, Optional, Tuple

from ..importers.commonroad import CommonRoadImportError, import_commonroad
from ..scene.lanelet2_map import PROJECTIONS, Lanelet2ImportError, import_lanelet2
from ..importers.ngsim import import_ngsim
from ..importers.opendrive import OpenDriveImportError, import_opendrive
from ..importers.recording import import_tafbw, import_track_file, local_projector
from ..scene.map_format import MapFormatError, load_map, save_map
from ..importers.signal_phases import (SignalImportError, read_kml_lanes, read_signal_phases, signal_elements,
                                      signal_elements_summary)
from ..importers.tracks_csv import TrackCsvError


def _origin(text: Optional[str]) -> Optional[Tuple[float, float]]:
    if not text:
        return None
    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--origin expects LAT,LON, got {text!r}") from None
    return lat, lon


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tgn import", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="kind", required=True)
    p = sub.add_parser("lanelet2", help="Lanelet2 .osm map -> map file")
    p.add_argument("osm")
    p.add_argument("--out", required=True)
    p.add_argument("--origin", type=_origin, default=None, help="LAT,LON of the metric frame's origin")
    p.add_argument("--projection", choices=PROJECTIONS, default="local_cartesian")
    p = sub.add_parser("opendrive", help="OpenDRIVE .xodr map -> map file (SUMO's netconvert)")
    p.add_argument("xodr")
    p.add_argument("--out", required=True)
    p = sub.add_parser("tracks", help="INTERACTION-format track CSV -> input bag")
    p.add_argument("csv")
    p.add_argument("--map", required=True, help="map file (tgn import lanelet2) in the tracks' frame")
    p.add_argument("--out", required=True)
    p.add_argument("--signals", default=None, help="signal phases CSV (signal_group_id,timestamp_ms,movement_state)")
    p.add_argument("--lane-links", default=None, help="KML lanes with their signal groups (needs --origin)")
    p.add_argument("--origin", type=_origin, default=None)
    p.add_argument("--objects-type", choices=("markers", "odometry"), default="markers",
                   help="markers (the node's default input) or odometry (carries the tracker velocity)")
    p.add_argument("--start-stamp", type=float, default=1e9, help="UNIX seconds of timestamp_ms = 0")
    p = sub.add_parser("tafbw", help="every recording of the TAF-BW dataset folder")
    p.add_argument("root")
    p.add_argument("--out", required=True)
    p.add_argument("--only", nargs="*", default=None)
    p.add_argument("--objects-type", choices=("markers", "odometry"), default="markers")
    p = sub.add_parser("ngsim", help="the NGSIM CommonRoad scenario folder with its train / val / test splits")
    p.add_argument("root")
    p.add_argument("--out", required=True)
    p.add_argument("--splits", nargs="*", default=["train", "val", "test"])
    p.add_argument("--objects-type", choices=("markers", "odometry"), default="markers")
    p = sub.add_parser("commonroad", help="CommonRoad scenario XML -> map + input bag")
    p.add_argument("xml", nargs="+")
    p.add_argument("--out", required=True)
    p.add_argument("--objects-type", choices=("markers", "odometry"), default="markers")
    p.add_argument("--split", default=None, help="split recorded in the info (train / val / test)")
    return ap


def main(argv: Optional[List[str]] = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.kind == "lanelet2":
            m = import_lanelet2(args.osm, origin=args.origin, projection=args.projection)
            os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
            save_map(m, args.out)
            print(f"tgn import: {len(m.lanes)} lanes, {len(m.elements)} elements -> {args.out}")
        elif args.kind == "opendrive":
            m = import_opendrive(args.xodr, args.out)
            print(f"tgn import: {len(m.lanes)} lanes, {len(m.elements)} elements -> {args.out}")
        elif args.kind == "tracks":
            m = load_map(args.map)
            phases = groups = None
            if args.signals:
                if not args.lane_links or args.origin is None:
                    print("tgn import: error: --signals needs --lane-links and --origin", file=sys.stderr)
                    return 2
                lanes = read_kml_lanes(args.lane_links, local_projector(*args.origin))
                elements, groups = signal_elements(lanes, first_id=max([e.id for e in m.elements], default=0) + 1)
                m.elements.extend(elements)
                print(f"tgn import: {signal_elements_summary(elements, lanes, args.lane_links)}", file=sys.stderr)
                phases = read_signal_phases(args.signals)
                map_out = os.path.splitext(os.path.abspath(args.out))[0] + ".map.json.gz"
                save_map(m, map_out)
                map_rel = os.path.basename(map_out)
            else:
                map_rel = os.path.relpath(os.path.abspath(args.map), os.path.dirname(os.path.abspath(args.out)))
            doc = import_track_file(args.csv, m, map_rel, args.out, args.start_stamp, None, phases, groups,
                                    args.objects_type)
            for w in doc["warnings"]:
                print(f"tgn import: warning: {w}", file=sys.stderr)
            print(f"tgn import: {doc['tracks']} tracks, {doc['files']['messages']} messages -> {args.out}")
        elif args.kind == "tafbw":
            infos = import_tafbw(args.root, args.out, objects_type=args.objects_type, only=args.only,
                                 log=lambda s: print(f"tgn import: {s}", file=sys.stderr))
            print(f"tgn import: {len(infos)} recordings -> {args.out}")
        elif args.kind == "ngsim":
            infos = import_ngsim(args.root, args.out, splits=args.splits, objects_type=args.objects_type,
                                 log=lambda s: print(f"tgn import: {s}", file=sys.stderr))
            print(f"tgn import: {len(infos)} scenarios -> {args.out}")
        elif args.kind == "commonroad":
            for path in args.xml:
                doc = import_commonroad(path, args.out, objects_type=args.objects_type, split=args.split)
                for w in doc.get("warnings", []):
                    print(f"tgn import: warning: {w}", file=sys.stderr)
                print(f"tgn import: {path} -> {doc['bag']}")
    except (Lanelet2ImportError, TrackCsvError, SignalImportError, CommonRoadImportError, OpenDriveImportError,
            MapFormatError, FileNotFoundError) as exc:
        print(f"tgn import: error: {exc}", file=sys.stderr)
        return 1
    return 0
