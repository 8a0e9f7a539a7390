"""The project's own map file format (``tgn_map``, version 2), its loader and writer.

A map is one JSON document (optionally gzip-compressed, ``.json.gz``)::

    {
      "format": "tgn_map",            # required, literal
      "version": 2,                   # required, integer; this loader reads versions 1 and 2
      "name": "demo_grid",            # free text
      "frame_id": "map",              # frame of every coordinate below
      "driving_side": "right",        # v2: "right" | "left" (which side of the road traffic keeps to)
      "lane_graph": "source",         # v2: where the lane graph came from: "source" | "inferred"
      "lanes": [                      # every lane, vehicle or not, normal or junction-internal
        {"id": "e1_0",                # unique string
         "centerline":     [[x, y], ...],   # >= 2 points, metres, direction of travel
         "left_boundary":  [[x, y], ...],   # >= 2 points
         "right_boundary": [[x, y], ...],   # >= 2 points
         "allows_vehicles": true,           # vehicle motion path (raster channel 6)
         "left_is_marker": true,            # left boundary is a painted lane marker (channel 4)
         "right_is_marker": false,          # right boundary is a painted lane marker (channel 5)
         "turn": "left" | "right" | "straight" | null,   # junction-internal lanes only
         # v2, the lane graph (every id names a lane of this map):
         "successors": ["e2_0", ...],       # lanes that continue this one at its end
         "predecessors": ["e0_0", ...],     # lanes this one continues
         "left":  {"lane": "e1_1", "lane_change": true} | null,   # same-direction neighbour
         "right": {"lane": "e1_x", "lane_change": false} | null,  # lane_change: may be crossed
         "speed_limit": 13.89 | null,       # m/s, where the source gives one
         "allows_bicycles": false}          # cyclists may ride on it (v1: = allows_vehicles)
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
      "crosswalks": [                 # v2: pedestrian crossings over vehicle lanes
        {"id": "c1",
         "centerline": [[x, y], ...], # >= 2 points, from one kerb to the other
         "polygon": [[x, y], ...],    # >= 3 points, the crossing's area
         "light_id": 7 | null,        # the traffic element that controls it, where the source says
         "source": "free text"}
      ],
      "walkways": [                   # v2: pedestrian areas (sidewalks, walking areas)
        {"id": "w1", "polygon": [[x, y], ...]}   # >= 3 points
      ],
      "projection": {                 # optional: how the metric frame relates to WGS84
        "type": "local_cartesian" | "utm",  # (tgn import of a lat/lon Lanelet2 map writes it;
        "origin_lat": 49.01, "origin_lon": 8.43}  # tracks in the same frame line up with it)
    }

Version 1 documents have no lane graph, crosswalks, walkways or driving side: the loader infers
the lane graph from the geometry (``infer_lane_graph``: a successor starts within
``INFER_JOIN_M`` of a lane's end, headings there within ``INFER_HEADING_DEG``; neighbours run
beside it in the same direction, sharing a boundary) and the driving side from the lanes
(``infer_driving_side``: on which side the opposing lanes lie), and logs that it did.  The
queries over the graph (matching a pose to lanes, following successors, reference paths) are in
``tgn_ros.scene.lane_graph``.

Heading of an element = direction of the mean of its control-region unit vectors
(end - start, each normalised first so a long region does not dominate; paper 3.1).

Raster channels drawn from a map (``tgn_ros.scene.rasterizer``), in this order:
0 all lane boundaries, 1 left-turn region, 2 right-turn region, 3 all motion paths (all lane
centrelines), 4 left lane-marker boundaries, 5 right lane-marker boundaries, 6 vehicle motion
paths (centrelines of lanes that allow vehicles).  The lane graph, crosswalks and walkways are
not drawn.

Any problem while loading raises ``MapFormatError`` whose message names the file and the field.
A map file larger than ``MAX_MAP_BYTES`` (the JSON text: after decompression for ``.gz``) is
refused before it is parsed, so a small gzip file cannot expand into gigabytes.
"""
from __future__ import annotations

import gzip
import json
import logging
import math
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..geometry import arc_lengths
from ..types import ElementKind

MAP_FORMAT = "tgn_map"
MAP_VERSION = 2
READABLE_VERSIONS = (1, 2)
MAX_MAP_BYTES = 256 * 1024 * 1024  # JSON text; a city-scale lane map is tens of MB
DRIVING_SIDES = ("right", "left")
LANE_GRAPH_SOURCES = ("source", "inferred")
INFER_JOIN_M = 1.0          # v1 inference: a successor starts within this of a lane's end
INFER_HEADING_DEG = 30.0    # ... and its heading there differs by less than this
INFER_NEIGHBOUR_M = 0.5     # a neighbour's facing boundary lies within this of the lane's

_log = logging.getLogger(__name__)


class MapFormatError(ValueError):
    """A map file is missing, unreadable or does not follow the format."""


@dataclass
class Neighbour:
    """A same-direction lane beside a lane; ``lane_change``: the boundary between them may be crossed."""

    lane: str
    lane_change: bool = False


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
    successors: List[str] = field(default_factory=list)
    predecessors: List[str] = field(default_factory=list)
    left: Optional[Neighbour] = None
    right: Optional[Neighbour] = None
    speed_limit: Optional[float] = None  # m/s
    allows_bicycles: Optional[bool] = None  # None: as allows_vehicles

    @property
    def bicycles(self) -> bool:
        """Cyclists may ride on the lane (``allows_bicycles``, else ``allows_vehicles``)."""
        return self.allows_vehicles if self.allows_bicycles is None else bool(self.allows_bicycles)


@dataclass
class TurnRegion:
    turn: str  # "left" | "right"
    polygon: np.ndarray  # (P, 2)


@dataclass
class Crosswalk:
    id: str
    centerline: np.ndarray  # (P, 2), kerb to kerb
    polygon: np.ndarray  # (Q, 2)
    light_id: Optional[int] = None
    source: str = ""


@dataclass
class Walkway:
    id: str
    polygon: np.ndarray  # (Q, 2)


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
    crosswalks: List[Crosswalk] = field(default_factory=list)
    walkways: List[Walkway] = field(default_factory=list)
    driving_side: str = "right"
    lane_graph: str = ""  # "source" | "inferred"; "" = not filled yet (a map made in code)

    def element_by_id(self) -> Dict[int, TrafficElement]:
        return {e.id: e for e in self.elements}

    def lane_by_id(self) -> Dict[str, Lane]:
        return {l.id: l for l in self.lanes}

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

        def nb(n: Optional[Neighbour]):
            return None if n is None else {"lane": n.lane, "lane_change": bool(n.lane_change)}

        doc = {
            "format": MAP_FORMAT,
            "version": MAP_VERSION,
            "name": self.name,
            "frame_id": self.frame_id,
            "driving_side": self.driving_side,
            "lane_graph": self.lane_graph or "source",
            "lanes": [{"id": l.id, "centerline": pl(l.centerline), "left_boundary": pl(l.left_boundary),
                       "right_boundary": pl(l.right_boundary), "allows_vehicles": bool(l.allows_vehicles),
                       "left_is_marker": bool(l.left_is_marker), "right_is_marker": bool(l.right_is_marker),
                       "turn": l.turn, "successors": list(l.successors), "predecessors": list(l.predecessors),
                       "left": nb(l.left), "right": nb(l.right),
                       "speed_limit": None if l.speed_limit is None else round(float(l.speed_limit), 3),
                       "allows_bicycles": l.bicycles} for l in self.lanes],
            "turn_regions": [{"turn": r.turn, "polygon": pl(r.polygon)} for r in self.turn_regions],
            "elements": [{"id": int(e.id), "kind": e.kind.value, "position": pl(e.position[None])[0],
                          "control_regions": [{"start": pl(c.start[None])[0], "end": pl(c.end[None])[0]}
                                              for c in e.control_regions],
                          "source": e.source} for e in self.elements],
            "crosswalks": [{"id": c.id, "centerline": pl(c.centerline), "polygon": pl(c.polygon),
                            "light_id": None if c.light_id is None else int(c.light_id), "source": c.source}
                           for c in self.crosswalks],
            "walkways": [{"id": w.id, "polygon": pl(w.polygon)} for w in self.walkways],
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


# ---------------------------------------------------------------------- lane graph from geometry
def _headings(poly: np.ndarray) -> Tuple[float, float]:
    """Heading (rad) of the first and of the last non-degenerate segment of ``poly`` (P, 2)."""
    d = np.diff(np.asarray(poly, float), axis=0)
    d = d[np.hypot(d[:, 0], d[:, 1]) > 1e-6]
    if len(d) == 0:
        return 0.0, 0.0
    return math.atan2(d[0, 1], d[0, 0]), math.atan2(d[-1, 1], d[-1, 0])


def _angle_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a - b| wrapped to [0, pi]."""
    return np.abs((np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi)


def _distance_to_polyline(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """points (K, 2), poly (P, 2) -> (K,) distance to the polyline."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    dd = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    r = points[:, None, :] - a[None]
    t = np.clip(np.einsum("kij,ij->ki", r, ab) / dd, 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]
    return np.hypot(*(points[:, None, :] - q).transpose(2, 0, 1)).min(axis=1)


def _grid_pairs(pa: np.ndarray, pb: np.ndarray, radius: float) -> Tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) with |pa[i] - pb[j]| <= radius; pa (A, 2), pb (B, 2); a grid of
    ``radius`` cells, so a city-scale map is not compared all against all."""
    if len(pa) == 0 or len(pb) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    cell = max(radius, 1e-3)
    kb = np.floor(pb / cell).astype(np.int64)
    buckets: Dict[Tuple[int, int], List[int]] = {}
    for j, (x, y) in enumerate(map(tuple, kb)):
        buckets.setdefault((x, y), []).append(j)
    ii: List[int] = []
    jj: List[int] = []
    ka = np.floor(pa / cell).astype(np.int64)
    for i, (x, y) in enumerate(map(tuple, ka)):
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                js = buckets.get((x + dx, y + dy), ())
                ii.extend([i] * len(js))
                jj.extend(js)
    i_arr, j_arr = np.asarray(ii, np.int64), np.asarray(jj, np.int64)
    keep = np.hypot(*(pa[i_arr] - pb[j_arr]).T) <= radius if len(i_arr) else np.zeros(0, bool)
    return i_arr[keep], j_arr[keep]


def infer_successors(lanes: Sequence[Lane], join_m: float = INFER_JOIN_M,
                     heading_deg: float = INFER_HEADING_DEG) -> int:
    """Fill ``successors`` / ``predecessors`` of ``lanes`` in place from the geometry: lane B
    follows lane A when B's centreline starts within ``join_m`` of A's end and the headings there
    differ by less than ``heading_deg``.  Lanes of different kinds (vehicle or not) are not
    joined.  Returns the number of links."""
    if not lanes:
        return 0
    ends = np.array([l.centerline[-1] for l in lanes], float)
    starts = np.array([l.centerline[0] for l in lanes], float)
    heads = np.array([_headings(l.centerline) for l in lanes])  # (L, 2): first, last
    ii, jj = _grid_pairs(ends, starts, join_m)
    tol = math.radians(heading_deg)
    n = 0
    for i, j in zip(ii.tolist(), jj.tolist()):
        a, b = lanes[i], lanes[j]
        if i == j or a.allows_vehicles != b.allows_vehicles or _angle_diff(heads[i, 1], heads[j, 0]) >= tol:
            continue
        if b.id not in a.successors:
            a.successors.append(b.id)
            n += 1
        if a.id not in b.predecessors:
            b.predecessors.append(a.id)
    return n


def infer_neighbours(lanes: Sequence[Lane], gap_m: float = INFER_NEIGHBOUR_M,
                     heading_deg: float = INFER_HEADING_DEG) -> int:
    """Fill ``left`` / ``right`` of ``lanes`` in place where they are unset: lane B is A's left
    neighbour when B runs in A's direction (headings within ``heading_deg`` at A's middle) and B's
    right boundary lies within ``gap_m`` of A's left boundary at A's middle (mirror for right).
    ``lane_change`` = the shared boundary is a painted marker.  Returns the number of links."""
    if not lanes:
        return 0
    mids, heads = [], []
    for l in lanes:
        cl = np.asarray(l.centerline, float)
        k = len(cl) // 2
        seg = cl[max(k - 1, 0):k + 1] if len(cl) > 2 else cl
        mids.append(cl[k] if len(cl) > 2 else cl.mean(axis=0))
        d = seg[-1] - seg[0]
        heads.append(math.atan2(d[1], d[0]))
    mids = np.asarray(mids)
    heads = np.asarray(heads)
    width = np.array([float(np.hypot(*(l.left_boundary[len(l.left_boundary) // 2] -
                                       l.right_boundary[len(l.right_boundary) // 2]))) for l in lanes])
    radius = float(max(2.5 * np.max(width), 1.0))
    ii, jj = _grid_pairs(mids, mids, radius)
    tol = math.radians(heading_deg)
    n = 0
    for i, j in zip(ii.tolist(), jj.tolist()):
        a, b = lanes[i], lanes[j]
        if i == j or a.allows_vehicles != b.allows_vehicles or _angle_diff(heads[i], heads[j]) >= tol:
            continue
        rel = mids[j] - mids[i]
        side = float(-math.sin(heads[i]) * rel[0] + math.cos(heads[i]) * rel[1])  # + = left of a
        if side > 0 and a.left is None:
            near = _distance_to_polyline(np.asarray(a.left_boundary, float)[len(a.left_boundary) // 2][None],
                                         np.asarray(b.right_boundary, float))[0]
            if near <= gap_m:
                a.left = Neighbour(b.id, bool(a.left_is_marker and b.right_is_marker))
                n += 1
        elif side < 0 and a.right is None:
            near = _distance_to_polyline(np.asarray(a.right_boundary, float)[len(a.right_boundary) // 2][None],
                                         np.asarray(b.left_boundary, float))[0]
            if near <= gap_m:
                a.right = Neighbour(b.id, bool(a.right_is_marker and b.left_is_marker))
                n += 1
    return n


def infer_driving_side(lanes: Sequence[Lane], default: str = "right") -> str:
    """"right" or "left" from the geometry: for every vehicle lane not in a junction, the nearest
    lane running the opposite way (headings more than 150 degrees apart) beside it within three
    lane widths votes for the side it lies on; opposing traffic on the left = right-hand traffic.
    ``default`` when no lane has an opposing one."""
    road = [l for l in lanes if l.allows_vehicles and l.turn is None and len(l.centerline) >= 2]
    if len(road) < 2:
        return default
    mids, heads, widths = [], [], []
    for l in road:
        cl = np.asarray(l.centerline, float)
        s = arc_lengths(cl)
        half = 0.5 * s[-1]
        mids.append([np.interp(half, s, cl[:, 0]), np.interp(half, s, cl[:, 1])])
        k = int(np.clip(np.searchsorted(s, half), 1, len(cl) - 1))
        d = cl[k] - cl[k - 1]
        heads.append(math.atan2(d[1], d[0]))
        widths.append(float(np.hypot(*(l.left_boundary[len(l.left_boundary) // 2] -
                                       l.right_boundary[len(l.right_boundary) // 2]))))
    mids, heads = np.asarray(mids), np.asarray(heads)
    reach = 3.0 * float(np.median(widths)) if widths else 10.0
    # candidates: lanes with a centreline point (every 5 m) within reach of the middle (a grid, not all pairs)
    pts, owner = [], []
    for j, l in enumerate(road):
        cl = np.asarray(l.centerline, float)
        s_ = arc_lengths(cl)
        q = np.append(np.arange(0.0, s_[-1], 5.0), s_[-1])
        pts.append(np.stack([np.interp(q, s_, cl[:, 0]), np.interp(q, s_, cl[:, 1])], axis=1))
        owner.append(np.full(len(q), j))
    ii, kk = _grid_pairs(mids, np.concatenate(pts), reach + 2.5)
    pairs = sorted(set(zip(ii.tolist(), np.concatenate(owner)[kk].tolist())))
    best: Dict[int, Tuple[float, int]] = {}
    for i, j in pairs:
        if i == j or _angle_diff(heads[i], heads[j]) <= math.radians(150.0):
            continue
        d = float(_distance_to_polyline(mids[i][None], np.asarray(road[j].centerline, float))[0])
        if d <= reach and (i not in best or d < best[i][0]):
            best[i] = (d, j)
    left_votes = right_votes = 0
    for i, (_, j) in best.items():
        q = np.asarray(road[j].centerline, float)
        rel = q[np.argmin(np.hypot(*(q - mids[i]).T))] - mids[i]
        side = float(-math.sin(heads[i]) * rel[0] + math.cos(heads[i]) * rel[1])
        if side > 0:
            left_votes += 1
        elif side < 0:
            right_votes += 1
    if left_votes == right_votes:
        return default
    return "right" if left_votes > right_votes else "left"


def infer_lane_graph(m: MapData) -> MapData:
    """Fill the lane graph of ``m`` in place from its geometry (successors, predecessors,
    neighbours where the lanes have none) and mark it ``inferred``; returns ``m``."""
    links = infer_successors(m.lanes)
    side_links = infer_neighbours(m.lanes)
    m.lane_graph = "inferred"
    _log.info("map %r: lane graph inferred from the geometry (%d successor links within %.1f m and %.0f deg, "
              "%d neighbour links)", m.source_path or m.name, links, INFER_JOIN_M, INFER_HEADING_DEG, side_links)
    return m


# ---------------------------------------------------------------------- loading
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


def _id_list(path: str, where: str, value: Any) -> List[str]:
    if value is None:
        return []
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise _err(path, where, "expected a list of lane ids (strings)")
    return list(value)


def _neighbour(path: str, where: str, value: Any) -> Optional[Neighbour]:
    if value is None:
        return None
    if not isinstance(value, dict) or not isinstance(value.get("lane"), str):
        raise _err(path, where, "expected null or {\"lane\": id, \"lane_change\": bool}")
    return Neighbour(value["lane"], bool(value.get("lane_change", False)))


def _speed(path: str, where: str, value: Any) -> Optional[float]:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise _err(path, where, f"expected null or a positive number (m/s), got {value!r}")
    return float(value)


def _check_graph(path: str, lanes: List[Lane]) -> None:
    ids = {l.id for l in lanes}
    for i, l in enumerate(lanes):
        for key in ("successors", "predecessors"):
            for ref in getattr(l, key):
                if ref not in ids:
                    raise _err(path, f"lanes[{i}].{key}", f"names no lane of the map: {ref!r}")
        for key in ("left", "right"):
            n = getattr(l, key)
            if n is not None and n.lane not in ids:
                raise _err(path, f"lanes[{i}].{key}.lane", f"names no lane of the map: {n.lane!r}")


def map_from_dict(doc: Any, path: str = "<memory>") -> MapData:
    """Validate a parsed document and build ``MapData``; raises ``MapFormatError``.  A version 1
    document gets its lane graph and driving side inferred (module docstring)."""
    if not isinstance(doc, dict):
        raise _err(path, "<root>", "expected a JSON object")
    if doc.get("format") != MAP_FORMAT:
        raise _err(path, "format", f"expected {MAP_FORMAT!r}, got {doc.get('format')!r}")
    version = doc.get("version")
    if version not in READABLE_VERSIONS or isinstance(version, bool):
        raise _err(path, "version", f"this loader reads versions {list(READABLE_VERSIONS)}, got {version!r}")
    v2 = version >= 2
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
        bikes = l.get("allows_bicycles")
        lanes.append(Lane(
            id=lid,
            centerline=_points(path, f"{w}.centerline", _require(path, l, "centerline", w), 2),
            left_boundary=_points(path, f"{w}.left_boundary", _require(path, l, "left_boundary", w), 2),
            right_boundary=_points(path, f"{w}.right_boundary", _require(path, l, "right_boundary", w), 2),
            allows_vehicles=bool(l.get("allows_vehicles", True)),
            left_is_marker=bool(l.get("left_is_marker", False)),
            right_is_marker=bool(l.get("right_is_marker", False)),
            turn=turn,
            successors=_id_list(path, f"{w}.successors", l.get("successors")) if v2 else [],
            predecessors=_id_list(path, f"{w}.predecessors", l.get("predecessors")) if v2 else [],
            left=_neighbour(path, f"{w}.left", l.get("left")) if v2 else None,
            right=_neighbour(path, f"{w}.right", l.get("right")) if v2 else None,
            speed_limit=_speed(path, f"{w}.speed_limit", l.get("speed_limit")) if v2 else None,
            allows_bicycles=None if bikes is None or not v2 else bool(bikes)))
    _check_graph(path, lanes)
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
    crosswalks: List[Crosswalk] = []
    for i, c in enumerate((doc.get("crosswalks", []) or []) if v2 else []):
        w = f"crosswalks[{i}]"
        light = c.get("light_id") if isinstance(c, dict) else None
        if light is not None and (not isinstance(light, int) or isinstance(light, bool) or light not in eids):
            raise _err(path, f"{w}.light_id", f"expected null or the id of an element of the map, got {light!r}")
        crosswalks.append(Crosswalk(str(_require(path, c, "id", w)),
                                    _points(path, f"{w}.centerline", _require(path, c, "centerline", w), 2),
                                    _points(path, f"{w}.polygon", _require(path, c, "polygon", w), 3),
                                    light, str(c.get("source", ""))))
    walkways: List[Walkway] = []
    for i, c in enumerate((doc.get("walkways", []) or []) if v2 else []):
        w = f"walkways[{i}]"
        walkways.append(Walkway(str(_require(path, c, "id", w)),
                                _points(path, f"{w}.polygon", _require(path, c, "polygon", w), 3)))
    projection = doc.get("projection") or {}
    if not isinstance(projection, dict):
        raise _err(path, "projection", "expected a JSON object")
    m = MapData(name=str(doc.get("name", "")), frame_id=str(doc.get("frame_id", "map")),
                lanes=lanes, turn_regions=regions, elements=elements, source_path=path,
                projection=dict(projection), crosswalks=crosswalks, walkways=walkways)
    if v2:
        side = doc.get("driving_side", "right")
        if side not in DRIVING_SIDES:
            raise _err(path, "driving_side", f"expected one of {list(DRIVING_SIDES)}, got {side!r}")
        graph = doc.get("lane_graph", "source")
        if graph not in LANE_GRAPH_SOURCES:
            raise _err(path, "lane_graph", f"expected one of {list(LANE_GRAPH_SOURCES)}, got {graph!r}")
        m.driving_side, m.lane_graph = side, graph
    else:
        m.driving_side = infer_driving_side(m.lanes)
        infer_lane_graph(m)
    return m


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
