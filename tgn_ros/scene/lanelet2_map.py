"""Lanelet2 OSM maps -> the project's map format (``tgn_ros.scene.map_format``), via the ``lanelet2`` wheel.

One converter for both uses: ``tgn import lanelet2`` (offline) and the node, which converts a
``.osm`` ``map_path`` at start-up and caches the result (``tgn_ros.scene.map_cache``).  The
``lanelet2`` wheel is an optional extra (``tgn_ros[tools]``): it is imported on the first
conversion, so the node loads it only when it converts a ``.osm`` map.

Coordinates (``coordinates``): ``auto`` reads a map whose points all carry ``local_x`` /
``local_y`` tags (Autoware format) in those, and otherwise projects lat/lon around ``origin``
(lat, lon); ``local_tags`` requires the tags (``Lanelet2CoordinatesError`` when a point lacks
them); ``latlon`` projects lat/lon even when the tags are there.  The projector: ``local_cartesian``
(lanelet2's ``LocalCartesianProjector``, the frame of INTERACTION / TAF-BW tracks, whose
recordings give the origin) or ``utm`` (``UtmProjector``, metres relative to the origin's UTM
coordinates).  Without an origin the first point of the file is the origin.  The projection is
stored in the map (``MapData.projection``) so tracks can be put in the same frame.

Lanelets -> lanes (one lane per lanelet and direction of travel):

* centreline, left / right bound (lanelet2 orients both along the lanelet);
* ``allows_vehicles``: the German vehicle traffic rules of lanelet2 can pass the lanelet
  (roads, not walkways / crosswalks / bicycle lanes); a lanelet vehicles may use in both
  directions gives a second lane ``<id>_inv`` with the geometry inverted;
* ``left_is_marker`` / ``right_is_marker``: the bound is a painted line (``type`` ``line_thin`` /
  ``line_thick``; kerbs, road borders, virtual lines are not markers);
* ``turn``: the lanelet's ``turn_direction`` tag (Autoware) when present, else, for vehicle
  lanelets that branch off a lanelet with several successors (junction lanelets), the heading
  change along the centreline: more than ``TURN_ANGLE_DEG`` to the left -> left, to the right ->
  right, else straight.  Turning lanes also give a turn region (left bound + reversed right bound).

Lane graph (``lane_graph`` "source"; the routing graphs of the lanelet2 wheel with its German
traffic rules): vehicle lanes get successors / predecessors from the vehicle routing graph
(``following`` / ``previous``, an ``_inv`` lane from the inverted lanelet's), ``left`` / ``right`` from
``left`` / ``right`` (``lane_change`` true: the bound's line type lets vehicles change) else
``adjacentLeft`` / ``adjacentRight`` (``lane_change`` false); other lanes the same from the
bicycle routing graph where cyclists may pass, else the pedestrian one.  ``speed_limit`` = the
vehicle rules' speed limit where the lanelet tags one (``speed_limit``, km/h -> m/s);
``allows_bicycles`` = the bicycle rules can pass it.  Lanelets of subtype ``crosswalk`` also give a
crosswalk (centreline, the polygon of their bounds, ``light_id`` = a traffic light regulatory
element they reference when it is an element of the map), of subtype ``walkway`` a walkway.  The
file names no driving side: it is inferred from the lanes (``map_format.infer_driving_side``).

Regulatory elements -> traffic elements (element id = the regulatory element's id, so Autoware's
``TrafficLightGroup.traffic_light_group_id`` addresses the light directly):

* ``TrafficLight`` -> one ``traffic_light`` element per regulatory element (that is, per signal
  group; one approach usually), whatever number of lanelets reference it;
* ``RightOfWay`` -> one ``yield_sign`` element over its yield lanelets;
* ``AllWayStop`` -> one ``stop_sign`` element over its lanelets.

Control regions: for each lanelet the element controls, start = where the lanelet meets the stop
line (the regulatory element's ``ref_line``, else the lanelet's end), end = the end of its first
successor lanelet (after the intersection), or 10 m further along the lanelet's last direction
when it has none.  Element position = the mean of the control-region starts.
"""
from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from types import ModuleType
from typing import Dict, List, Optional, Tuple

import numpy as np

from ..geometry import wrap_angle
from ..types import ElementKind
from .map_format import (ControlRegion, Crosswalk, Lane, MapData, Neighbour, TrafficElement, TurnRegion, Walkway,
                         infer_driving_side)

TURN_ANGLE_DEG = 40.0
MARKER_TYPES = ("line_thin", "line_thick")
PROJECTIONS = ("local_cartesian", "utm")
COORDINATES = ("auto", "local_tags", "latlon")
KMH = 1.0 / 3.6  # lanelet2's Python speed limits are km/h
# version of the conversion's output: the node's map cache (map_cache) keys on it, so a change
# of what a .osm converts to must raise it
CONVERTER_VERSION = 1


class Lanelet2ImportError(ValueError):
    """A Lanelet2 map cannot be read or converted; the message names the file and the cause."""


class Lanelet2CoordinatesError(Lanelet2ImportError):
    """``coordinates="local_tags"`` and the map lies in lat/lon (points without ``local_x`` /
    ``local_y`` tags): it needs an origin to be projected."""


def lanelet2_wheel() -> ModuleType:
    """The ``lanelet2`` package with the submodules the converter uses, imported here (an
    optional extra, module docstring); ``Lanelet2ImportError`` when it is not installed."""
    try:
        import lanelet2
        import lanelet2.core
        import lanelet2.io
        import lanelet2.projection
        import lanelet2.routing
        import lanelet2.traffic_rules
    except ImportError as exc:
        raise Lanelet2ImportError(f"converting a Lanelet2 map needs the lanelet2 package "
                                  f"(pip install 'tgn_ros[tools]'): {exc}") from None
    return lanelet2


def _xy(linestring) -> np.ndarray:
    """(P, 2) metric points of a lanelet2 line string."""
    return np.array([(p.x, p.y) for p in linestring], dtype=np.float64).reshape(-1, 2)


def _local_xy(linestring) -> Optional[np.ndarray]:
    """(P, 2) from the points' ``local_x`` / ``local_y`` tags, None when any point lacks them."""
    out = []
    for p in linestring:
        attrs = p.attributes
        if "local_x" not in attrs or "local_y" not in attrs:
            return None
        out.append((float(attrs["local_x"]), float(attrs["local_y"])))
    return np.array(out, dtype=np.float64).reshape(-1, 2)


def _first_latlon(path: str) -> Tuple[float, float]:
    """lat / lon of the first ``<node>`` of an OSM file (the default origin)."""
    try:
        for _, el in ET.iterparse(path, events=("start",)):
            if el.tag == "node" and "lat" in el.attrib and "lon" in el.attrib:
                return float(el.attrib["lat"]), float(el.attrib["lon"])
    except (ET.ParseError, ValueError) as exc:
        raise Lanelet2ImportError(f"Lanelet2 map {path!r}: not readable as OSM XML: {exc}") from None
    raise Lanelet2ImportError(f"Lanelet2 map {path!r}: no node with lat / lon")


def heading_change(centerline: np.ndarray) -> float:
    """Signed heading change (rad, CCW positive) from the first to the last segment."""
    d = np.diff(centerline, axis=0)
    d = d[np.hypot(d[:, 0], d[:, 1]) > 1e-6]
    if len(d) < 1:
        return 0.0
    a0 = math.atan2(d[0, 1], d[0, 0])
    a1 = math.atan2(d[-1, 1], d[-1, 0])
    return float(wrap_angle(a1 - a0))


def _closest_on_polyline(poly: np.ndarray, segment: np.ndarray) -> np.ndarray:
    """Point of ``poly`` (P, 2) closest to the polyline ``segment`` (S, 2) (stop line)."""
    best, best_d = poly[-1], np.inf
    for a, b in zip(segment[:-1], segment[1:]):
        ab = b - a
        denom = float(ab @ ab)
        t = np.clip(((poly - a) @ ab) / denom, 0.0, 1.0) if denom > 1e-12 else np.zeros(len(poly))
        proj = a + t[:, None] * ab
        d = np.hypot(*(poly - proj).T)
        i = int(np.argmin(d))
        if d[i] < best_d:
            best, best_d = poly[i], d[i]
    return best


class _Converter:
    def __init__(self, path: str, lmap, use_local: bool, wheel: ModuleType):
        self.path = path
        self.map = lmap
        self.use_local = use_local
        core = wheel.core
        self.TrafficLight, self.RightOfWay, self.AllWayStop = core.TrafficLight, core.RightOfWay, core.AllWayStop
        rules = wheel.traffic_rules
        self.rules = rules.create(rules.Locations.Germany, rules.Participants.Vehicle)
        self.bike_rules = rules.create(rules.Locations.Germany, rules.Participants.Bicycle)
        self.walk_rules = rules.create(rules.Locations.Germany, rules.Participants.Pedestrian)
        self.graph = wheel.routing.RoutingGraph(lmap, self.rules)
        self.bike_graph = wheel.routing.RoutingGraph(lmap, self.bike_rules)
        self.walk_graph = wheel.routing.RoutingGraph(lmap, self.walk_rules)

    def pts(self, linestring) -> np.ndarray:
        if self.use_local:
            local = _local_xy(linestring)
            if local is not None:
                return local
        return _xy(linestring)

    def centerline(self, ll) -> np.ndarray:
        if self.use_local:  # lanelet2's centreline is in projected coordinates: rebuild from bounds
            left, right = self.pts(ll.leftBound), self.pts(ll.rightBound)
            n = max(len(left), len(right), 2)
            return 0.5 * (resample_polyline(left, n) + resample_polyline(right, n))
        return _xy(ll.centerline)

    def turn_of(self, ll, cl: np.ndarray) -> Optional[str]:
        attrs = ll.attributes
        if "turn_direction" in attrs and str(attrs["turn_direction"]) in ("left", "right", "straight"):
            return str(attrs["turn_direction"])
        prev = self.graph.previous(ll)
        branching = any(len(self.graph.following(p)) > 1 for p in prev)
        if not branching:
            return None
        dh = math.degrees(heading_change(cl))
        return "left" if dh > TURN_ANGLE_DEG else "right" if dh < -TURN_ANGLE_DEG else "straight"

    def lanes(self) -> Tuple[List[Lane], List[TurnRegion]]:
        lanes: List[Lane] = []
        regions: List[TurnRegion] = []
        self.lane_of: Dict[Tuple[int, bool], Tuple[str, object]] = {}  # (lanelet id, inverted) -> lane id, graph
        lanelets = {}
        for ll in sorted(self.map.laneletLayer, key=lambda x: x.id):
            vehicles = bool(self.rules.canPass(ll))
            cl = self.centerline(ll)
            left, right = self.pts(ll.leftBound), self.pts(ll.rightBound)
            if len(cl) < 2 or len(left) < 2 or len(right) < 2:
                continue
            lm = str(ll.leftBound.attributes["type"]) in MARKER_TYPES if "type" in ll.leftBound.attributes else False
            rm = str(ll.rightBound.attributes["type"]) in MARKER_TYPES if "type" in ll.rightBound.attributes else False
            turn = self.turn_of(ll, cl) if vehicles else None
            bikes = bool(self.bike_rules.canPass(ll))
            graph = self.graph if vehicles else self.bike_graph if bikes else self.walk_graph
            speed = float(self.rules.speedLimit(ll).speedLimit) * KMH if vehicles and "speed_limit" in ll.attributes else None
            lanes.append(Lane(str(ll.id), cl, left, right, vehicles, lm, rm, turn, speed_limit=speed,
                              allows_bicycles=bikes))
            self.lane_of[(ll.id, False)] = (str(ll.id), graph)
            lanelets[str(ll.id)] = ll
            if turn in ("left", "right"):
                regions.append(TurnRegion(turn, np.concatenate([left, right[::-1]], axis=0)))
            if vehicles and not self.rules.isOneWay(ll):
                lanes.append(Lane(f"{ll.id}_inv", cl[::-1].copy(), right[::-1].copy(), left[::-1].copy(),
                                  True, rm, lm, None, speed_limit=speed, allows_bicycles=bikes))
                self.lane_of[(ll.id, True)] = (f"{ll.id}_inv", graph)
                lanelets[f"{ll.id}_inv"] = ll.invert()
        for lane in lanes:
            self._link(lane, lanelets[lane.id])
        return lanes, regions

    def _lane_id(self, ll) -> Optional[str]:
        hit = self.lane_of.get((ll.id, bool(ll.inverted())))
        return hit[0] if hit else None

    def _link(self, lane: Lane, ll) -> None:
        """Successors, predecessors and neighbours of ``lane`` (lanelet ``ll``) from its routing graph."""
        _, graph = self.lane_of[(ll.id, bool(ll.inverted()))]
        for attr, rel in (("successors", graph.following), ("predecessors", graph.previous)):
            ids = [self._lane_id(x) for x in rel(ll)]
            setattr(lane, attr, sorted({i for i in ids if i is not None and i != lane.id}))
        for side, changeable, adjacent in (("left", graph.left, graph.adjacentLeft),
                                           ("right", graph.right, graph.adjacentRight)):
            other, change = changeable(ll), True
            if other is None:
                other, change = adjacent(ll), False
            oid = self._lane_id(other) if other is not None else None
            setattr(lane, side, Neighbour(oid, change) if oid is not None else None)

    def crosswalks_and_walkways(self, element_ids) -> Tuple[List[Crosswalk], List[Walkway]]:
        """Lanelets of subtype crosswalk / walkway (module docstring)."""
        crosswalks: List[Crosswalk] = []
        walkways: List[Walkway] = []
        for ll in sorted(self.map.laneletLayer, key=lambda x: x.id):
            sub = str(ll.attributes["subtype"]) if "subtype" in ll.attributes else ""
            if sub not in ("crosswalk", "walkway"):
                continue
            left, right = self.pts(ll.leftBound), self.pts(ll.rightBound)
            if len(left) < 2 or len(right) < 2:
                continue
            polygon = np.concatenate([left, right[::-1]], axis=0)
            if sub == "walkway":
                walkways.append(Walkway(str(ll.id), polygon))
                continue
            lights = sorted(r.id for r in ll.regulatoryElements
                            if isinstance(r, self.TrafficLight) and r.id in element_ids)
            crosswalks.append(Crosswalk(str(ll.id), self.centerline(ll), polygon, lights[0] if lights else None,
                                        f"lanelet2 crosswalk lanelet {ll.id}"))
        return crosswalks, walkways

    def region(self, ll, stop_line: Optional[np.ndarray]) -> ControlRegion:
        cl = self.centerline(ll)
        start = _closest_on_polyline(cl, stop_line) if stop_line is not None and len(stop_line) >= 2 else cl[-1]
        nxt = self.graph.following(ll)
        if nxt:
            end = self.centerline(sorted(nxt, key=lambda x: x.id)[0])[-1]
        else:
            d = cl[-1] - cl[-2]
            n = float(np.hypot(*d))
            end = cl[-1] + (10.0 * d / n if n > 1e-9 else np.array([10.0, 0.0]))
        return ControlRegion(np.asarray(start, float), np.asarray(end, float))

    def elements(self) -> List[TrafficElement]:
        owners: Dict[int, List] = {}
        regs: Dict[int, object] = {}
        for ll in self.map.laneletLayer:
            for r in ll.regulatoryElements:
                if isinstance(r, (self.TrafficLight, self.RightOfWay, self.AllWayStop)):
                    owners.setdefault(r.id, []).append(ll)
                    regs[r.id] = r
        out: List[TrafficElement] = []
        for rid in sorted(regs):
            r = regs[rid]
            if isinstance(r, self.TrafficLight):
                kind = ElementKind.TRAFFIC_LIGHT
                lls = owners[rid]
                stop = self.pts(r.stopLine) if r.stopLine is not None else None
                source = f"lanelet2 TrafficLight regulatory element {rid}"
            elif isinstance(r, self.RightOfWay):
                kind = ElementKind.YIELD_SIGN
                lls = list(r.yieldLanelets())
                stop = self.pts(r.stopLine) if r.stopLine is not None else None
                source = f"lanelet2 RightOfWay regulatory element {rid} (yield lanelets)"
            else:
                kind = ElementKind.STOP_SIGN
                lls = list(r.lanelets())
                stop = None
                source = f"lanelet2 AllWayStop regulatory element {rid}"
            lls = [ll for ll in lls if self.rules.canPass(ll)]
            if not lls:
                continue
            crs = [self.region(ll, stop) for ll in sorted(lls, key=lambda x: x.id)]
            pos = np.mean([c.start for c in crs], axis=0)
            out.append(TrafficElement(int(rid), kind, pos, crs, source))
        return out


def resample_polyline(poly: np.ndarray, n: int) -> np.ndarray:
    """(n, 2) points equally spaced along the polyline ``poly`` (P, 2)."""
    seg = np.hypot(*np.diff(poly, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(poly[:1], n, axis=0)
    q = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(q, s, poly[:, 0]), np.interp(q, s, poly[:, 1])], axis=1)


def import_lanelet2(path: str, origin: Optional[Tuple[float, float]] = None,
                    projection: str = "local_cartesian", name: Optional[str] = None,
                    frame_id: str = "map", coordinates: str = "auto") -> MapData:
    """Read a Lanelet2 ``.osm`` file and convert it (module docstring: ``coordinates``, ``origin``,
    ``projection``); raises ``Lanelet2ImportError`` (a file that does not parse, no lanelets, no
    lanelet vehicles may use; ``Lanelet2CoordinatesError``: no tags with ``local_tags``)."""
    if not os.path.isfile(path):
        raise Lanelet2ImportError(f"Lanelet2 map {path!r}: does not exist or is not a file")
    if projection not in PROJECTIONS:
        raise Lanelet2ImportError(f"projection must be one of {PROJECTIONS}, got {projection!r}")
    if coordinates not in COORDINATES:
        raise Lanelet2ImportError(f"coordinates must be one of {COORDINATES}, got {coordinates!r}")
    wheel = lanelet2_wheel()
    lat, lon = origin if origin is not None else _first_latlon(path)
    proj = (wheel.projection.LocalCartesianProjector if projection == "local_cartesian"
            else wheel.projection.UtmProjector)(wheel.io.Origin(lat, lon))
    try:
        lmap, errors = wheel.io.loadRobust(path, proj)
    except Exception as exc:  # lanelet2 raises its own C++ exception types
        raise Lanelet2ImportError(f"Lanelet2 map {path!r}: not readable: {exc}") from None
    if len(lmap.laneletLayer) == 0:
        raise Lanelet2ImportError(f"Lanelet2 map {path!r}: no lanelets"
                                  + (f" ({len(errors)} load errors, first: {errors[0]})" if errors else ""))
    untagged = sum(_local_xy([p]) is None for p in lmap.pointLayer)
    if coordinates == "local_tags" and (untagged or not len(lmap.pointLayer)):
        raise Lanelet2CoordinatesError(f"Lanelet2 map {path!r}: lies in lat/lon ({untagged} of "
                                       f"{len(lmap.pointLayer)} points without local_x / local_y tags)")
    use_local = coordinates != "latlon" and untagged == 0 and len(lmap.pointLayer) > 0
    conv = _Converter(path, lmap, use_local, wheel)
    lanes, regions = conv.lanes()
    if not any(lane.allows_vehicles for lane in lanes):
        raise Lanelet2ImportError(f"Lanelet2 map {path!r}: no vehicle lanelets ({len(lmap.laneletLayer)} lanelets, "
                                  "none that lanelet2's vehicle traffic rules let vehicles pass)")
    elements = conv.elements()
    crosswalks, walkways = conv.crosswalks_and_walkways({e.id for e in elements})
    proj_doc = ({"type": "local_xy_tags"} if use_local else
                {"type": projection, "origin_lat": float(lat), "origin_lon": float(lon)})
    return MapData(name=name or os.path.splitext(os.path.basename(path))[0], frame_id=frame_id,
                   lanes=lanes, turn_regions=regions, elements=elements, source_path=path,
                   projection=proj_doc, crosswalks=crosswalks, walkways=walkways,
                   driving_side=infer_driving_side(lanes), lane_graph="source")
