"""Synthetic traffic on a grid map, for the benchmarks (``tgn bench-node``, ``tgn bench-latency``,
``tgn bench-input-limit``, ``tgn soak``) and tests.

``GridTraffic`` (deterministic from its seed): N vehicles drive along the map's vehicle lane
centrelines (lane successors by shared end points, a random movement at each junction), keep a
7 m gap to the vehicle ahead on their lane, stop at the stop line of a red or yellow light, and
leave at the dead ends (a new vehicle with a new id enters at a random entry lane, so N stays
constant).  With ``n_pedestrians``, that many pedestrians walk on the sidewalks (``SIDEWALK`` m
to the right of a random straight vehicle lane's centreline, 1.0-1.6 m/s, turning back at the
lane's ends).  Lights cycle per junction (20 s green, 3 s yellow per axis, junctions offset).  The
benchmarks feed it on ``builtin_scene.grid_map`` (4 lights per junction, light ids 1.. in
junction order) and omit one light per junction (the south-bound approach, ``(id - 1) % 4 == 3``)
from the input, which the model must infer.

``grid_for_elements(n)``: rows and columns of the smallest near-square grid map with at least
``n`` lights.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np

from ..types import ElementKind, LightState, ObjectObservation
from .builtin_scene import along_polyline


@dataclass
class _Vehicle:
    track_id: int
    lane: int
    s: float
    speed: float  # desired speed (m/s)
    v: float = 0.0  # current speed


@dataclass
class _Pedestrian:
    track_id: int
    lane: int        # the vehicle lane whose sidewalk it walks on
    s: float         # m along that lane's centreline
    speed: float     # m/s
    sign: float = 1.0  # +1 along the lane's direction, -1 against it


class GridTraffic:
    """Vehicles driving on a map's vehicle lanes, lights cycling, pedestrians on the sidewalks
    (see the module docstring).

    ``step(dt)`` advances the scene; ``observations(t)`` -> ObjectObservations of every vehicle
    (class ``car``) and pedestrian (class ``pedestrian``, ids from ``first_id + PEDESTRIAN_IDS``),
    ``light_states(t)`` -> true state of every map light, ``ended`` -> ids that left in the last
    step.  Deterministic from ``seed``.
    """

    GAP = 7.0            # m, bumper to bumper-ish gap kept to the vehicle ahead on the same lane
    GREEN, YELLOW = 20.0, 3.0
    SIDEWALK = 4.0       # m right of a lane centreline: where the pedestrians walk
    PEDESTRIAN_IDS = 5_000_000  # pedestrian k has track id first_id + PEDESTRIAN_IDS + k

    def __init__(self, map_data, n_vehicles: int, seed: int = 0, t0: float = 0.0, first_id: int = 1,
                 n_pedestrians: int = 0):
        self.map = map_data
        self.rng = np.random.default_rng(seed)
        self.lanes = [l for l in map_data.lanes if l.allows_vehicles]
        self.length = np.array([float(np.sum(np.hypot(*np.diff(l.centerline, axis=0).T))) for l in self.lanes])
        starts = np.array([l.centerline[0] for l in self.lanes])
        ends = np.array([l.centerline[-1] for l in self.lanes])
        d = np.hypot(*(ends[:, None, :] - starts[None, :, :]).transpose(2, 0, 1))  # (L, L) end i -> start j
        self.succ = [list(np.flatnonzero(d[i] < 0.5)) for i in range(len(self.lanes))]
        has_pred = (d < 0.5).any(axis=0)
        self.entries = list(np.flatnonzero(~has_pred)) or list(range(len(self.lanes)))
        # the light controlling each lane (its end point is the element position)
        self.lane_light: Dict[int, int] = {}
        self.light_ids = []
        for e in map_data.elements:
            if e.kind != ElementKind.TRAFFIC_LIGHT:
                continue
            self.light_ids.append(int(e.id))
            dist = np.hypot(*(ends - np.asarray(e.position)[None]).T)
            for i in np.flatnonzero(dist < 0.5):
                if self.lanes[i].turn is None:
                    self.lane_light[int(i)] = int(e.id)
        self.t = t0
        self.next_id = int(first_id)
        self.ended: List[str] = []
        self.vehicles: List[_Vehicle] = []
        # first one vehicle on each controlled approach, 5..25 m before the stop line, then random
        order = sorted(self.lane_light)
        for k in range(n_vehicles):
            if k < len(order):
                lane = order[k]
                s = max(0.0, self.length[lane] - float(self.rng.uniform(5.0, 25.0)))
            else:
                lane = int(self.rng.integers(len(self.lanes)))
                s = float(self.rng.uniform(0.0, self.length[lane]))
            self.vehicles.append(self._new(lane, s))
        # the pedestrians from a generator of their own: the vehicles are the same with or without them
        walk_rng = np.random.default_rng([int(seed), 1])
        self.pedestrians: List[_Pedestrian] = []
        straight = [i for i, l in enumerate(self.lanes) if l.turn is None] or list(range(len(self.lanes)))
        for k in range(int(n_pedestrians)):
            lane = int(straight[int(walk_rng.integers(len(straight)))])
            self.pedestrians.append(_Pedestrian(int(first_id) + self.PEDESTRIAN_IDS + k, lane,
                                                float(walk_rng.uniform(0.0, self.length[lane])),
                                                float(walk_rng.uniform(1.0, 1.6)),
                                                1.0 if walk_rng.random() < 0.5 else -1.0))

    def _new(self, lane: int, s: float) -> _Vehicle:
        v = _Vehicle(self.next_id, int(lane), float(s), float(self.rng.uniform(6.0, 12.0)))
        v.v = v.speed
        self.next_id += 1
        return v

    def visible_lights(self, t: float) -> Dict[int, LightState]:
        """Light id -> true state at ``t`` of the lights the benchmarks put in the input: all but
        the south-bound approach of each junction (``(id - 1) % 4 == 3``, left for the model to
        infer)."""
        return {lid: LightState(s) for lid, s in self.light_states(t).items() if (lid - 1) % 4 != 3}

    def light_states(self, t: float) -> Dict[int, int]:
        """Light id -> true LightState value (RED 0, YELLOW 1, GREEN 2) at ``t``."""
        period = 2 * (self.GREEN + self.YELLOW)
        out = {}
        for lid in self.light_ids:
            j, k = divmod(lid - 1, 4)        # junction index, heading index (0 E, 1 N, 2 W, 3 S)
            ph = (t + 7.0 * j) % period
            axis_ew = k in (0, 2)
            first = ph < self.GREEN + self.YELLOW
            mine = first == axis_ew
            local = ph if first else ph - (self.GREEN + self.YELLOW)
            out[lid] = (2 if local < self.GREEN else 1) if mine else 0
        return out

    def step(self, dt: float) -> None:
        self.t += dt
        self._walk(dt)
        lights = self.light_states(self.t)
        self.ended = []
        by_lane: Dict[int, List[_Vehicle]] = {}
        for v in self.vehicles:
            by_lane.setdefault(v.lane, []).append(v)
        limit = {}
        for lane, vs in by_lane.items():
            vs.sort(key=lambda v: -v.s)
            stop = math.inf
            lid = self.lane_light.get(lane)
            if lid is not None and lights[lid] != 2:
                stop = self.length[lane] - 1.0
            for v in vs:  # front to back
                limit[id(v)] = stop
                stop = v.s - self.GAP
        for i, v in enumerate(self.vehicles):
            lim = limit[id(v)]
            want = v.s + v.speed * dt
            if want > lim:  # stop behind the leader / at the stop line (never back up)
                want = max(v.s, lim)
            v.v = (want - v.s) / dt
            v.s = want
            while v.s > self.length[v.lane]:
                nxt = self.succ[v.lane]
                if not nxt:  # left the map: a new vehicle enters
                    self.ended.append(str(v.track_id))
                    lane = int(self.entries[int(self.rng.integers(len(self.entries)))])
                    self.vehicles[i] = v = self._new(lane, 0.0)
                    break
                v.s -= self.length[v.lane]
                v.lane = int(nxt[int(self.rng.integers(len(nxt)))])

    def _walk(self, dt: float) -> None:
        """Every pedestrian ``dt`` s on along its sidewalk, turning back at the lane's ends."""
        for p in self.pedestrians:
            p.s += p.sign * p.speed * dt
            end = float(self.length[p.lane])
            if p.s > end or p.s < 0.0:
                p.s = min(max(p.s, 0.0), end)
                p.sign = -p.sign

    def pedestrian_poses(self) -> List[Tuple[str, float, float, float]]:
        """(track id, x, y, yaw) of every pedestrian now (``SIDEWALK`` m right of its lane)."""
        out = []
        for p in self.pedestrians:
            pt, tan = along_polyline(self.lanes[p.lane].centerline, np.array([p.s]))
            tx, ty = float(tan[0, 0]), float(tan[0, 1])
            x, y = float(pt[0, 0]) + self.SIDEWALK * ty, float(pt[0, 1]) - self.SIDEWALK * tx
            out.append((str(p.track_id), x, y, math.atan2(p.sign * ty, p.sign * tx)))
        return out

    def poses(self) -> List[Tuple[str, float, float, float]]:
        """(track id, x, y, yaw) of every vehicle now."""
        out = []
        for v in self.vehicles:
            p, tan = along_polyline(self.lanes[v.lane].centerline, np.array([v.s]))
            out.append((str(v.track_id), float(p[0, 0]), float(p[0, 1]), math.atan2(tan[0, 1], tan[0, 0])))
        return out

    def observations(self):
        return ([ObjectObservation(tid, "car", self.t, x, y, yaw, 4.5, 1.8) for tid, x, y, yaw in self.poses()]
                + [ObjectObservation(tid, "pedestrian", self.t, x, y, yaw, 0.6, 0.6)
                   for tid, x, y, yaw in self.pedestrian_poses()])


def grid_for_elements(elements: int) -> Tuple[int, int]:
    """rows, cols of the smallest near-square grid of 4-light junctions with >= ``elements`` lights."""
    n = max(1, -(-int(elements) // 4))
    rows = max(1, int(math.floor(math.sqrt(n))))
    cols = -(-n // rows)
    return rows, cols
