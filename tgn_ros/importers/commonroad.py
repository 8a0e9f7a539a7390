"""CommonRoad scenario XML (format 2020a, read with ``commonroad-io``) -> a map file and an input bag.

``import_commonroad(xml, out_dir)`` writes ``<scenario id>.mcap`` + ``<scenario id>.mcap.info.json``
(``msg_adapters.recording.write_input_bag``) and ``<scenario id>.map.json.gz`` (``tgn_ros.map_format``)
into ``out_dir``.  Coordinates are the scenario's own metric frame (CommonRoad scenarios are
Cartesian already; nothing is projected); the map's ``frame_id`` is ``map``.

Lanelets -> lanes (one lane per lanelet; the rules of ``tgn_ros.importers.lanelet2_map``):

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

Traffic lights -> one ``traffic_light`` element per CommonRoad traffic light (element id = the
light's id), over the vehicle lanelets that reference it (``trafficLightRef``).  A light at an
approach is often one of several that share a position and differ in their direction (left /
straightRight / right): each stays its own element, with the control regions of its direction.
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

Light states, per frame at time step k (``TrafficLight.get_state_at_time_step``; the same states on
the input and the ground-truth light topics): green -> GREEN, yellow -> YELLOW, red and red_yellow
-> RED (red_yellow is the end of red; the node has no state for it), inactive -> UNKNOWN; an
inactive light, or one without a cycle, is UNKNOWN in every frame.

Dynamic obstacles -> tracks (track id = the obstacle id), one sample per time step of the initial
state and the trajectory:

* class: car, truck, bus, motorcycle, bicycle, pedestrian as ``tracks_csv.CLASS_NAMES``; taxi,
  priority vehicle and parked vehicle -> car; any other type keeps its lower-case name (no
  graph actor);
* pose: position = the centre of the shape (CommonRoad's state position, shifted by the
  rectangle's ``origin_x_shift`` when it has one), yaw = orientation;
* velocity (map frame, carried in the bag with ``objects_type`` ``odometry``): CommonRoad gives the
  speed along the heading, so vx, vy = v cos(yaw), v sin(yaw); point-mass states (``PMState``)
  give vx, vy directly and the yaw is their direction;
* size: rectangle length / width, circle 2 r, polygon extents along / across the heading;
* stamps: 1e9 s + time_step * dt (the scenario's ``timeStepSize``, 0.1 s for NGSIM).
Static obstacles are not tracks (a warning counts them).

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

import contextlib
import logging
import math
import os
from dataclasses import replace
from typing import Dict, Iterator, List, Optional, Sequence, Set, Tuple

import numpy as np
from commonroad.common.common_lanelet import LaneletType, LineMarking, RoadUser
from commonroad.common.file_reader import CommonRoadFileReader
from commonroad.scenario.state import PMState
from commonroad.scenario.traffic_light import TrafficLightDirection, TrafficLightState

from msg_adapters.recording import OBJECTS_TYPES, InputFrame, write_input_bag

from ..map_format import ControlRegion, Lane, MapData, TrafficElement, TurnRegion, save_map
from ..types import ElementKind, LightState
from .lanelet2_map import TURN_ANGLE_DEG, _heading_change, _resample
from .recording import DEFAULT_EPOCH_S, INFO_FORMAT
from .tracks_csv import TrackCsvError, TrackTable, check_tracks, class_name, tracks_to_observations

MARKER_LINES = frozenset({LineMarking.SOLID, LineMarking.DASHED, LineMarking.BROAD_SOLID, LineMarking.BROAD_DASHED,
                          LineMarking.SOLID_SOLID, LineMarking.DASHED_DASHED, LineMarking.SOLID_DASHED,
                          LineMarking.DASHED_SOLID})
NON_VEHICLE_TYPES = frozenset({LaneletType.SIDEWALK, LaneletType.CROSSWALK, LaneletType.BICYCLE_LANE})
NON_VEHICLE_USERS = frozenset({RoadUser.BICYCLE, RoadUser.PEDESTRIAN, RoadUser.TRAIN})
LIGHT_STATES = {TrafficLightState.GREEN: LightState.GREEN, TrafficLightState.YELLOW: LightState.YELLOW,
                TrafficLightState.RED: LightState.RED, TrafficLightState.RED_YELLOW: LightState.RED,
                TrafficLightState.INACTIVE: LightState.UNKNOWN}
DIRECTION_TURNS = {TrafficLightDirection.LEFT: {"left"}, TrafficLightDirection.STRAIGHT: {"straight"},
                   TrafficLightDirection.RIGHT: {"right"}, TrafficLightDirection.LEFT_STRAIGHT: {"left", "straight"},
                   TrafficLightDirection.STRAIGHT_RIGHT: {"straight", "right"},
                   TrafficLightDirection.LEFT_RIGHT: {"left", "right"},
                   TrafficLightDirection.ALL: {"left", "straight", "right"}}
VEHICLE_ALIASES = {"taxi": "car", "priorityvehicle": "car", "parkedvehicle": "car"}
SIGN_KINDS = {"STOP": ElementKind.STOP_SIGN, "STOP_4_WAY": ElementKind.STOP_SIGN, "YIELD": ElementKind.YIELD_SIGN}
NGSIM_LOCATIONS = {"US101": "US101", "Lanker": "Lankershim", "Lankershim": "Lankershim",
                   "Peach": "Peachtree", "Peachtree": "Peachtree"}
NO_SUCCESSOR_EXTENSION_M = 10.0


class CommonRoadImportError(ValueError):
    """A CommonRoad scenario cannot be read or converted; the message names the file and the cause."""


@contextlib.contextmanager
def _quiet_commonroad() -> Iterator[None]:
    """commonroad-io logs a warning per 2020a intersection successor it renames; keep them out."""
    log = logging.getLogger("commonroad")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def read_scenario_xml(path: str):
    """``(Scenario, PlanningProblemSet)`` of a 2020a XML file; raises ``CommonRoadImportError``."""
    if not os.path.isfile(path):
        raise CommonRoadImportError(f"CommonRoad scenario {path!r}: does not exist or is not a file")
    try:
        with _quiet_commonroad():
            scenario, problems = CommonRoadFileReader(path).open()
    except Exception as exc:  # commonroad-io raises lxml, KeyError, ValueError, AssertionError, ...
        raise CommonRoadImportError(f"CommonRoad scenario {path!r}: not readable: "
                                    f"{type(exc).__name__}: {exc}") from None
    return scenario, problems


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
                left, right = _resample(left, n), _resample(right, n)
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
        return _turn_from_angle(_heading_change(self.centre[lid])) if branching else None

    def lanes(self) -> Tuple[List[Lane], List[TurnRegion]]:
        lanes: List[Lane] = []
        regions: List[TurnRegion] = []
        for lid in sorted(self.centre):
            ll = self.lanelets[lid]
            left, right = self.bounds[lid]
            cl = self.centre[lid]
            veh = self.vehicles(lid)
            lm = ll.line_marking_left_vertices in MARKER_LINES
            rm = ll.line_marking_right_vertices in MARKER_LINES
            turn = self.turn_of(lid) if veh else None
            lanes.append(Lane(str(lid), cl, left, right, veh, lm, rm, turn))
            if turn in ("left", "right"):
                regions.append(TurnRegion(turn, np.concatenate([left, right[::-1]], axis=0)))
            both = set(ll.user_bidirectional or ())
            if veh and both and both - NON_VEHICLE_USERS:
                lanes.append(Lane(f"{lid}_inv", cl[::-1].copy(), right[::-1].copy(), left[::-1].copy(),
                                  True, rm, lm, None))
        return lanes, regions

    def successor_turns(self, lid: int, succ: int) -> Set[str]:
        listed = self.outgoing.get(lid, {}).get(succ)
        if listed:
            return set(listed)
        dh = _end_heading(self.centre[succ]) - _end_heading(self.centre[lid])
        return {_turn_from_angle((dh + math.pi) % (2 * math.pi) - math.pi)}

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

    def light_elements(self) -> List[TrafficElement]:
        refs = self.referencing("traffic_lights")
        out: List[TrafficElement] = []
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
            out.append(TrafficElement(tid, ElementKind.TRAFFIC_LIGHT, np.mean(starts, axis=0), crs,
                                      f"CommonRoad traffic light {tid} ({direction.value}) over lanelets "
                                      f"{','.join(map(str, used))}"))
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


def convert_map(path: str, scenario) -> Tuple[MapData, List[str]]:
    """The scenario's lanelet network as ``MapData`` (named by the scenario id) and the warnings."""
    conv = _MapConverter(path, scenario.lanelet_network)
    lanes, regions = conv.lanes()
    if not any(l.allows_vehicles for l in lanes):
        raise CommonRoadImportError(f"CommonRoad scenario {path!r}: no vehicle lanelet in the lanelet network")
    elements = conv.light_elements() + conv.sign_elements()
    return (MapData(name=str(scenario.scenario_id), frame_id="map", lanes=lanes, turn_regions=regions,
                    elements=elements, source_path=path), conv.warnings)


def _shape_size(shape) -> Optional[Tuple[float, float, float]]:
    """(length, width, origin x shift) of an obstacle shape, None when it has no usable size."""
    if hasattr(shape, "length") and hasattr(shape, "width"):
        return float(shape.length), float(shape.width), float(getattr(shape, "origin_x_shift", 0.0) or 0.0)
    if hasattr(shape, "radius"):
        return 2.0 * float(shape.radius), 2.0 * float(shape.radius), 0.0
    if hasattr(shape, "vertices"):
        v = np.asarray(shape.vertices, float).reshape(-1, 2)
        if len(v):
            ext = v.max(axis=0) - v.min(axis=0)
            return float(ext[0]), float(ext[1]), 0.0
    return None


def _state_sample(path: str, oid: int, st) -> Tuple[float, float, float, Optional[float], Optional[float]]:
    """(x, y, yaw, vx, vy) of one state (shape-origin position); raises ``CommonRoadImportError``."""
    where = f"CommonRoad scenario {path!r}: obstacle {oid} at time step {st.time_step}"
    try:
        pos = np.asarray(st.position, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise CommonRoadImportError(f"{where}: position is not an exact point ({type(st.position).__name__})") from None
    if pos.shape[0] < 2 or not np.all(np.isfinite(pos[:2])):
        raise CommonRoadImportError(f"{where}: position missing or not finite")
    if isinstance(st, PMState):
        vx, vy = st.velocity, st.velocity_y
        if vx is None or vy is None:
            raise CommonRoadImportError(f"{where}: point-mass state without velocity")
        vx, vy = float(vx), float(vy)
        yaw = math.atan2(vy, vx)
    else:
        yaw = getattr(st, "orientation", None)
        if yaw is None or not isinstance(yaw, (int, float, np.floating)) or not math.isfinite(float(yaw)):
            raise CommonRoadImportError(f"{where}: orientation missing, not exact or not finite")
        yaw = float(yaw)
        v = getattr(st, "velocity", None)
        if isinstance(v, (int, float, np.floating)) and math.isfinite(float(v)):
            vx, vy = float(v) * math.cos(yaw), float(v) * math.sin(yaw)
        else:
            vx = vy = None
    if vx is not None and not (math.isfinite(vx) and math.isfinite(vy)):
        raise CommonRoadImportError(f"{where}: velocity not finite")
    return float(pos[0]), float(pos[1]), yaw, vx, vy


def obstacle_table(path: str, scenario) -> Tuple[TrackTable, List[str]]:
    """The dynamic obstacles as a ``TrackTable`` (t_ms = time_step * dt) and the warnings."""
    dt = float(scenario.dt)
    rows = []
    warnings: List[str] = []
    no_velocity = 0
    for obs in sorted(scenario.dynamic_obstacles, key=lambda o: o.obstacle_id):
        oid = int(obs.obstacle_id)
        size = _shape_size(obs.obstacle_shape)
        if size is None or not all(math.isfinite(s) for s in size) or size[0] <= 0 or size[1] <= 0:
            raise CommonRoadImportError(f"CommonRoad scenario {path!r}: obstacle {oid}: shape "
                                        f"{type(obs.obstacle_shape).__name__} has no usable length / width")
        length, width, shift = size
        cls = class_name(obs.obstacle_type.value)
        cls = VEHICLE_ALIASES.get(cls, cls)
        states = [obs.initial_state]
        traj = getattr(obs.prediction, "trajectory", None) if obs.prediction is not None else None
        if traj is not None:
            states += [s for s in traj.state_list if s.time_step > obs.initial_state.time_step]
        for st in states:
            x, y, yaw, vx, vy = _state_sample(path, oid, st)
            if shift:  # the state is at the shape's origin; the centre lies -shift along the heading
                x, y = x - shift * math.cos(yaw), y - shift * math.sin(yaw)
            no_velocity += vx is None
            rows.append((oid, int(round(int(st.time_step) * dt * 1000.0)), cls, x, y, yaw, length, width,
                         0.0 if vx is None else vx, 0.0 if vy is None else vy))
    if not rows:
        raise CommonRoadImportError(f"CommonRoad scenario {path!r}: no dynamic obstacles")
    if scenario.static_obstacles:
        warnings.append(f"{path}: {len(scenario.static_obstacles)} static obstacle(s) are not written as tracks")
    rows.sort(key=lambda r: (r[0], r[1]))
    num = np.array([r[3:] for r in rows], np.float64)
    has_v = no_velocity == 0
    if not has_v:
        warnings.append(f"{path}: {no_velocity} state(s) without a velocity: no tracker velocity in the bag")
    tbl = TrackTable(path, np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows], np.int64),
                     [r[2] for r in rows], num[:, 0], num[:, 1], num[:, 2], num[:, 3], num[:, 4],
                     num[:, 5] if has_v else None, num[:, 6] if has_v else None,
                     source="CommonRoad scenario", heading_name="orientation")
    return tbl, warnings


def light_states(scenario, light_ids: Sequence[int], time_step: int) -> Dict[int, LightState]:
    """State of each light element at ``time_step`` (module docstring)."""
    by_id = {int(t.traffic_light_id): t for t in scenario.lanelet_network.traffic_lights}
    out: Dict[int, LightState] = {}
    for lid in light_ids:
        tl = by_id[lid]
        cycle = tl.traffic_light_cycle
        if not tl.active or cycle is None or not cycle.cycle_elements or not cycle.active:
            out[lid] = LightState.UNKNOWN
        else:
            out[lid] = LIGHT_STATES.get(cycle.get_state_at_time_step(int(time_step)), LightState.UNKNOWN)
    return out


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
    map_data, warnings = convert_map(xml_path, scenario)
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
            states = light_states(scenario, light_ids, step)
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
