"""CommonRoad lanelet network -> ``MapData`` (``convert_map``), for ``tgn_ros.importers.commonroad``.

Lanelets -> lanes (one lane per lanelet; the rules of ``tgn_ros.scene.lanelet2_map``):

* centreline = the mean of the left and right vertices (resampled to a common count when the
  bounds differ in length), left / right boundary = the lanelet's left / right vertices;
* ``allows_vehicles``: the lanelet's type is none of sidewalk, crosswalk, bicycle lane, and its
  one-way users (when given) include a vehicle; a lanelet whose bidirectional users include a
  vehicle gives a second lane ``<id>_inv`` with the geometry inverted;
* ``left_is_marker`` / ``right_is_marker``: the bound's line marking is painted (``MARKER_LINES``:
  solid, dashed, broad and double lines); curbs, ``no_marking`` and ``unknown`` are not markers;
* ``turn``: for vehicle lanelets that follow a lanelet with several successors (the branching
  into a junction), the heading change along the centreline: more than
  ``lanelet2_map.TURN_ANGLE_DEG`` to the left -> left, to the right -> right, else straight;
  other lanelets have none.  Turning lanes also give a turn region (left bound + reversed right
  bound).

Lane graph (``lane_graph`` "source"): successors / predecessors = the lanelets' successor /
predecessor lists (an ``_inv`` lane: the inverse of its lanelet's predecessors / successors that
have one); ``left`` / ``right`` = the adjacent lanelet when it runs in the same direction, with
``lane_change`` when the shared bound's marking may be crossed (``CROSSABLE_LINES``: dashed,
broad dashed, double dashed, no marking, unknown; solid lines, curbs and mixed solid-dashed
lines may not); ``speed_limit`` = the ``MAX_SPEED`` traffic sign the lanelet references (m/s);
``allows_bicycles`` = the users include bicycles, else (no users given) a vehicle road or a
bicycle lane.  Crosswalk lanelets also give a crosswalk (``light_id``: a referenced light that is
an element of the map), sidewalk lanelets a walkway.  ``driving_side``: from the scenario's
country (``LEFT_HAND_COUNTRIES``; the synthetic ``ZAM`` maps and a missing country: inferred from
the lanes).

Traffic lights -> one ``traffic_light`` element per *vehicle approach*, the granularity of the
SUMO training maps (README, "Element granularity").  A CommonRoad light covers the vehicle
lanelets that reference it (``trafficLightRef``) in its direction; an approach often has several
lights that differ in their direction (left / straightRight / right).  Lights whose stop lines
lie within ``signal_phases.APPROACH_MERGE_M`` of each other and whose lanelets point the same way
there (within ``APPROACH_HEADING_DEG``; ``signal_phases.approach_groups``) form one element:
element id = the lowest light id, control regions =
those of every light, state = the majority of its *through* lights' states (direction straight,
straightRight, leftStraight or all) when it has any, else of all of its lights, inactive ones
ignored, ties to the more restrictive (``signal_phases.approach_state``; the SUMO recorder's rule:
a green through light with a red left arrow reads GREEN).  ``convert_map`` returns the element
id -> light ids its state is read from.
Control regions, per referencing lanelet and successor that the light's direction covers:
start = the point of the lanelet's centreline nearest the middle of its stop line (the lanelet's
end when it has none), end = the end of that successor; a lanelet without successors gives one region 10 m
along its last direction.  A successor's direction is the intersection's outgoing group
(``outgoingLeft`` / ``Straight`` / ``Right`` of the incoming that holds the lanelet) when the
scenario lists it, else the heading change from the lanelet's end to the successor's end
(``TURN_ANGLE_DEG``).  When no successor of any of its lanelets matches the direction, the light
gets regions over all successors and a warning says so.  Element position = the mean of the
lanelets' region starts (the stop line of its approach).  A light no lanelet references is
dropped with a warning.

Traffic signs: a sign with a ``STOP`` / ``STOP_4_WAY`` element -> ``stop_sign``, with a ``YIELD``
element -> ``yield_sign`` (the element enum of the sign's country), over the lanelets that
reference it, with the regions above (every successor).  Other signs (speed limits, turn bans)
give no element.
"""
from __future__ import annotations

import math
from typing import Dict, List, NamedTuple, Optional, Sequence, Set, Tuple

import numpy as np
from commonroad.common.common_lanelet import LaneletType, LineMarking, RoadUser
from commonroad.scenario.traffic_light import TrafficLightDirection

from ..geometry import wrap_angle
from ..scene.lanelet2_map import TURN_ANGLE_DEG, heading_change, resample_polyline
from ..scene.map_format import (ControlRegion, Crosswalk, Lane, MapData, Neighbour, TrafficElement, TurnRegion,
                                Walkway, infer_driving_side)
from ..types import ElementKind
from .commonroad_scenario import CommonRoadImportError
from .signal_phases import approach_groups

MARKER_LINES = frozenset({LineMarking.SOLID, LineMarking.DASHED, LineMarking.BROAD_SOLID, LineMarking.BROAD_DASHED,
                          LineMarking.SOLID_SOLID, LineMarking.DASHED_DASHED, LineMarking.SOLID_DASHED,
                          LineMarking.DASHED_SOLID})
CROSSABLE_LINES = frozenset({LineMarking.DASHED, LineMarking.BROAD_DASHED, LineMarking.DASHED_DASHED,
                             LineMarking.NO_MARKING, LineMarking.UNKNOWN})
# ISO 3166 alpha-3 codes of countries that drive on the left (CommonRoad scenario ids start with one)
LEFT_HAND_COUNTRIES = frozenset({"GBR", "IRL", "JPN", "AUS", "NZL", "IND", "ZAF", "SGP", "HKG", "MAC", "MYS", "THA",
                                 "IDN", "PAK", "BGD", "LKA", "NPL", "KEN", "TZA", "UGA", "ZMB", "ZWE", "MOZ", "BWA",
                                 "NAM", "MLT", "CYP", "JAM", "TTO", "BHS", "BRB", "GUY", "SUR", "FJI", "PNG", "BRN"})
SYNTHETIC_COUNTRY = "ZAM"
NON_VEHICLE_TYPES = frozenset({LaneletType.SIDEWALK, LaneletType.CROSSWALK, LaneletType.BICYCLE_LANE})
NON_VEHICLE_USERS = frozenset({RoadUser.BICYCLE, RoadUser.PEDESTRIAN, RoadUser.TRAIN})
DIRECTION_TURNS = {TrafficLightDirection.LEFT: {"left"}, TrafficLightDirection.STRAIGHT: {"straight"},
                   TrafficLightDirection.RIGHT: {"right"}, TrafficLightDirection.LEFT_STRAIGHT: {"left", "straight"},
                   TrafficLightDirection.STRAIGHT_RIGHT: {"straight", "right"},
                   TrafficLightDirection.LEFT_RIGHT: {"left", "right"},
                   TrafficLightDirection.ALL: {"left", "straight", "right"}}
SIGN_KINDS = {"STOP": ElementKind.STOP_SIGN, "STOP_4_WAY": ElementKind.STOP_SIGN, "YIELD": ElementKind.YIELD_SIGN}
NO_SUCCESSOR_EXTENSION_M = 10.0


class _Light(NamedTuple):
    """One CommonRoad traffic light: its control regions, their starts (stop-line points), the
    lanelets that gave them and their heading at the stop line (rad)."""

    id: int
    direction: TrafficLightDirection
    regions: List[ControlRegion]
    starts: List[np.ndarray]
    lanelets: List[int]
    heading: float


def _finite_points(a) -> Optional[np.ndarray]:
    p = np.asarray(a, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] < 2 or p.shape[0] < 2 or not np.all(np.isfinite(p[:, :2])):
        return None
    return p[:, :2].copy()


def _end_heading(cl: np.ndarray) -> float:
    d = np.diff(cl, axis=0)
    d = d[np.hypot(d[:, 0], d[:, 1]) > 1e-6]
    return math.atan2(d[-1, 1], d[-1, 0]) if len(d) else 0.0


def _project(poly: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Point of the polyline ``poly`` (P, 2) nearest to the point ``p`` (2,)."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    denom = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / denom, 0.0, 1.0)
    q = a + t[:, None] * ab
    return q[int(np.argmin(np.hypot(*(q - p).T)))].copy()


def _turn_from_angle(dh_rad: float) -> str:
    dh = math.degrees(dh_rad)
    return "left" if dh > TURN_ANGLE_DEG else "right" if dh < -TURN_ANGLE_DEG else "straight"


class _MapConverter:
    """Lanelet network -> lanes, turn regions and elements (module docstring)."""

    def __init__(self, path: str, network):
        self.path = path
        self.net = network
        self.warnings: List[str] = []
        self.lanelets = {ll.lanelet_id: ll for ll in network.lanelets}
        self.centre: Dict[int, np.ndarray] = {}
        self.bounds: Dict[int, Tuple[np.ndarray, np.ndarray]] = {}
        bad = []
        for lid, ll in sorted(self.lanelets.items()):
            left, right = _finite_points(ll.left_vertices), _finite_points(ll.right_vertices)
            if left is None or right is None:
                bad.append(lid)
                continue
            n = max(len(left), len(right))
            if len(left) != len(right):
                left, right = resample_polyline(left, n), resample_polyline(right, n)
            self.bounds[lid] = (left, right)
            self.centre[lid] = 0.5 * (left + right)
        if bad:
            self.warnings.append(f"{path}: {len(bad)} lanelet(s) without two finite points per bound skipped "
                                 f"(first: {bad[0]})")
        self.predecessors: Dict[int, List[int]] = {lid: [] for lid in self.centre}
        for lid in self.centre:
            for s in self.lanelets[lid].successor or []:
                if s in self.predecessors:
                    self.predecessors[s].append(lid)
        self.outgoing: Dict[int, Dict[int, Set[str]]] = {}  # incoming lanelet -> successor -> turns
        for inter in network.intersections:
            for inc in inter.incomings:
                groups = (("left", inc.outgoing_left), ("straight", inc.outgoing_straight),
                          ("right", inc.outgoing_right))
                for lid in inc.incoming_lanelets:
                    for turn, ids in groups:
                        for s in ids or ():
                            self.outgoing.setdefault(int(lid), {}).setdefault(int(s), set()).add(turn)

    def vehicles(self, lid: int) -> bool:
        ll = self.lanelets[lid]
        if set(ll.lanelet_type or ()) & NON_VEHICLE_TYPES:
            return False
        users = set(ll.user_one_way or ()) | set(ll.user_bidirectional or ())
        return not users or bool(users - NON_VEHICLE_USERS)

    def successors(self, lid: int) -> List[int]:
        return sorted(s for s in (self.lanelets[lid].successor or []) if s in self.centre and self.vehicles(s))

    def turn_of(self, lid: int) -> Optional[str]:
        branching = any(len(self.lanelets[p].successor or []) > 1 for p in self.predecessors.get(lid, []))
        return _turn_from_angle(heading_change(self.centre[lid])) if branching else None

    def lanes(self) -> Tuple[List[Lane], List[TurnRegion]]:
        lanes: List[Lane] = []
        regions: List[TurnRegion] = []
        inverted: Set[int] = set()
        for lid in sorted(self.centre):
            ll = self.lanelets[lid]
            left, right = self.bounds[lid]
            cl = self.centre[lid]
            veh = self.vehicles(lid)
            lm = ll.line_marking_left_vertices in MARKER_LINES
            rm = ll.line_marking_right_vertices in MARKER_LINES
            turn = self.turn_of(lid) if veh else None
            lanes.append(Lane(str(lid), cl, left, right, veh, lm, rm, turn, speed_limit=self.speed_limit(lid),
                              allows_bicycles=self.bicycles(lid)))
            if turn in ("left", "right"):
                regions.append(TurnRegion(turn, np.concatenate([left, right[::-1]], axis=0)))
            both = set(ll.user_bidirectional or ())
            if veh and both and both - NON_VEHICLE_USERS:
                inverted.add(lid)
                lanes.append(Lane(f"{lid}_inv", cl[::-1].copy(), right[::-1].copy(), left[::-1].copy(),
                                  True, rm, lm, None, speed_limit=lanes[-1].speed_limit,
                                  allows_bicycles=lanes[-1].allows_bicycles))
        for lane in lanes:
            self._link(lane, inverted)
        return lanes, regions

    def _link(self, lane: Lane, inverted: Set[int]) -> None:
        """The lane graph of one lane (module docstring)."""
        inv = lane.id.endswith("_inv")
        lid = int(lane.id[:-4]) if inv else int(lane.id)
        ll = self.lanelets[lid]
        succ = sorted({s for s in (ll.successor or []) if s in self.centre})
        pred = sorted({p for p in list(ll.predecessor or []) + self.predecessors.get(lid, []) if p in self.centre})
        if inv:  # driving the lanelet backwards: its predecessors lie ahead
            lane.successors = [f"{p}_inv" for p in pred if p in inverted]
            lane.predecessors = [f"{s}_inv" for s in succ if s in inverted]
            return
        lane.successors, lane.predecessors = [str(s) for s in succ], [str(p) for p in pred]
        for side, adj, same, mark in (("left", ll.adj_left, ll.adj_left_same_direction, ll.line_marking_left_vertices),
                                      ("right", ll.adj_right, ll.adj_right_same_direction,
                                       ll.line_marking_right_vertices)):
            if adj is not None and same and adj in self.centre and self.vehicles(adj) == self.vehicles(lid):
                setattr(lane, side, Neighbour(str(adj), mark in CROSSABLE_LINES))

    def speed_limit(self, lid: int) -> Optional[float]:
        """The lowest ``MAX_SPEED`` sign value (m/s) among the signs the lanelet references, else None."""
        signs = {int(t.traffic_sign_id): t for t in self.net.traffic_signs}
        out = []
        for ref in self.lanelets[lid].traffic_signs or ():
            for e in getattr(signs.get(int(ref)), "traffic_sign_elements", ()):
                if getattr(e.traffic_sign_element_id, "name", "") == "MAX_SPEED" and e.additional_values:
                    try:
                        v = float(e.additional_values[0])
                    except (TypeError, ValueError):
                        continue
                    if math.isfinite(v) and v > 0:
                        out.append(v)
        return min(out) if out else None

    def bicycles(self, lid: int) -> bool:
        ll = self.lanelets[lid]
        users = set(ll.user_one_way or ()) | set(ll.user_bidirectional or ())
        if users:
            return RoadUser.BICYCLE in users
        return self.vehicles(lid) or LaneletType.BICYCLE_LANE in set(ll.lanelet_type or ())

    def crosswalks_and_walkways(self, element_ids: Set[int]) -> Tuple[List[Crosswalk], List[Walkway]]:
        """Crosswalk lanelets -> crosswalks, sidewalk lanelets -> walkways (module docstring)."""
        crosswalks: List[Crosswalk] = []
        walkways: List[Walkway] = []
        for lid in sorted(self.centre):
            ll = self.lanelets[lid]
            types = set(ll.lanelet_type or ())
            left, right = self.bounds[lid]
            polygon = np.concatenate([left, right[::-1]], axis=0)
            if LaneletType.CROSSWALK in types:
                refs = sorted(int(r) for r in ll.traffic_lights or ())
                light = next((r for r in refs if r in element_ids), None)
                crosswalks.append(Crosswalk(str(lid), self.centre[lid], polygon, light,
                                            f"CommonRoad crosswalk lanelet {lid}"
                                            + (f" (traffic lights {','.join(map(str, refs))})" if refs else "")))
            elif LaneletType.SIDEWALK in types:
                walkways.append(Walkway(str(lid), polygon))
        return crosswalks, walkways

    def successor_turns(self, lid: int, succ: int) -> Set[str]:
        listed = self.outgoing.get(lid, {}).get(succ)
        if listed:
            return set(listed)
        dh = _end_heading(self.centre[succ]) - _end_heading(self.centre[lid])
        return {_turn_from_angle(float(wrap_angle(dh)))}

    def start_of(self, lid: int) -> np.ndarray:
        cl = self.centre[lid]
        sl = self.lanelets[lid].stop_line
        if sl is not None and sl.start is not None and sl.end is not None:
            seg = np.array([np.asarray(sl.start, float)[:2], np.asarray(sl.end, float)[:2]])
            if np.all(np.isfinite(seg)):
                return _project(cl, seg.mean(axis=0))
        return cl[-1].copy()

    def regions(self, lids: Sequence[int], turns: Optional[Set[str]]
                ) -> Tuple[List[ControlRegion], List[np.ndarray], List[int]]:
        """Regions over ``lids`` to the successors whose direction is in ``turns`` (None: all), the
        starts and the ids of the lanelets that gave one."""
        crs: List[ControlRegion] = []
        starts: List[np.ndarray] = []
        used: List[int] = []
        for lid in lids:
            start = self.start_of(lid)
            succ = self.successors(lid)
            if not succ:
                cl = self.centre[lid]
                d = cl[-1] - cl[-2]
                n = float(np.hypot(*d))
                end = start + NO_SUCCESSOR_EXTENSION_M * (d / n if n > 1e-9 else np.array([1.0, 0.0]))
                ends = [end]
            else:
                ends = [self.centre[s][-1] for s in succ if turns is None or self.successor_turns(lid, s) & turns]
            ends = [e for e in ends if float(np.hypot(*(e - start))) > 1e-6]
            if ends:
                starts.append(start)
                used.append(lid)
                crs.extend(ControlRegion(start.copy(), np.asarray(e, float).copy()) for e in ends)
        return crs, starts, used

    def referencing(self, attr: str) -> Dict[int, List[int]]:
        out: Dict[int, List[int]] = {}
        for lid in sorted(self.centre):
            if not self.vehicles(lid):
                continue
            for ref in getattr(self.lanelets[lid], attr) or ():
                out.setdefault(int(ref), []).append(lid)
        return out

    def light_elements(self) -> Tuple[List[TrafficElement], Dict[int, List[int]]]:
        """One element per approach (module docstring) and element id -> the light ids of its state."""
        lights = self._lights()
        groups = [[lights[i] for i in g]
                  for g in approach_groups([np.mean(l.starts, axis=0) for l in lights], [l.heading for l in lights])]
        out: List[TrafficElement] = []
        state_of: Dict[int, List[int]] = {}
        for g in groups:
            eid = min(l.id for l in g)
            crs: List[ControlRegion] = []
            seen = set()
            for c in (c for l in g for c in l.regions):
                key = tuple(np.round(np.concatenate([c.start, c.end]), 6))
                if key not in seen:
                    seen.add(key)
                    crs.append(c)
            starts = np.unique(np.round(np.concatenate([l.starts for l in g]), 9), axis=0)
            through = [l.id for l in g if "straight" in DIRECTION_TURNS[l.direction]]
            state_of[eid] = sorted(through or [l.id for l in g])
            used = sorted({lid for l in g for lid in l.lanelets})
            names = ", ".join(f"{l.id} ({l.direction.value})" for l in g)
            note = f"; state from {','.join(map(str, state_of[eid]))}" if len(g) > 1 else ""
            out.append(TrafficElement(eid, ElementKind.TRAFFIC_LIGHT, starts.mean(axis=0), crs,
                                      f"CommonRoad traffic light{'s' if len(g) > 1 else ''} {names} over lanelets "
                                      f"{','.join(map(str, used))}{note}"))
        return out, state_of

    def _lights(self) -> List["_Light"]:
        """Every CommonRoad light that gets a control region, in id order."""
        refs = self.referencing("traffic_lights")
        out = []
        for tl in sorted(self.net.traffic_lights, key=lambda t: t.traffic_light_id):
            tid = int(tl.traffic_light_id)
            lids = refs.get(tid, [])
            if not lids:
                self.warnings.append(f"{self.path}: traffic light {tid} is referenced by no vehicle lanelet; "
                                     "no element")
                continue
            direction = tl.direction if tl.direction in DIRECTION_TURNS else TrafficLightDirection.ALL
            turns = DIRECTION_TURNS[direction]
            crs, starts, used = self.regions(lids, turns)
            if not crs:
                crs, starts, used = self.regions(lids, None)
                if crs:
                    self.warnings.append(f"{self.path}: traffic light {tid} ({direction.value}): no successor of its "
                                         f"lanelets {lids} goes {direction.value}; control regions over all successors")
            if not crs:
                self.warnings.append(f"{self.path}: traffic light {tid}: no control region (zero-length); no element")
                continue
            heads = [_end_heading(self.centre[lid]) for lid in used]
            heading = math.atan2(float(np.mean(np.sin(heads))), float(np.mean(np.cos(heads))))
            out.append(_Light(tid, direction, crs, starts, used, heading))
        return out

    def sign_elements(self) -> List[TrafficElement]:
        refs = self.referencing("traffic_signs")
        out: List[TrafficElement] = []
        for ts in sorted(self.net.traffic_signs, key=lambda t: t.traffic_sign_id):
            names = [getattr(e.traffic_sign_element_id, "name", "") for e in ts.traffic_sign_elements]
            kinds = [SIGN_KINDS[n] for n in names if n in SIGN_KINDS]
            if not kinds:
                continue
            sid = int(ts.traffic_sign_id)
            lids = refs.get(sid, [])
            crs, starts, used = self.regions(lids, None)
            if not crs:
                self.warnings.append(f"{self.path}: {kinds[0].value} {sid} controls no vehicle lanelet; no element")
                continue
            out.append(TrafficElement(sid, kinds[0], np.mean(starts, axis=0), crs,
                                      f"CommonRoad traffic sign {sid} ({'/'.join(names)}) over lanelets "
                                      f"{','.join(map(str, used))}"))
        return out


def convert_map(path: str, scenario) -> Tuple[MapData, List[str], Dict[int, List[int]]]:
    """The scenario's lanelet network as ``MapData`` (named by the scenario id), the warnings and
    light element id -> the CommonRoad light ids its state is read from (module docstring)."""
    conv = _MapConverter(path, scenario.lanelet_network)
    lanes, regions = conv.lanes()
    if not any(l.allows_vehicles for l in lanes):
        raise CommonRoadImportError(f"CommonRoad scenario {path!r}: no vehicle lanelet in the lanelet network")
    lights, state_of = conv.light_elements()
    elements = lights + conv.sign_elements()
    crosswalks, walkways = conv.crosswalks_and_walkways({e.id for e in lights})
    return (MapData(name=str(scenario.scenario_id), frame_id="map", lanes=lanes, turn_regions=regions,
                    elements=elements, source_path=path, crosswalks=crosswalks, walkways=walkways,
                    driving_side=driving_side(scenario, lanes), lane_graph="source"), conv.warnings, state_of)


def driving_side(scenario, lanes: Sequence[Lane]) -> str:
    """"left" / "right" from the scenario's country, inferred from the lanes where it names none
    (or the synthetic ``ZAM``)."""
    country = str(getattr(getattr(scenario, "scenario_id", None), "country_id", "") or "").upper()
    if len(country) == 3 and country.isalpha() and country != SYNTHETIC_COUNTRY:
        return "left" if country in LEFT_HAND_COUNTRIES else "right"
    return infer_driving_side(lanes)

