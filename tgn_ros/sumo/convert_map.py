"""SUMO ``.net.xml`` -> ``tgn_ros.scene.map_format.MapData`` (format v2).

Coordinates are SUMO's net coordinates (metres, x east, y north); ``ConvertedMap.net_offset`` is
the net's ``netOffset`` (net = original + offset) so the frame can be traced back.  ``frame_id`` is
``map``; the map name is the network name.

Lanes (every lane of normal edges and every junction-internal lane; walking areas are skipped)
* centreline = SUMO lane shape (consecutive duplicate points removed; a lane left with fewer than
  2 points is dropped and counted in ``ConvertedMap.dropped``);
* left / right boundary = the shape offset by +width/2 / -width/2, left = to the left of the
  driving direction (miter joins, limited at sharp corners);
* ``allows_vehicles`` = the lane permits SUMO vClass ``passenger``;
* ``right_is_marker`` / ``left_is_marker``: True iff the boundary is shared with another lane of
  the same edge (SUMO lane index 0 is the rightmost lane, the leftmost in a ``lefthand`` net: which
  way the index counts is read from the lanes' geometry).  The outermost boundaries are road
  edges -- including the leftmost boundary that faces the opposite direction (a centre line is
  not a lane-change boundary).  Junction-internal lanes have no markers;
* ``turn`` of internal lanes = direction of their connection: 'l'/'L'/'t' -> left, 'r'/'R' ->
  right, 's' (and anything else) -> straight; normal lanes have ``None``.

Lane graph (``lane_graph`` "source"): successors = the net's connections (a lane -> the
junction-internal lane the connection runs through, else its target lane; an internal lane -> the
next internal piece or the target lane), predecessors the reverse; ``left`` / ``right`` = the
neighbouring lane of the same edge (by index and driving side) that is of the same kind (vehicle
or not: a sidewalk is no neighbour of a road lane), ``lane_change`` = the lane's
``changeLeft`` / ``changeRight`` permissions (absent = every class) include ``passenger``;
junction-internal lanes get no neighbours.  ``speed_limit`` = the lane speed, ``allows_bicycles`` =
the lane permits ``bicycle``.  ``driving_side`` = ``left`` for a net with ``lefthand="true"``.
Crossings (edges of function ``crossing``) stay lanes (no vehicles) and also give a crosswalk:
centreline = the crossing's shape, polygon = the shape widened by its width, ``source`` names the
tls and link index where a traffic light controls it (SUMO's pedestrian signals are no map
element, so ``light_id`` stays null); walking areas give walkways (their shape).

Turn regions: one polygon (left boundary + reversed right boundary) per internal lane whose turn is
left or right.

Traffic elements, per junction (sorted by id) and incoming edge (sorted by id):
* a connection controlled by a traffic light (``tl`` attribute) -> one ``traffic_light`` per
  (approach edge, tls);
* otherwise, an approach with a connection in state 's' (stop, ``priority_stop``) or 'w'
  (``allway_stop``) -> one ``stop_sign``; an approach with no 'M' (major) connection and at least
  one 'm' (minor, yield) connection -> one ``yield_sign`` (a major road's left turn that yields to
  oncoming traffic gets no sign).  '=' (right-before-left) and uncontrolled approaches get none.
* position = mean of the approach lanes' shape ends (the stop line); control regions = one per
  outgoing edge reached from the approach: start = the element, end = mean of the starts of the
  target lanes (just after the junction);
* ``source`` = JSON text ``{"junction", "edge", "tls", "links", "through", "states"}``: ``links``
  are the tls link indices of the approach (sorted), ``through`` those of straight movements --
  the recorder derives a light's state from the tls state string over them
  (``parse_element_source``).
* element ids: 1, 2, ... in the order above (deterministic for a given net).
"""
from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..scene.map_format import (ControlRegion, Crosswalk, Lane, MapData, Neighbour, TrafficElement, TurnRegion,
                                Walkway)
from ..types import ElementKind

_LEFT_DIRS = ("l", "L", "t")
_RIGHT_DIRS = ("r", "R")


class NetConversionError(ValueError):
    """The SUMO net cannot be read or converted (the message names the file)."""


@dataclass
class LightLinks:
    """Which tls link indices make up one map light (an approach of a signalized junction)."""

    element_id: int
    tls_id: str
    edge: str
    links: List[int]
    through: List[int]


@dataclass
class ConvertedMap:
    map: MapData
    lights: Dict[int, LightLinks]  # element id -> tls links
    net_offset: Tuple[float, float]
    junction_types: Dict[str, str]
    dropped: Dict[str, int] = field(default_factory=dict)


# ---------------------------------------------------------------------------- geometry
def dedupe_points(points: Sequence[Sequence[float]], eps: float = 1e-6) -> np.ndarray:
    """Drop consecutive duplicate points. ``(P, 2)`` -> ``(P', 2)``."""
    a = np.asarray(points, dtype=np.float64)[:, :2]
    if len(a) == 0:
        return a.reshape(0, 2)
    keep = np.ones(len(a), bool)
    keep[1:] = np.hypot(*np.diff(a, axis=0).T) > eps
    return a[keep]


def offset_polyline(points: np.ndarray, dist: float, max_miter: float = 3.0) -> np.ndarray:
    """Offset a polyline sideways by ``dist`` (positive = to the LEFT of its direction).

    ``points`` (P, 2) with P >= 2 and no duplicate consecutive points; returns (P, 2).  Interior
    vertices use a miter join whose length is capped at ``max_miter * |dist|``.
    """
    p = np.asarray(points, dtype=np.float64)
    seg = np.diff(p, axis=0)
    u = seg / np.linalg.norm(seg, axis=1, keepdims=True)
    n = np.stack([-u[:, 1], u[:, 0]], axis=1)  # left normals per segment, (P-1, 2)
    vn = np.empty_like(p)
    vn[0], vn[-1] = n[0], n[-1]
    if len(p) > 2:
        m = n[:-1] + n[1:]
        mlen = np.linalg.norm(m, axis=1, keepdims=True)
        m = np.where(mlen > 1e-9, m / np.maximum(mlen, 1e-12), n[1:])
        cos_half = np.sum(m * n[1:], axis=1, keepdims=True)
        vn[1:-1] = m / np.maximum(cos_half, 1.0 / max_miter)
    return p + dist * vn


def _turn_of(direction: str) -> str:
    if direction in _LEFT_DIRS:
        return "left"
    if direction in _RIGHT_DIRS:
        return "right"
    return "straight"


def parse_element_source(source: str) -> Dict:
    """Parse the JSON ``source`` text of an element written by ``convert_net``.

    Returns a dict with keys junction, edge, tls (str or None), links, through (lists of int),
    states (list of SUMO connection states); raises ValueError naming the problem.
    """
    try:
        doc = json.loads(source)
    except (TypeError, ValueError):
        raise ValueError(f"element source is not SUMO JSON: {source!r}") from None
    if not isinstance(doc, dict) or "links" not in doc:
        raise ValueError(f"element source lacks 'links': {source!r}")
    return doc


def _net_attributes(net_path: str) -> Tuple[bool, Dict[str, Tuple[Optional[str], Optional[str]]]]:
    """(lefthand, lane id -> (changeLeft, changeRight) where a lane sets them) read from the XML
    (sumolib exposes neither)."""
    lefthand = False
    change: Dict[str, Tuple[Optional[str], Optional[str]]] = {}
    for _, el in ET.iterparse(net_path, events=("start",)):
        if el.tag == "net":
            lefthand = el.attrib.get("lefthand", "false").lower() in ("true", "1")
        elif el.tag == "lane" and ("changeLeft" in el.attrib or "changeRight" in el.attrib):
            change[el.attrib["id"]] = (el.attrib.get("changeLeft"), el.attrib.get("changeRight"))
    return lefthand, change


def _higher_index_on_the_right(edge_lanes, lefthand: bool) -> bool:
    """Whether the lanes of one edge count their index up from left to right: read from the
    geometry (where the last lane lies from the first, at the first lane's middle), else from the
    net's ``lefthand`` flag (an OpenDRIVE import of left-hand roads is not flagged)."""
    if len(edge_lanes) > 1:
        first, last = dedupe_points(edge_lanes[0].getShape()), dedupe_points(edge_lanes[-1].getShape())
        if len(first) >= 2 and len(last) >= 1:
            k = len(first) // 2
            a, b = first[max(k - 1, 0)], first[max(k, 1)]
            d, r = b - a, last[np.argmin(np.hypot(*(last - 0.5 * (a + b)).T))] - 0.5 * (a + b)
            cross = float(d[0] * r[1] - d[1] * r[0])
            if abs(cross) > 1e-6:
                return cross < 0
    return lefthand


def _may_change(classes: Optional[str]) -> bool:
    """A ``changeLeft`` / ``changeRight`` value (None = attribute absent) lets passenger cars change."""
    if classes is None:
        return True
    names = set(classes.split())
    return bool(names & {"all", "passenger"})


def _polygon_around(centre: np.ndarray, width: float) -> np.ndarray:
    """(2P, 2) polygon of a polyline (P, 2) widened by ``width``."""
    return np.concatenate([offset_polyline(centre, width / 2), offset_polyline(centre, -width / 2)[::-1]], axis=0)


# ---------------------------------------------------------------------------- conversion
def convert_net(net_path: str, name: Optional[str] = None) -> ConvertedMap:
    """Read a SUMO net (with internal lanes) and build the tgn map; see the module docstring."""
    import sumolib  # heavy (about 0.2 s): loaded only when a net is converted

    if not os.path.isfile(net_path):
        raise NetConversionError(f"SUMO net {net_path!r}: does not exist")
    try:
        net = sumolib.net.readNet(net_path, withInternal=True)
    except Exception as exc:  # sumolib raises various parser errors
        raise NetConversionError(f"SUMO net {net_path!r}: not readable: {exc}") from None
    if name is None:
        name = os.path.basename(net_path).split(".")[0]
    dropped: Dict[str, int] = {}
    lefthand, lane_change = _net_attributes(net_path)

    def drop(why: str) -> None:
        dropped[why] = dropped.get(why, 0) + 1

    # direction of every internal lane from the connections that run through it
    internal_dir: Dict[str, str] = {}
    for edge in net.getEdges(withInternal=False):
        for conns in edge.getOutgoing().values():
            for c in conns:
                via = c.getViaLaneID()
                seen = 0
                while via and seen < 16:
                    internal_dir.setdefault(via, c.getDirection())
                    lane = net.getLane(via)
                    outs = lane.getOutgoing()
                    via = outs[0].getViaLaneID() if outs else ""
                    seen += 1

    lanes: List[Lane] = []
    regions: List[TurnRegion] = []
    crosswalks: List[Crosswalk] = []
    walkways: List[Walkway] = []
    for edge in sorted(net.getEdges(withInternal=True), key=lambda e: e.getID()):
        func = edge.getFunction()
        if func == "walkingarea":
            drop("walkingarea_lanes")
            for lane in edge.getLanes():
                shape = dedupe_points(lane.getShape())
                if len(shape) >= 3:
                    walkways.append(Walkway(lane.getID(), shape))
            continue
        n_lanes = edge.getLaneNumber()
        internal = func == "internal"
        flipped = _higher_index_on_the_right(edge.getLanes(), lefthand)
        for lane in edge.getLanes():
            pts = dedupe_points(lane.getShape())
            if len(pts) < 2:
                drop("degenerate_lane_shape")
                continue
            half = lane.getWidth() / 2.0
            left, right = offset_polyline(pts, half), offset_polyline(pts, -half)
            idx = lane.getIndex()
            turn = _turn_of(internal_dir.get(lane.getID(), "s")) if internal else None
            painted = (not internal) and func != "crossing"
            outer, inner = painted and idx < n_lanes - 1, painted and idx > 0  # towards higher / lower index
            lanes.append(Lane(
                id=lane.getID(), centerline=pts, left_boundary=left, right_boundary=right,
                allows_vehicles=bool(lane.allows("passenger")),
                left_is_marker=inner if flipped else outer,
                right_is_marker=outer if flipped else inner,
                turn=turn, speed_limit=float(lane.getSpeed()) if lane.getSpeed() > 0 else None,
                allows_bicycles=bool(lane.allows("bicycle"))))
            if painted:
                ch_left, ch_right = lane_change.get(lane.getID(), (None, None))
                higher = edge.getLanes()[idx + 1].getID() if idx < n_lanes - 1 else None
                lower = edge.getLanes()[idx - 1].getID() if idx > 0 else None
                left_id, right_id = (lower, higher) if flipped else (higher, lower)
                lanes[-1].left = Neighbour(left_id, _may_change(ch_left)) if left_id else None
                lanes[-1].right = Neighbour(right_id, _may_change(ch_right)) if right_id else None
            if turn in ("left", "right"):
                regions.append(TurnRegion(turn, np.concatenate([left, right[::-1]], axis=0)))
            if func == "crossing":
                tls = sorted({(c.getTLSID(), int(c.getTLLinkIndex())) for c in lane.getOutgoing() if c.getTLSID()})
                crosswalks.append(Crosswalk(lane.getID(), pts, _polygon_around(pts, lane.getWidth()), None,
                                            json.dumps({"tls": tls[0][0], "link": tls[0][1]}) if tls else ""))

    # the lane graph: connections, through their junction-internal lanes
    kept = {l.id for l in lanes}
    by_id = {l.id: l for l in lanes}
    for lid in sorted(kept):
        for c in net.getLane(lid).getOutgoing():
            nxt = c.getViaLaneID() or c.getToLane().getID()
            if nxt in kept and nxt != lid and nxt not in by_id[lid].successors:
                by_id[lid].successors.append(nxt)
                by_id[nxt].predecessors.append(lid)
    for l in lanes:  # no neighbour that was dropped, or of another kind (a sidewalk beside a road lane)
        for side in ("left", "right"):
            n = getattr(l, side)
            if n is not None and (n.lane not in kept or by_id[n.lane].allows_vehicles != l.allows_vehicles):
                setattr(l, side, None)

    elements: List[TrafficElement] = []
    lights: Dict[int, LightLinks] = {}
    jtypes: Dict[str, str] = {}
    next_id = 1
    for node in sorted(net.getNodes(), key=lambda n: n.getID()):
        jtypes[node.getID()] = node.getType()
        incoming = sorted((e for e in node.getIncoming() if e.getFunction() == ""), key=lambda e: e.getID())
        for edge in incoming:
            conns = [c for cs in edge.getOutgoing().values() for c in cs
                     if c.getJunction() is not None and c.getJunction().getID() == node.getID()]
            conns.sort(key=lambda c: (c.getFromLane().getIndex(), c.getTo().getID(), c.getToLane().getIndex()))
            if not conns:
                continue
            groups: List[Tuple[ElementKind, str, list]] = []
            by_tls: Dict[str, list] = {}
            for c in conns:
                if c.getTLSID():
                    by_tls.setdefault(c.getTLSID(), []).append(c)
            for tls_id in sorted(by_tls):
                groups.append((ElementKind.TRAFFIC_LIGHT, tls_id, by_tls[tls_id]))
            rest = [c for c in conns if not c.getTLSID()]
            states = {c.getState() for c in rest}
            if states & {"s", "w"}:
                groups.append((ElementKind.STOP_SIGN, "", rest))
            elif "m" in states and "M" not in states:
                groups.append((ElementKind.YIELD_SIGN, "", rest))
            for kind, tls_id, gconns in groups:
                from_lanes = sorted({c.getFromLane().getID() for c in gconns})
                ends = [dedupe_points(net.getLane(l).getShape())[-1] for l in from_lanes]
                pos = np.mean(ends, axis=0)
                by_to: Dict[str, list] = {}
                for c in gconns:
                    by_to.setdefault(c.getTo().getID(), []).append(c)
                crs = []
                for to_id in sorted(by_to):
                    starts = [dedupe_points(c.getToLane().getShape())[0]
                              for c in sorted(by_to[to_id], key=lambda c: c.getToLane().getIndex())]
                    end = np.mean(starts, axis=0)
                    if float(np.hypot(*(end - pos))) < 1e-6:
                        drop("zero_length_control_region")
                        continue
                    crs.append(ControlRegion(pos.copy(), end))
                if not crs:
                    drop(f"{kind.value}_without_control_region")
                    continue
                links = sorted({int(c.getTLLinkIndex()) for c in gconns if c.getTLLinkIndex() >= 0})
                through = sorted({int(c.getTLLinkIndex()) for c in gconns
                                  if c.getTLLinkIndex() >= 0 and c.getDirection() == "s"})
                source = json.dumps({"junction": node.getID(), "edge": edge.getID(), "tls": tls_id or None,
                                     "links": links, "through": through,
                                     "states": sorted({c.getState() for c in gconns})}, sort_keys=True)
                elements.append(TrafficElement(next_id, kind, pos, crs, source))
                if kind == ElementKind.TRAFFIC_LIGHT:
                    if not links:
                        drop("traffic_light_without_links")
                    lights[next_id] = LightLinks(next_id, tls_id, edge.getID(), links, through)
                next_id += 1

    off = net.getLocationOffset()
    m = MapData(name=name, frame_id="map", lanes=lanes, turn_regions=regions, elements=elements,
                source_path=net_path, crosswalks=crosswalks, walkways=walkways,
                driving_side="left" if lefthand else "right", lane_graph="source")
    return ConvertedMap(m, lights, (float(off[0]), float(off[1])), jtypes, dropped)
