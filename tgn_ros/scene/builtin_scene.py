"""A small map and scene made in code, for tests, benchmarks and the first demo.

``builtin_map()`` (about 200 m x 200 m, right-hand traffic, lanes 3.5 m wide, one lane per
direction on every road)::

                 (0,100)        (60,100)
                    |              |
                    |           [stop 10] T-junction J1 at (60, 0)
   (-100,0) ---J2---+----J0--------+------ (100,0)
              [yield 11]  4-way J0 at (0, 0), lights 1..4
                 |  |
           (-60,-100)(0,-100)

* J0 (0, 0): 4-way junction, box half-size 8 m, one traffic light per approach:
  ``LIGHT_IDS = {"east": 1, "north": 2, "west": 3, "south": 4}`` keyed by the direction the
  approaching traffic drives (light 1 controls eastbound traffic coming from the west arm).
* J1 (60, 0): T-junction with a side road to the north; stop sign ``STOP_SIGN_ID`` = 10 on the
  side road's southbound approach.
* J2 (-60, 0): T-junction with a side road to the south; yield sign ``YIELD_SIGN_ID`` = 11 on
  the side road's northbound approach.
* Junction-internal lanes (``turn`` = straight / left / right) for every allowed movement, a
  turn region (the lane's area) for every left and right turn, road centre lines are lane
  markers (``left_is_marker``), the main road's outer edges are painted (``right_is_marker``),
  the side roads have kerbs only, and one footpath (``allows_vehicles`` False) north of the main
  road between x = 10 and x = 50, and one crosswalk over J0's west arm (``CROSSWALK_X``).
* Lane graph: successors where lanes meet end to start (road -> junction-internal -> road);
  one lane per direction, so no neighbours; driving side right.

``grid_map(rows, cols, spacing)`` builds a grid of 4-way light-controlled junctions (4 lights
each) for benchmarks (``tgn_ros.scene.grid_traffic`` drives vehicles on it); ``random_snapshot`` places
vehicles on a map's approach lanes.
``example_snapshot(stamp)`` is a hand-placed scene on ``builtin_map()``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..types import ActorHistories, ElementKind, LightState, SceneSnapshot
from .lane_graph import along_polyline
from .map_format import ControlRegion, Crosswalk, Lane, MapData, TrafficElement, TurnRegion, infer_successors

LANE_WIDTH = 3.5
LIGHT_IDS = {"east": 1, "north": 2, "west": 3, "south": 4}
STOP_SIGN_ID = 10
YIELD_SIGN_ID = 11
CROSSWALK_X = -11.0  # the crosswalk over J0's west arm, 3 m wide, centred on this x
_DIR_NAMES = {0: "east", 1: "north", 2: "west", 3: "south"}  # heading = k * 90 deg


# ---------------------------------------------------------------------------------- geometry
def _unit(theta: float) -> np.ndarray:
    return np.array([math.cos(theta), math.sin(theta)])


def _right(theta: float) -> np.ndarray:
    """Right-hand normal of heading ``theta``."""
    return np.array([math.sin(theta), -math.cos(theta)])


def offset_polyline(points: np.ndarray, offset: float) -> np.ndarray:
    """Offset a polyline (P, 2) to its LEFT by ``offset`` metres (negative = right)."""
    p = np.asarray(points, float)
    d = np.diff(p, axis=0)
    d /= np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)[:, None]
    t = np.concatenate([d[:1], d[:-1] + d[1:], d[-1:]], axis=0)  # vertex tangents
    t /= np.maximum(np.hypot(t[:, 0], t[:, 1]), 1e-12)[:, None]
    return p + offset * np.stack([-t[:, 1], t[:, 0]], axis=1)


def _bezier(p0, h0, p1, h1, n: int = 16) -> np.ndarray:
    """Cubic Bezier from p0 (heading h0) to p1 (heading h1), (n, 2)."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    k = 0.55 * float(np.hypot(*(p1 - p0)))
    c0, c1 = p0 + k * _unit(h0), p1 - k * _unit(h1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * c0 + 3 * (1 - t) * t ** 2 * c1 + t ** 3 * p1


def _lane(lane_id: str, centre: np.ndarray, left_marker: bool, right_marker: bool,
          turn: Optional[str] = None, vehicles: bool = True, width: float = LANE_WIDTH) -> Lane:
    return Lane(lane_id, centre, offset_polyline(centre, width / 2), offset_polyline(centre, -width / 2),
                allows_vehicles=vehicles, left_is_marker=left_marker, right_is_marker=right_marker, turn=turn)


def _crosswalk(cid: str, p0, p1, width: float = 3.0) -> Crosswalk:
    centre = np.linspace(np.asarray(p0, float), np.asarray(p1, float), 2)
    left, right = offset_polyline(centre, width / 2), offset_polyline(centre, -width / 2)
    return Crosswalk(cid, centre, np.concatenate([left, right[::-1]], axis=0), None, "built-in map")


# ---------------------------------------------------------------------------------- networks
@dataclass
class _Junction:
    name: str
    centre: np.ndarray
    half: float                       # box half-size: lanes end/start this far from the centre
    control: str = "none"             # "lights" | "stop" | "yield" | "none"
    controlled_arm: Optional[int] = None  # for stop/yield: the arm (k*90 deg outward) with the sign
    first_id: int = 0                 # element ids: first_id + approach index


def _network(name: str, junctions: Sequence[_Junction], roads: Sequence[Tuple], footpaths=()) -> MapData:
    """Build lanes/regions/elements. ``roads``: (a, b, painted_edges) with a/b a junction index or
    a dead-end point; every road is axis-aligned and carries one lane each way."""
    lanes: List[Lane] = []
    regions: List[TurnRegion] = []
    elements: List[TrafficElement] = []
    arms: Dict[int, Dict[int, bool]] = {i: {} for i in range(len(junctions))}  # junction -> arm k -> painted

    def endpoint(ref):
        if isinstance(ref, int):
            return junctions[ref].centre, junctions[ref].half
        return np.asarray(ref, float), 0.0

    for r_i, (a, b, painted) in enumerate(roads):
        pa, ha = endpoint(a)
        pb, hb = endpoint(b)
        theta = math.atan2(*(pb - pa)[::-1])
        length = float(np.hypot(*(pb - pa)))
        for direction, (p_from, h_from, p_to, h_to, th) in enumerate(
                [(pa, ha, pb, hb, theta), (pb, hb, pa, ha, theta + math.pi)]):
            u, rn = _unit(th), _right(th)
            start = p_from + u * h_from + rn * LANE_WIDTH / 2
            end = p_from + u * (length - h_to) + rn * LANE_WIDTH / 2
            n = max(2, int(length // 10) + 1)
            centre = np.linspace(start, end, n)
            lanes.append(_lane(f"{name}_r{r_i}_{direction}", centre, left_marker=True, right_marker=painted))
        for ref, other_th in ((a, theta), (b, theta + math.pi)):
            if isinstance(ref, int):
                k = int(round(other_th / (math.pi / 2))) % 4
                arms[ref][k] = painted

    for j_i, j in enumerate(junctions):
        ks = sorted(arms[j_i])
        for k_in in ks:
            th_in = (k_in * math.pi / 2) + math.pi           # heading of traffic arriving from arm k_in
            a_in = _unit(k_in * math.pi / 2)
            p_in = j.centre + a_in * j.half + _right(th_in) * LANE_WIDTH / 2
            ends = []
            for k_out in ks:
                if k_out == k_in:
                    continue
                th_out = k_out * math.pi / 2
                p_out = j.centre + _unit(th_out) * j.half + _right(th_out) * LANE_WIDTH / 2
                rel = (k_out - (k_in + 2)) % 4
                turn = {0: "straight", 1: "left", 3: "right"}[rel]
                centre = _bezier(p_in, th_in, p_out, th_out) if turn != "straight" else np.linspace(p_in, p_out, 2)
                lane = _lane(f"{j.name}_{_DIR_NAMES[(k_in + 2) % 4]}_{turn}", centre, False, False, turn=turn)
                lanes.append(lane)
                if turn != "straight":
                    regions.append(TurnRegion(turn, np.concatenate([lane.left_boundary, lane.right_boundary[::-1]])))
                ends.append(p_out)
            kind = None
            if j.control == "lights":
                kind, eid = ElementKind.TRAFFIC_LIGHT, j.first_id + (k_in + 2) % 4
            elif j.control in ("stop", "yield") and k_in == j.controlled_arm:
                kind = ElementKind.STOP_SIGN if j.control == "stop" else ElementKind.YIELD_SIGN
                eid = j.first_id
            if kind is not None:
                elements.append(TrafficElement(
                    int(eid), kind, p_in.copy(), [ControlRegion(p_in.copy(), e.copy()) for e in ends],
                    source=f"{j.name} approach heading {_DIR_NAMES[(k_in + 2) % 4]}"))
    for f_i, (p0, p1) in enumerate(footpaths):
        lanes.append(_lane(f"{name}_walk{f_i}", np.linspace(p0, p1, 2), False, False, vehicles=False, width=2.0))
    elements.sort(key=lambda e: e.id)
    infer_successors(lanes, join_m=0.01)  # lanes meet end to start exactly where they are built to connect
    return MapData(name=name, frame_id="map", lanes=lanes, turn_regions=regions, elements=elements,
                   driving_side="right", lane_graph="source")


def builtin_map() -> MapData:
    """The built-in map (see the module docstring)."""
    # light ids: LIGHT_IDS[heading of the approaching traffic] = 1 + heading index
    junctions = [
        _Junction("J0", np.array([0.0, 0.0]), 8.0, "lights", first_id=1),
        _Junction("J1", np.array([60.0, 0.0]), 6.0, "stop", controlled_arm=1, first_id=STOP_SIGN_ID),
        _Junction("J2", np.array([-60.0, 0.0]), 6.0, "yield", controlled_arm=3, first_id=YIELD_SIGN_ID),
    ]
    roads = [
        (0, 1, True), (1, (100.0, 0.0), True), (2, 0, True), ((-100.0, 0.0), 2, True),
        (0, (0.0, 100.0), True), ((0.0, -100.0), 0, True),
        (1, (60.0, 100.0), False), ((-60.0, -100.0), 2, False),
    ]
    m = _network("builtin", junctions, roads, footpaths=[((10.0, 5.5), (50.0, 5.5))])
    m.crosswalks.append(_crosswalk("J0_west_crossing", (CROSSWALK_X, -LANE_WIDTH - 1.0), (CROSSWALK_X, LANE_WIDTH + 1.0)))
    return m


def grid_map(rows: int = 2, cols: int = 2, spacing: float = 120.0, arm: float = 60.0) -> MapData:
    """rows x cols grid of light-controlled 4-way junctions (4 lights each, ids 1 + 4 * junction
    index + heading index) joined by roads, with dead-end arms of ``arm`` metres outside."""
    junctions, roads = [], []
    for r in range(rows):
        for c in range(cols):
            junctions.append(_Junction(f"J{r}_{c}", np.array([c * spacing, r * spacing]), 8.0, "lights",
                                       first_id=1 + 4 * len(junctions)))
    idx = lambda r, c: r * cols + c
    for r in range(rows):
        for c in range(cols):
            centre = junctions[idx(r, c)].centre
            roads.append((idx(r, c), idx(r, c + 1), True) if c + 1 < cols else (idx(r, c), tuple(centre + [arm, 0]), True))
            roads.append((idx(r, c), idx(r + 1, c), True) if r + 1 < rows else (idx(r, c), tuple(centre + [0, arm]), True))
            if c == 0:
                roads.append((tuple(centre - [arm, 0]), idx(r, c), True))
            if r == 0:
                roads.append((tuple(centre - [0, arm]), idx(r, c), True))
    return _network(f"grid{rows}x{cols}", junctions, roads)


# ---------------------------------------------------------------------------------- actors
def lane_history(lane: Lane, s_now: float, speed: float, dt: float = 0.5, history: int = 5):
    """Constant-speed history along a lane centreline ending at arc length ``s_now``.

    Returns positions (T, 2), velocities (T, 2), current yaw.
    """
    s = s_now - speed * dt * np.arange(history - 1, -1, -1)
    pos, tan = along_polyline(lane.centerline, s)
    return pos, tan * speed, float(math.atan2(tan[-1, 1], tan[-1, 0]))


def _histories(stamp: float, specs: List[Tuple], history: int, dt: float) -> ActorHistories:
    """specs: (track_id, class, lane, s_now, speed, (length, width), n_observed)."""
    a = len(specs)
    pos = np.zeros((a, history, 2))
    vel = np.zeros((a, history, 2))
    mask = np.zeros((a, history), bool)
    yaw = np.zeros(a)
    sizes = np.zeros((a, 2))
    for i, (_, _, lane, s_now, speed, size, n_obs) in enumerate(specs):
        p, v, h = lane_history(lane, s_now, speed, dt, history)
        obs = np.arange(history) >= history - n_obs
        pos[i][obs], vel[i][obs], mask[i] = p[obs], v[obs], obs
        yaw[i], sizes[i] = h, size
    return ActorHistories(stamp, [s[0] for s in specs], [s[1] for s in specs], pos, vel, mask, yaw, sizes)


def example_snapshot(stamp: float = 0.0, history: int = 5, dt: float = 0.5,
                     map_data: Optional[MapData] = None) -> SceneSnapshot:
    """A hand-placed scene on ``builtin_map()`` at ``stamp`` (7 objects, 6 of them vehicles).

    * ``ego``: eastbound, 18 m before J0's stop line at 8 m/s (light 1 GREEN)
    * ``car_1``: westbound, 20 m before J0 at 10 m/s (light 3 GREEN)
    * ``car_2``: northbound, waiting 2 m before J0's stop line (light 2 RED)
    * ``car_3``: southbound, 40 m before J0 at 6 m/s (light 4 not in the input -> UNKNOWN)
    * ``truck_4`` (class ``truck``): on J1's side road, 12 m before the stop sign at 3 m/s
    * ``car_5``: on J2's side road, 10 m before the yield sign at 4 m/s, seen for only 3 states
    * ``ped_1`` (class ``pedestrian``): not a vehicle, the graph builder ignores it
    """
    m = map_data or builtin_map()
    by_id = {l.id: l for l in m.lanes}

    def before_end(lane_id, dist):
        lane = by_id[lane_id]
        length = float(np.sum(np.hypot(*np.diff(lane.centerline, axis=0).T)))
        return lane, length - dist

    # builtin roads: r2 = J2->J0 (dir 0 eastbound), r0 = J0->J1 (dir 1 westbound towards J0),
    # r5 = (0,-100)->J0 (dir 0 northbound), r4 = J0->(0,100) (dir 1 southbound),
    # r6 = J1->(60,100) (dir 1 southbound to J1), r7 = (-60,-100)->J2 (dir 0 northbound to J2)
    specs = [
        ("ego", "car", *before_end("builtin_r2_0", 18.0), 8.0, (4.6, 1.9), history),
        ("car_1", "car", *before_end("builtin_r0_1", 20.0), 10.0, (4.5, 1.8), history),
        ("car_2", "car", *before_end("builtin_r5_0", 2.0), 0.0, (4.4, 1.8), history),
        ("car_3", "passenger", *before_end("builtin_r4_1", 40.0), 6.0, (4.5, 1.8), history),
        ("truck_4", "truck", *before_end("builtin_r6_1", 12.0), 3.0, (8.0, 2.5), history),
        ("car_5", "car", *before_end("builtin_r7_0", 10.0), 4.0, (4.2, 1.8), min(3, history)),
        ("ped_1", "pedestrian", *before_end("builtin_walk0", 20.0), 1.2, (0.5, 0.5), history),
    ]
    actors = _histories(stamp, specs, history, dt)
    lights = {LIGHT_IDS["east"]: LightState.GREEN, LIGHT_IDS["west"]: LightState.GREEN,
              LIGHT_IDS["north"]: LightState.RED}
    return SceneSnapshot(stamp=stamp, actors=actors, light_states=lights, ego_id="ego")


def random_snapshot(map_data: MapData, n_vehicles: int, seed: int = 0, stamp: float = 0.0,
                    history: int = 5, dt: float = 0.5, near_stop_line: float = 20.0) -> SceneSnapshot:
    """``n_vehicles`` vehicles on the map's vehicle approach lanes (lanes ending at an element
    first: one per element while they last, then random), each within ``near_stop_line`` metres
    of its lane's end, 4..12 m/s; ``veh_0`` is the ego.  Deterministic from ``seed``."""
    rng = np.random.default_rng(seed)
    lanes = [l for l in map_data.lanes if l.allows_vehicles and l.turn is None]
    ends = np.array([l.centerline[-1] for l in lanes])
    el_pos = np.array([e.position for e in map_data.elements]).reshape(-1, 2)
    order = []
    for p in el_pos:  # the lane ending at each element first, so every element has an actor
        order.append(int(np.argmin(np.hypot(*(ends - p).T))))
    specs = []
    for i in range(n_vehicles):
        lane = lanes[order[i]] if i < len(order) else lanes[int(rng.integers(len(lanes)))]
        length = float(np.sum(np.hypot(*np.diff(lane.centerline, axis=0).T)))
        s_now = length - float(rng.uniform(1.0, min(near_stop_line, length)))
        specs.append((f"veh_{i}", "car", lane, s_now, float(rng.uniform(4.0, 12.0)), (4.5, 1.8), history))
    return SceneSnapshot(stamp, _histories(stamp, specs, history, dt),
                         {eid: LightState(int(rng.integers(4))) for eid in map_data.light_ids()}, ego_id="veh_0")
