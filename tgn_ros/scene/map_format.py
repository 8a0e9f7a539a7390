"""The project's own map file format (``tgn_map``, version 1), its loader and writer.

A map is one JSON document (optionally gzip-compressed, ``.json.gz``)::

    {
      "format": "tgn_map",            # required, literal
      "version": 1,                   # required, integer; this loader reads version 1
      "name": "demo_grid",            # free text
      "frame_id": "map",              # frame of every coordinate below
      "lanes": [                      # every lane, vehicle or not, normal or junction-internal
        {"id": "e1_0",                # unique string
         "centerline":     [[x, y], ...],   # >= 2 points, metres, direction of travel
         "left_boundary":  [[x, y], ...],   # >= 2 points
         "right_boundary": [[x, y], ...],   # >= 2 points
         "allows_vehicles": true,           # vehicle motion path (raster channel 6)
         "left_is_marker": true,            # left boundary is a painted lane marker (channel 4)
         "right_is_marker": false,          # right boundary is a painted lane marker (channel 5)
         "turn": "left" | "right" | "straight" | null}   # junction-internal lanes only
      ],
      "turn_regions": [               # filled polygons (channels 1 and 2)
        {"turn": "left" | "right", "polygon": [[x, y], ...]}   # >= 3 points
      ],
      "elements": [                   # traffic elements (graph nodes)
        {"id": 7,                     # unique integer; lights are addressed by it in the input
         "kind": "traffic_light" | "stop_sign" | "yield_sign",
         "position": [x, y],          # the element (stop line of its approach)
         "control_regions": [{"start": [x, y], "end": [x, y]}, ...],  # >= 1
         "source": "free text, e.g. SUMO tls id and link indices"}
      ],
      "projection": {                 # optional: how the metric frame relates to WGS84
        "type": "local_cartesian" | "utm",  # (tgn import of a lat/lon Lanelet2 map writes it;
        "origin_lat": 49.01, "origin_lon": 8.43}  # tracks in the same frame line up with it)
    }

Heading of an element = direction of the mean of its control-region unit vectors
(end - start, each normalised first so a long region does not dominate; paper 3.1).

Raster channels drawn from a map (``tgn_ros.scene.rasterizer``), in this order:
0 all lane boundaries, 1 left-turn region, 2 right-turn region, 3 all motion paths (all lane
centrelines), 4 left lane-marker boundaries, 5 right lane-marker boundaries, 6 vehicle motion
paths (centrelines of lanes that allow vehicles).

Any problem while loading raises ``MapFormatError`` whose message names the file and the field.
A map file larger than ``MAX_MAP_BYTES`` (the JSON text: after decompression for ``.gz``) is
refused before it is parsed, so a small gzip file cannot expand into gigabytes.
"""
from __future__ import annotations

import gzip
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from ..types import ElementKind

MAP_FORMAT = "tgn_map"
MAP_VERSION = 1
MAX_MAP_BYTES = 256 * 1024 * 1024  # JSON text; a city-scale lane map is tens of MB


class MapFormatError(ValueError):
    """A map file is missing, unreadable or does not follow the format."""


@dataclass
class Lane:
    id: str
    centerline: np.ndarray  # (P, 2)
    left_boundary: np.ndarray  # (P, 2)
    right_boundary: np.ndarray  # (P, 2)
    allows_vehicles: bool = True
    left_is_marker: bool = False
    right_is_marker: bool = False
    turn: Optional[str] = None


@dataclass
class TurnRegion:
    turn: str  # "left" | "right"
    polygon: np.ndarray  # (P, 2)


@dataclass
class ControlRegion:
    start: np.ndarray  # (2,)
    end: np.ndarray  # (2,)


@dataclass
class TrafficElement:
    id: int
    kind: ElementKind
    position: np.ndarray  # (2,)
    control_regions: List[ControlRegion]
    source: str = ""

    @property
    def heading(self) -> float:
        """Heading (rad) = direction of the mean unit vector over the control regions."""
        vecs = []
        for cr in self.control_regions:
            d = np.asarray(cr.end, float) - np.asarray(cr.start, float)
            n = float(np.hypot(d[0], d[1]))
            if n > 1e-9:
                vecs.append(d / n)
        if not vecs:
            return 0.0
        m = np.mean(vecs, axis=0)
        if float(np.hypot(m[0], m[1])) < 1e-9:  # opposite regions cancel: fall back to the first
            m = vecs[0]
        return float(math.atan2(m[1], m[0]))


@dataclass
class MapData:
    name: str
    frame_id: str
    lanes: List[Lane] = field(default_factory=list)
    turn_regions: List[TurnRegion] = field(default_factory=list)
    elements: List[TrafficElement] = field(default_factory=list)
    source_path: str = ""
    projection: Dict[str, Any] = field(default_factory=dict)

    def element_by_id(self) -> Dict[int, TrafficElement]:
        return {e.id: e for e in self.elements}

    def light_ids(self) -> List[int]:
        return [e.id for e in self.elements if e.kind == ElementKind.TRAFFIC_LIGHT]

    def bounds(self) -> Tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) over all geometry; zeros for an empty map."""
        pts = [l.centerline for l in self.lanes] + [l.left_boundary for l in self.lanes] + \
              [l.right_boundary for l in self.lanes] + [r.polygon for r in self.turn_regions] + \
              [e.position[None] for e in self.elements]
        if not pts:
            return (0.0, 0.0, 0.0, 0.0)
        allp = np.concatenate(pts, axis=0)
        return (float(allp[:, 0].min()), float(allp[:, 1].min()),
                float(allp[:, 0].max()), float(allp[:, 1].max()))

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> Dict[str, Any]:
        def pl(a):
            return [[round(float(x), 3), round(float(y), 3)] for x, y in np.asarray(a)]

        doc = {
            "format": MAP_FORMAT,
            "version": MAP_VERSION,
            "name": self.name,
            "frame_id": self.frame_id,
            "lanes": [{"id": l.id, "centerline": pl(l.centerline), "left_boundary": pl(l.left_boundary),
                       "right_boundary": pl(l.right_boundary), "allows_vehicles": bool(l.allows_vehicles),
                       "left_is_marker": bool(l.left_is_marker), "right_is_marker": bool(l.right_is_marker),
                       "turn": l.turn} for l in self.lanes],
            "turn_regions": [{"turn": r.turn, "polygon": pl(r.polygon)} for r in self.turn_regions],
            "elements": [{"id": int(e.id), "kind": e.kind.value, "position": pl(e.position[None])[0],
                          "control_regions": [{"start": pl(c.start[None])[0], "end": pl(c.end[None])[0]}
                                              for c in e.control_regions],
                          "source": e.source} for e in self.elements],
        }
        if self.projection:
            doc["projection"] = dict(self.projection)
        return doc


def save_map(m: MapData, path: str) -> None:
    """Write ``m`` as JSON (gzip when the name ends with ``.gz``)."""
    text = json.dumps(m.to_dict(), separators=(",", ":"))
    tmp = path + ".tmp"
    if path.endswith(".gz"):
        with gzip.open(tmp, "wt", encoding="utf-8") as f:
            f.write(text)
    else:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
    os.replace(tmp, path)


def _err(path: str, where: str, msg: str) -> MapFormatError:
    return MapFormatError(f"map file {path!r}: field {where}: {msg}")


def _points(path: str, where: str, value: Any, min_points: int) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _err(path, where, "expected a list of [x, y] points") from None
    if a.ndim != 2 or a.shape[1] != 2:
        raise _err(path, where, f"expected a list of [x, y] points, got shape {a.shape}")
    if a.shape[0] < min_points:
        raise _err(path, where, f"needs at least {min_points} points, got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        raise _err(path, where, "contains NaN or inf")
    return a


def _point(path: str, where: str, value: Any) -> np.ndarray:
    return _points(path, where, [value] if value is not None else None, 1)[0]


def _require(path: str, d: Dict[str, Any], key: str, where: str) -> Any:
    if not isinstance(d, dict) or key not in d:
        raise _err(path, f"{where}.{key}" if where else key, "missing")
    return d[key]


def map_from_dict(doc: Any, path: str = "<memory>") -> MapData:
    """Validate a parsed document and build ``MapData``; raises ``MapFormatError``."""
    if not isinstance(doc, dict):
        raise _err(path, "<root>", "expected a JSON object")
    if doc.get("format") != MAP_FORMAT:
        raise _err(path, "format", f"expected {MAP_FORMAT!r}, got {doc.get('format')!r}")
    version = doc.get("version")
    if version != MAP_VERSION:
        raise _err(path, "version", f"this loader reads version {MAP_VERSION}, got {version!r}")
    lanes: List[Lane] = []
    seen = set()
    raw_lanes = doc.get("lanes", [])
    if not isinstance(raw_lanes, list):
        raise _err(path, "lanes", "expected a list")
    for i, l in enumerate(raw_lanes):
        w = f"lanes[{i}]"
        lid = str(_require(path, l, "id", w))
        if lid in seen:
            raise _err(path, f"{w}.id", f"duplicate lane id {lid!r}")
        seen.add(lid)
        turn = l.get("turn")
        if turn not in (None, "left", "right", "straight"):
            raise _err(path, f"{w}.turn", f"expected left/right/straight/null, got {turn!r}")
        lanes.append(Lane(
            id=lid,
            centerline=_points(path, f"{w}.centerline", _require(path, l, "centerline", w), 2),
            left_boundary=_points(path, f"{w}.left_boundary", _require(path, l, "left_boundary", w), 2),
            right_boundary=_points(path, f"{w}.right_boundary", _require(path, l, "right_boundary", w), 2),
            allows_vehicles=bool(l.get("allows_vehicles", True)),
            left_is_marker=bool(l.get("left_is_marker", False)),
            right_is_marker=bool(l.get("right_is_marker", False)),
            turn=turn))
    regions: List[TurnRegion] = []
    for i, r in enumerate(doc.get("turn_regions", []) or []):
        w = f"turn_regions[{i}]"
        turn = _require(path, r, "turn", w)
        if turn not in ("left", "right"):
            raise _err(path, f"{w}.turn", f"expected 'left' or 'right', got {turn!r}")
        regions.append(TurnRegion(turn, _points(path, f"{w}.polygon", _require(path, r, "polygon", w), 3)))
    elements: List[TrafficElement] = []
    eids = set()
    kinds = {k.value: k for k in ElementKind}
    for i, e in enumerate(doc.get("elements", []) or []):
        w = f"elements[{i}]"
        raw_id = _require(path, e, "id", w)
        if not isinstance(raw_id, int) or isinstance(raw_id, bool):
            raise _err(path, f"{w}.id", f"expected an integer, got {raw_id!r}")
        if raw_id in eids:
            raise _err(path, f"{w}.id", f"duplicate element id {raw_id}")
        eids.add(raw_id)
        kind = _require(path, e, "kind", w)
        if kind not in kinds:
            raise _err(path, f"{w}.kind", f"expected one of {sorted(kinds)}, got {kind!r}")
        crs_raw = _require(path, e, "control_regions", w)
        if not isinstance(crs_raw, list) or not crs_raw:
            raise _err(path, f"{w}.control_regions", "expected a non-empty list")
        crs = [ControlRegion(_point(path, f"{w}.control_regions[{k}].start", _require(path, c, "start", f"{w}.control_regions[{k}]")),
                             _point(path, f"{w}.control_regions[{k}].end", _require(path, c, "end", f"{w}.control_regions[{k}]")))
               for k, c in enumerate(crs_raw)]
        elements.append(TrafficElement(raw_id, kinds[kind], _point(path, f"{w}.position", _require(path, e, "position", w)),
                                       crs, str(e.get("source", ""))))
    projection = doc.get("projection") or {}
    if not isinstance(projection, dict):
        raise _err(path, "projection", "expected a JSON object")
    return MapData(name=str(doc.get("name", "")), frame_id=str(doc.get("frame_id", "map")),
                   lanes=lanes, turn_regions=regions, elements=elements, source_path=path,
                   projection=dict(projection))


def load_map(path: str, max_bytes: int = MAX_MAP_BYTES) -> MapData:
    """Load and validate a map file; raises ``MapFormatError`` naming the file and the field
    (also for JSON text larger than ``max_bytes``)."""
    if not os.path.isfile(path):
        raise MapFormatError(f"map file {path!r}: does not exist or is not a file")
    try:
        with (gzip.open(path, "rb") if path.endswith(".gz") else open(path, "rb")) as f:
            raw = f.read(max_bytes + 1)
        if len(raw) > max_bytes:
            raise MapFormatError(f"map file {path!r}: larger than {max_bytes} bytes of JSON"
                                 f"{' once decompressed' if path.endswith('.gz') else ''}; refused")
        doc = json.loads(raw.decode("utf-8"))
    except (OSError, EOFError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MapFormatError(f"map file {path!r}: not readable as JSON: {exc}") from None
    return map_from_dict(doc, path)
