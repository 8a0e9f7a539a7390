"""Signal phases (SAE J2735 movement states per signal group) -> traffic-light elements and states.

Phases file: CSV ``signal_group_id,timestamp_ms,movement_state``.  Movement states map to
``LightState`` as follows (``MOVEMENT_STATES``):

* STOP_AND_REMAIN, STOP_THEN_PROCEED -> RED;
* PRE_MOVEMENT (red-amber before green) -> RED: vehicles must still wait;
* PERMISSIVE_MOVEMENT_ALLOWED, PROTECTED_MOVEMENT_ALLOWED -> GREEN;
* PERMISSIVE_CLEARANCE, PROTECTED_CLEARANCE, CAUTION_CONFLICTING_TRAFFIC -> YELLOW;
* DARK, UNAVAILABLE -> UNKNOWN.

Lane-to-signal-group links: a KML file in the layout of TAF-BW's ``k733_map.kml`` (an SAE J2735
MAP written as KML): one ``Placemark`` per lane, a ``LineString`` in lon / lat whose first point
is at the stop line, ``Data`` ``Source`` (lane id), ``Sink`` (egress lane ids) and
``SignalGroup`` (one group per sink).  Lanes with no signal group are egress lanes.

Element granularity: the model's traffic-light nodes are one element per *vehicle approach*
(all signalized ingress lanes of one arm of the junction), as the SUMO training maps make them
(``tgn_ros.sumo.convert_map``).  ``signal_elements`` merges signalized ingress lanes into one
approach when their stop-line points lie within ``merge_radius`` metres of each other and their
inbound directions within ``heading_tolerance_deg``.

* Crossings are left out (``crossing_lanes``): a J2735 MAP draws a pedestrian or cyclist
  crossing as lanes that sink into each other (lane A's sinks are signalized lanes that list A
  as their sink), and their signal groups are the crossing's signals, not a vehicle movement's.
* The approach's state follows the rule of the SUMO recorder (``tgn_ros.sumo.record``): the
  groups of its *through* movements (a sink whose direction is within ``THROUGH_TOLERANCE_DEG``
  of the inbound direction at the stop line) when it has any, else all of its groups; among
  those the majority of the known states, dark groups ignored unless all are dark, ties going to
  the more restrictive state (RED > YELLOW > GREEN).  A through green with its turn arrows still
  red reads GREEN, as in training.

Control regions: one per (lane, sink): stop-line point -> the sink lane's first point (after
the junction), or 20 m further along the inbound direction when the sink is unknown.
"""
from __future__ import annotations

import csv
import math
import xml.etree.ElementTree as ET
from collections import Counter
from dataclasses import dataclass
from typing import Callable, Dict, List, Sequence, Tuple

import numpy as np

from ..scene.map_format import ControlRegion, TrafficElement
from ..types import ElementKind, LightState

MOVEMENT_STATES = {
    "STOP_AND_REMAIN": LightState.RED, "STOP_THEN_PROCEED": LightState.RED,
    "PRE_MOVEMENT": LightState.RED,
    "PERMISSIVE_MOVEMENT_ALLOWED": LightState.GREEN, "PROTECTED_MOVEMENT_ALLOWED": LightState.GREEN,
    "PERMISSIVE_CLEARANCE": LightState.YELLOW, "PROTECTED_CLEARANCE": LightState.YELLOW,
    "CAUTION_CONFLICTING_TRAFFIC": LightState.YELLOW,
    "DARK": LightState.UNKNOWN, "UNAVAILABLE": LightState.UNKNOWN,
}
_SEVERITY = {LightState.RED: 3, LightState.YELLOW: 2, LightState.GREEN: 1, LightState.UNKNOWN: 0}
_KML = "{http://www.opengis.net/kml/2.2}"
THROUGH_TOLERANCE_DEG = 30.0  # a movement within this of straight on is a through movement
APPROACH_MERGE_M = 15.0       # signals of one approach: stop lines this close ...
APPROACH_HEADING_DEG = 30.0   # ... and inbound directions this close


class SignalImportError(ValueError):
    """A phases or lane-link file cannot be read; the message names the file and the cause."""


@dataclass
class KmlLane:
    """One J2735 lane: ``points`` (P, 2) metric (first = stop line), sinks, signal groups."""

    lane_id: int
    points: np.ndarray
    sinks: List[int]
    groups: List[int]


@dataclass
class SignalPhases:
    """Per signal group: ``t_ms`` (K,) sorted int64 and ``states`` (K,) ``LightState`` values."""

    groups: Dict[int, Tuple[np.ndarray, np.ndarray]]

    def state(self, group: int, t_ms: float) -> LightState:
        """State of ``group`` at ``t_ms`` (the latest entry at or before it; UNKNOWN before the first)."""
        if group not in self.groups:
            return LightState.UNKNOWN
        ts, st = self.groups[group]
        i = int(np.searchsorted(ts, t_ms, side="right")) - 1
        return LightState(int(st[i])) if i >= 0 else LightState.UNKNOWN


def read_signal_phases(path: str) -> SignalPhases:
    """Parse a phases CSV; raises ``SignalImportError`` (unknown movement states included)."""
    rows: Dict[int, List[Tuple[int, int]]] = {}
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            need = {"signal_group_id", "timestamp_ms", "movement_state"}
            if not reader.fieldnames or not need <= set(reader.fieldnames):
                raise SignalImportError(f"signal phases {path!r}: columns {sorted(need)} expected, "
                                        f"got {reader.fieldnames}")
            for lineno, r in enumerate(reader, start=2):
                name = str(r["movement_state"]).strip().upper()
                if name not in MOVEMENT_STATES:
                    raise SignalImportError(f"signal phases {path!r} line {lineno}: unknown movement state "
                                            f"{r['movement_state']!r}")
                try:
                    g, t = int(r["signal_group_id"]), int(round(float(r["timestamp_ms"])))
                except ValueError as exc:
                    raise SignalImportError(f"signal phases {path!r} line {lineno}: {exc}") from None
                rows.setdefault(g, []).append((t, int(MOVEMENT_STATES[name])))
    except OSError as exc:
        raise SignalImportError(f"signal phases {path!r}: not readable: {exc}") from None
    groups = {}
    for g, lst in rows.items():
        lst.sort()
        groups[g] = (np.array([t for t, _ in lst], np.int64), np.array([s for _, s in lst], np.int64))
    return SignalPhases(groups)


def _ints(text: str) -> List[int]:
    return [int(v) for v in str(text or "").replace(";", ",").split(",") if v.strip()]


def read_kml_lanes(path: str, to_xy: Callable[[float, float], Tuple[float, float]]) -> List[KmlLane]:
    """J2735 lanes of a KML file; ``to_xy(lat, lon)`` projects into the map frame."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise SignalImportError(f"lane links {path!r}: not readable KML: {exc}") from None
    lanes = []
    for pm in root.iter(_KML + "Placemark"):
        coords = pm.find(f".//{_KML}LineString/{_KML}coordinates")
        if coords is None or not coords.text:
            continue
        data = {d.get("name"): (d.findtext(_KML + "value") or "") for d in pm.iter(_KML + "Data")}
        if "Source" not in data:
            continue
        pts = []
        for tok in coords.text.split():
            lon, lat = (float(v) for v in tok.split(",")[:2])
            pts.append(to_xy(lat, lon))
        if len(pts) < 2:
            continue
        lanes.append(KmlLane(int(_ints(data["Source"])[0]), np.array(pts, np.float64),
                             _ints(data.get("Sink", "")), _ints(data.get("SignalGroup", ""))))
    if not lanes:
        raise SignalImportError(f"lane links {path!r}: no lane Placemark with Source / Sink / SignalGroup data")
    return lanes


def _inbound(lane: KmlLane) -> np.ndarray:
    """Unit direction of travel at the stop line (towards the junction: point 1 -> point 0)."""
    d = lane.points[0] - lane.points[1]
    return d / max(float(np.hypot(*d)), 1e-9)


def crossing_lanes(lanes: Sequence[KmlLane]) -> List[int]:
    """Ids of the signalized lanes that are crossings (module docstring): every sink is a
    signalized lane that has this lane among its sinks."""
    by_id = {l.lane_id: l for l in lanes}
    out = []
    for lane in lanes:
        sinks = [by_id.get(s) for s in lane.sinks]
        if lane.groups and sinks and all(s is not None and s.groups and lane.lane_id in s.sinks for s in sinks):
            out.append(lane.lane_id)
    return sorted(out)


def turn_deg(lane: KmlLane, sink: KmlLane) -> float:
    """Signed angle in degrees from ``lane``'s inbound direction at its stop line to the
    direction of ``sink`` at its start (first -> second point); positive = to the left."""
    a = _inbound(lane)
    d = sink.points[1] - sink.points[0]
    b = d / max(float(np.hypot(*d)), 1e-9)
    return math.degrees(math.atan2(a[0] * b[1] - a[1] * b[0], float(a @ b)))


def _through_groups(lanes: Sequence[KmlLane], by_id: Dict[int, KmlLane]) -> List[int]:
    """Signal groups of the through movements of ``lanes`` (sink known and within
    ``THROUGH_TOLERANCE_DEG`` of straight on)."""
    out = set()
    for lane in lanes:
        for sink, group in zip(lane.sinks, lane.groups):
            if sink in by_id and abs(turn_deg(lane, by_id[sink])) <= THROUGH_TOLERANCE_DEG:
                out.add(group)
    return sorted(out)


def approach_groups(stop_points: Sequence[np.ndarray], headings: Sequence[float],
                    merge_radius: float = APPROACH_MERGE_M,
                    heading_tolerance_deg: float = APPROACH_HEADING_DEG) -> List[List[int]]:
    """Indices of signals (stop-line point (2,), inbound heading in rad) grouped into approaches:
    in order, each joins the first group whose first member's stop line lies within
    ``merge_radius`` m and whose heading within ``heading_tolerance_deg``, else starts one."""
    groups: List[List[int]] = []
    cos_tol = math.cos(math.radians(heading_tolerance_deg))
    for i, (p, h) in enumerate(zip(stop_points, headings)):
        for g in groups:
            ref = g[0]
            if float(np.hypot(*(np.asarray(p) - np.asarray(stop_points[ref])))) <= merge_radius and \
                    math.cos(h - headings[ref]) >= cos_tol:
                g.append(i)
                break
        else:
            groups.append([i])
    return groups


def signal_elements(lanes: Sequence[KmlLane], first_id: int = 1, merge_radius: float = APPROACH_MERGE_M,
                    heading_tolerance_deg: float = APPROACH_HEADING_DEG
                    ) -> Tuple[List[TrafficElement], Dict[int, List[int]]]:
    """Traffic-light elements, one per vehicle approach (module docstring), and element id ->
    the signal groups its state is read from (the through movements' when it has any)."""
    by_id = {l.lane_id: l for l in lanes}
    crossings = set(crossing_lanes(lanes))
    ingress = sorted((l for l in lanes if l.groups and l.lane_id not in crossings), key=lambda l: l.lane_id)
    headings = [math.atan2(*_inbound(l)[::-1]) for l in ingress]
    approaches = [[ingress[i] for i in g] for g in approach_groups([l.points[0] for l in ingress], headings,
                                                                   merge_radius, heading_tolerance_deg)]
    elements, groups = [], {}
    for k, ap in enumerate(approaches):
        eid = first_id + k
        crs = []
        for lane in ap:
            start = lane.points[0]
            for sink in lane.sinks or [None]:
                if sink in by_id:
                    end = by_id[sink].points[0]
                else:
                    end = start + 20.0 * _inbound(lane)
                crs.append(ControlRegion(start.copy(), np.asarray(end, float).copy()))
        pos = np.mean([l.points[0] for l in ap], axis=0)
        src = "J2735 lanes " + ",".join(str(l.lane_id) for l in ap)
        gids = sorted({g for l in ap for g in l.groups})
        through = _through_groups(ap, by_id)
        note = f" (state: through groups {','.join(map(str, through))})" if through and through != gids else ""
        elements.append(TrafficElement(eid, ElementKind.TRAFFIC_LIGHT, pos, crs,
                                       src + " signal groups " + ",".join(map(str, gids)) + note))
        groups[eid] = through or gids
    return elements, groups


def signal_elements_summary(elements: Sequence[TrafficElement], lanes: Sequence[KmlLane], source: str) -> str:
    """The import log's line for the lights ``signal_elements`` made from ``lanes`` of ``source``."""
    return (f"{len(elements)} traffic lights from {source} ({len(crossing_lanes(lanes))} crossing lanes left "
            "out: pedestrian / cyclist signals)")


def approach_state(states: Sequence[LightState]) -> LightState:
    """Majority of the known states, ties to the more restrictive; UNKNOWN when none is known."""
    known = [s for s in states if s != LightState.UNKNOWN]
    if not known:
        return LightState.UNKNOWN
    c = Counter(known)
    top = max(c.values())
    return max((s for s, n in c.items() if n == top), key=lambda s: _SEVERITY[s])


def element_states(groups: Dict[int, List[int]], phases: SignalPhases, t_ms: float) -> Dict[int, LightState]:
    """Element id -> state at ``t_ms`` (``approach_state`` over its groups)."""
    return {eid: approach_state([phases.state(g, t_ms) for g in gids]) for eid, gids in groups.items()}
