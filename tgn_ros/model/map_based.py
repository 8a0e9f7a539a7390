"""A map-based predictor for every tracked object: Autoware's ``map_based_prediction`` with its
default parameters, in numpy (no ROS, no torch).

``MapBasedPredictor(map_data).predict(positions, velocities, yaws, classes, past_positions)``
returns ``K_i`` paths per object, map-frame positions at ``dt`` steps over the horizon (defaults:
12 steps of 0.5 s = 6 s), with confidences that sum to 1 (``MapBasedResult``).  The lanes come
from the map's lane graph (``tgn_ros.scene.lane_graph``).

Vehicles (``vehicle_classes``; the defaults of ``MapBasedParams`` are Autoware's):

1. below ``min_moving_speed`` (1.39 m/s) the object stands: one path at its position;
2. lane matching: every vehicle lane whose centreline passes within ``match_distance`` (3.0 m)
   with |yaw - lane heading| < ``match_dyaw`` (0.785 rad), weight 1 / max(d^2 / 0.5^2 +
   dyaw^2 / (5 deg)^2, 1e-6) (d: lateral offset); lanes ending within 0.1 m of a better match's
   end are duplicates (Autoware's ``isDuplicated``) and are dropped.  No lane: a straight
   constant-velocity path;
3. reference paths per matched lane: every successor branch of the lane (``LaneGraph
   .possible_paths``) up to v * horizon + the lane's length counted from its start (v * horizon
   beyond the lane's end), the same length from its left / right neighbour where a lane change is
   allowed, centrelines resampled every ``path_spacing`` (0.5 m);
4. lane-change detection (Autoware's ``lat_diff_distance``): the position ``history_time``
   (1.0 s) ago matched to a lane; when the current lane is that lane or reachable from it within
   the distance travelled + 2 m, a LEFT change is detected when the distance to the current lane's
   left bound is below ``lc_dist_ratio`` (0.5) of the lane width and shrank by more than
   ``lc_diff_distance`` (0.29 m) over that second (RIGHT: the mirror), else LANE_FOLLOW;
5. maneuver probabilities: LANE_FOLLOW detected -> follow 1.0, change 0.3 to each side that has a
   path; a change detected and possible -> that change 1.0, follow 0.9, the other side 0; a change
   detected towards a side without a path -> as LANE_FOLLOW without that side; no follow path ->
   1.0 for the side(s) with a path;
6. path confidence = maneuver probability x lane weight, normalised over the object's paths; paths
   that coincide (every point within ``merge_distance``, 0.1 m: the same road reached from two
   matched lanes) are one path with the summed confidence;
7. each path: the object in the path's Frenet frame (arc length s0, lateral offset d0, their rates
   from the velocity; projected onto the centreline of the path's first lane, which every branch
   from it shares), a quintic in d from (d0, d0', 0) to (0, 0, 0) over ``lateral_time`` (5 s)
   and 0 after, constant speed s0' along the path; past the end of the reference path it goes on
   along the last segment's direction (Autoware cuts the path there; here every path has the
   full horizon).

Pedestrians (``pedestrian_classes``): a straight constant-velocity path (confidence 1), plus
Autoware's crosswalk rule on the map's crosswalks: inside a crosswalk, a path to each end it
heads for (its velocity direction between the directions to that end's two corners); outside, for
every crosswalk an end of which it heads for and reaches within the horizon at max(speed,
``min_crosswalk_user_speed`` = 1.39 m/s): a path to that end (the nearer one when both) and on
along the crosswalk to the other end (confidence 1 each, at that speed, standing at the target once
there); confidences normalised.  Bicycles (``bicycle_classes``): as vehicles on the lanes
cyclists may use (``Lane.allows_bicycles``) where one matches (the standing rule too), else as
pedestrians, whatever their speed.  Any other class: a
straight constant-velocity path, ``MapBasedResult.rule`` ``"unknown_class"`` so a caller can count
it.  A non-finite velocity is taken as standing, a non-finite yaw as the velocity's direction; an
object with a non-finite position gets no path (rule ``"invalid"``).

Rules (``MapBasedResult.rule``, one per object): ``lanes``, ``standing``, ``no_lane`` (a vehicle
on no lane: straight), ``pedestrian`` (straight and crosswalk paths; bicycles off the
lanes too), ``unknown_class``, ``invalid``.  Maneuvers (per path): ``lane_follow``,
``left_lane_change``, ``right_lane_change``, ``straight``, ``standing``, ``crosswalk``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..config import GraphSpec
from ..geometry import wrap_angle
from ..scene.lane_graph import LaneGraph, LaneMatch, ReferencePath, along_polyline
from ..scene.map_format import Crosswalk, MapData

LANE_FOLLOW, LEFT_CHANGE, RIGHT_CHANGE = "lane_follow", "left_lane_change", "right_lane_change"
RULES = ("lanes", "standing", "no_lane", "pedestrian", "unknown_class", "invalid")
PEDESTRIAN_CLASSES = ("pedestrian", "person", "walker")
BICYCLE_CLASSES = ("bicycle", "bike", "cyclist")


@dataclass(frozen=True)
class MapBasedParams:
    """Autoware ``map_based_prediction`` defaults (module docstring)."""

    horizon: float = 6.0               # s
    dt: float = 0.5                    # s between output points
    match_distance: float = 3.0        # m, centreline to object
    match_dyaw: float = 0.785          # rad
    sigma_offset: float = 0.5          # m, lane weight
    sigma_yaw_deg: float = 5.0         # deg, lane weight
    duplicate_end: float = 0.1         # m, lanes ending this close to a better match's end are dropped
    min_moving_speed: float = 1.39     # m/s, below: standing
    lateral_time: float = 5.0          # s, the quintic's duration
    path_spacing: float = 0.5          # m, reference path resampling
    history_time: float = 1.0          # s, lane-change detection look-back
    lc_dist_ratio: float = 0.5         # distance to the bound / lane width below which a change may be detected
    lc_diff_distance: float = 0.29     # m closer to the bound over history_time
    follow_prob: float = 1.0
    change_prob: float = 0.3
    follow_prob_when_changing: float = 0.9
    change_prob_when_changing: float = 1.0
    min_crosswalk_user_speed: float = 1.39  # m/s
    merge_distance: float = 0.1        # m, coinciding paths are merged

    @property
    def steps(self) -> int:
        return int(round(self.horizon / self.dt))


@dataclass
class MapBasedResult:
    """Per object i of N: ``paths[i]`` (K_i, T, 2) map-frame positions at t = dt, 2 dt, ... T dt;
    ``confidences[i]`` (K_i,) summing to 1 (K_i = 0 only for rule ``invalid``); ``maneuvers[i]``
    K_i names; ``rule[i]`` (``RULES``)."""

    paths: List[np.ndarray] = field(default_factory=list)
    confidences: List[np.ndarray] = field(default_factory=list)
    maneuvers: List[List[str]] = field(default_factory=list)
    rule: List[str] = field(default_factory=list)

    def counts(self) -> Dict[str, int]:
        """Objects per rule (every rule of ``RULES``, zeros included)."""
        out = {r: 0 for r in RULES}
        for r in self.rule:
            out[r] += 1
        return out

    def most_likely(self, steps: int) -> np.ndarray:
        """(N, T, 2): each object's most confident path (NaN for an object without paths)."""
        out = np.full((len(self.paths), steps, 2), np.nan)
        for i, (p, c) in enumerate(zip(self.paths, self.confidences)):
            if len(c):
                out[i] = p[int(np.argmax(c))]
        return out


def _quintic_inverse(duration: float) -> np.ndarray:
    """(3, 3) inverse of the end conditions' matrix of ``quintic_to_zero``."""
    t = float(duration)
    return np.linalg.inv(np.array([[t ** 3, t ** 4, t ** 5], [3 * t ** 2, 4 * t ** 3, 5 * t ** 4],
                                   [6 * t, 12 * t ** 2, 20 * t ** 3]]))


def quintic_to_zero(d0: float, v0: float, duration: float) -> Tuple[float, float, float]:
    """Coefficients (c3, c4, c5) of d(t) = d0 + v0 t + c3 t^3 + c4 t^4 + c5 t^5 reaching d = d' = d'' = 0
    at t = ``duration`` from d(0) = d0, d'(0) = v0, d''(0) = 0 (Autoware's ``calcLatCoefficients``)."""
    c = _quintic_inverse(duration) @ np.array([-d0 - v0 * duration, -v0, 0.0])
    return float(c[0]), float(c[1]), float(c[2])


def _inside(polygon: np.ndarray, p: np.ndarray) -> bool:
    """Point ``p`` (2,) inside the polygon (Q, 2) (even-odd rule)."""
    x, y = float(p[0]), float(p[1])
    q = np.asarray(polygon, float)
    x0, y0, x1, y1 = q[:, 0], q[:, 1], np.roll(q[:, 0], -1), np.roll(q[:, 1], -1)
    cross = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return bool(np.count_nonzero(cross & (x < xs)) % 2)


@dataclass(frozen=True)
class _CrosswalkEnds:
    """The two ends of a crosswalk: centre and corners ((2,) each) and the crossing's polygon."""

    front: Tuple[np.ndarray, np.ndarray, np.ndarray]
    back: Tuple[np.ndarray, np.ndarray, np.ndarray]
    polygon: np.ndarray


def _crosswalk_ends(c: Crosswalk) -> _CrosswalkEnds:
    cl = np.asarray(c.centerline, float)
    length = float(np.sum(np.hypot(*np.diff(cl, axis=0).T)))
    poly = np.asarray(c.polygon, float)
    area = 0.5 * abs(float(np.dot(poly[:, 0], np.roll(poly[:, 1], -1)) - np.dot(poly[:, 1], np.roll(poly[:, 0], -1))))
    half = 0.5 * (area / length if length > 1e-6 else 2.0)

    def end(p, q):
        d = q - p
        n = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-9)
        return p, p + half * n, p - half * n

    return _CrosswalkEnds(end(cl[0], cl[1]), end(cl[-1], cl[-2]), poly)


class MapBasedPredictor:
    """Map-based paths for every object (module docstring).  Build once per map; ``predict`` per cycle."""

    def __init__(self, map_data: MapData, params: MapBasedParams = MapBasedParams(),
                 vehicle_classes: Sequence[str] = GraphSpec().vehicle_classes,
                 pedestrian_classes: Sequence[str] = PEDESTRIAN_CLASSES,
                 bicycle_classes: Sequence[str] = BICYCLE_CLASSES):
        if not (params.dt > 0 and params.horizon >= params.dt and params.lateral_time > 0 and params.path_spacing > 0):
            raise ValueError(f"MapBasedParams: dt, horizon, lateral_time and path_spacing must be positive, got {params}")
        self.params = params
        self.graph = LaneGraph(map_data)
        self.vehicle_classes = frozenset(c.lower() for c in vehicle_classes)
        self.pedestrian_classes = frozenset(c.lower() for c in pedestrian_classes)
        self.bicycle_classes = frozenset(c.lower() for c in bicycle_classes)
        self._crosswalks = [_crosswalk_ends(c) for c in map_data.crosswalks]
        self._t = params.dt * np.arange(1, params.steps + 1)  # (T,)
        self._quintic = _quintic_inverse(params.lateral_time)  # (3, 3)

    # ------------------------------------------------------------------ entry
    def predict(self, positions: np.ndarray, velocities: np.ndarray, yaws: np.ndarray, classes: Sequence[str],
                past_positions: Optional[np.ndarray] = None, past_dt: float = 0.5) -> MapBasedResult:
        """Paths of N objects.

        ``positions`` (N, 2) and ``velocities`` (N, 2): map frame, m and m/s; ``yaws`` (N,) rad;
        ``classes``: N class names (case-insensitive); ``past_positions`` (N, H, 2) or None: map-frame
        positions before now, entry h at time -(H - h) * ``past_dt`` (the last one ``past_dt``
        before now), NaN where not observed; the one ``history_time`` ago (or the oldest when the
        rows are shorter) feeds the lane-change detection.  Returns ``MapBasedResult``.
        """
        p = np.asarray(positions, float).reshape(-1, 2)
        n = p.shape[0]
        v = np.asarray(velocities, float).reshape(n, 2)
        yaw = np.asarray(yaws, float).reshape(n)
        if len(classes) != n:
            raise ValueError(f"MapBasedPredictor.predict: {len(classes)} classes for {n} objects")
        past = None
        if past_positions is not None:
            past = np.asarray(past_positions, float)
            if past.ndim != 3 or past.shape[0] != n or past.shape[2] != 2:
                raise ValueError(f"MapBasedPredictor.predict: past_positions must have shape (N={n}, H, 2), "
                                 f"got {past.shape}")
        out = MapBasedResult()
        for i in range(n):
            prev = self._past_point(past[i], past_dt) if past is not None else None
            paths, conf, man, rule = self._one(p[i], v[i], float(yaw[i]), str(classes[i]).lower(), prev)
            out.paths.append(paths)
            out.confidences.append(conf)
            out.maneuvers.append(man)
            out.rule.append(rule)
        return out

    def _past_point(self, rows: np.ndarray, past_dt: float) -> Optional[np.ndarray]:
        if rows.shape[0] == 0 or past_dt <= 0:
            return None
        back = int(round(self.params.history_time / past_dt))
        k = max(rows.shape[0] - back, 0)
        return rows[k].copy() if np.all(np.isfinite(rows[k])) else None

    # ------------------------------------------------------------------ per object
    def _one(self, p, v, yaw, cls, prev):
        steps = self.params.steps
        if not np.all(np.isfinite(p)):
            return np.zeros((0, steps, 2)), np.zeros(0), [], "invalid"
        if not np.all(np.isfinite(v)):
            v = np.zeros(2)
        speed = float(np.hypot(*v))
        if not math.isfinite(yaw):
            yaw = math.atan2(v[1], v[0]) if speed > 1e-6 else 0.0
        if cls in self.vehicle_classes:
            if speed < self.params.min_moving_speed:
                return self._standing(p), np.ones(1), ["standing"], "standing"
            matches = self._matches(p, yaw, "vehicle")
            if matches:
                return self._on_lanes(p, v, yaw, speed, matches, "vehicle", prev) + ("lanes",)
            return self._straight(p, v), np.ones(1), ["straight"], "no_lane"
        if cls in self.bicycle_classes:
            # a vehicle on the lanes cyclists may use (the standing rule included), else a pedestrian
            matches = self._matches(p, yaw, "bicycle")
            if not matches:
                return self._pedestrian(p, v, yaw, speed) + ("pedestrian",)
            if speed < self.params.min_moving_speed:
                return self._standing(p), np.ones(1), ["standing"], "standing"
            return self._on_lanes(p, v, yaw, speed, matches, "bicycle", prev) + ("lanes",)
        if cls in self.pedestrian_classes:
            return self._pedestrian(p, v, yaw, speed) + ("pedestrian",)
        return self._straight(p, v), np.ones(1), ["straight"], "unknown_class"

    def _matches(self, p, yaw, use: str) -> List[LaneMatch]:
        """The lanes of ``use`` the object matches (module docstring, 2), best first, duplicates dropped."""
        par = self.params
        return self._drop_duplicates(self.graph.match(p, yaw, par.match_distance, par.match_dyaw, use,
                                                      par.sigma_offset, math.radians(par.sigma_yaw_deg)))

    def _standing(self, p):
        return np.repeat(np.asarray(p, float)[None, None], self.params.steps, axis=1)

    def _straight(self, p, v):
        return (p[None] + self._t[:, None] * v[None])[None]

    def _drop_duplicates(self, matches: List[LaneMatch]) -> List[LaneMatch]:
        kept: List[LaneMatch] = []
        for m in matches:  # best first
            end = self.graph.centerline(m.lane)[-1]
            if all(float(np.hypot(*(end - self.graph.centerline(k.lane)[-1]))) >= self.params.duplicate_end for k in kept):
                kept.append(m)
        return kept

    # ------------------------------------------------------------------ vehicles
    def _on_lanes(self, p, v, yaw, speed, matches, use, prev):
        par = self.params
        paths, conf, man = [], [], []
        frenet: Dict[str, Tuple[float, float, float]] = {}
        for m in matches:
            search = speed * par.horizon + self.graph.length(m.lane)
            groups = {LANE_FOLLOW: self.graph.possible_paths(m.lane, search, use)}
            for side, name in (("left", LEFT_CHANGE), ("right", RIGHT_CHANGE)):
                nb = self.graph.neighbour(m.lane, side)
                ok = nb is not None and nb.lane_change and self.graph.allows(nb.lane, use)
                groups[name] = self.graph.possible_paths(nb.lane, search, use) if ok else []
            maneuver = self._maneuver(p, yaw, m.lane, use, prev)
            probs = self._maneuver_probs(maneuver, groups)
            for name, seqs in groups.items():
                for seq in seqs:
                    if probs[name] <= 0:
                        continue
                    if seq[0] not in frenet:  # the object on the branch's first lane (the branches share it)
                        s0, d0, _, heading = self.graph.project(seq[0], p)
                        frenet[seq[0]] = (s0, d0, heading)
                    paths.append(self._along(p, v, self.graph.reference_path(seq, par.path_spacing), frenet[seq[0]]))
                    conf.append(probs[name] * m.weight)
                    man.append(name)
        if not paths:
            return self._straight(p, v), np.ones(1), ["straight"]
        return self._merge(np.stack(paths), np.asarray(conf, float), man)

    def _maneuver(self, p, yaw, lane, use, prev) -> str:
        par = self.params
        if prev is None:
            return LANE_FOLLOW
        moved = prev - p
        prev_yaw = math.atan2(-moved[1], -moved[0]) if float(np.hypot(*moved)) > 0.5 else yaw
        hits = self.graph.match(prev, prev_yaw, par.match_distance, par.match_dyaw, use,
                                par.sigma_offset, math.radians(par.sigma_yaw_deg))
        if not hits:
            return LANE_FOLLOW
        prev_lane = min(hits, key=lambda h: (abs(h.dyaw), h.lane)).lane
        dist = float(np.hypot(*moved))
        if prev_lane != lane and not any(lane in seq for seq in self.graph.possible_paths(prev_lane, dist + 2.0, use)):
            return LANE_FOLLOW  # the change has happened already
        pl, pr = self.graph.bound_offsets(prev_lane, prev)
        cl, cr = self.graph.bound_offsets(lane, p)
        if abs(pl) + abs(pr) < 1e-3 or abs(cl) + abs(cr) < 1e-3:
            return LANE_FOLLOW
        width = abs(cl) + abs(cr)
        if cl / width < par.lc_dist_ratio and pl - cl > par.lc_diff_distance:
            return LEFT_CHANGE
        if cr / width < par.lc_dist_ratio and pr - cr > par.lc_diff_distance:
            return RIGHT_CHANGE
        return LANE_FOLLOW

    def _maneuver_probs(self, maneuver: str, groups) -> Dict[str, float]:
        par = self.params
        has = {k: bool(v) for k, v in groups.items()}
        if maneuver == LEFT_CHANGE and has[LEFT_CHANGE]:
            return {LEFT_CHANGE: par.change_prob_when_changing, RIGHT_CHANGE: 0.0, LANE_FOLLOW: par.follow_prob_when_changing}
        if maneuver == RIGHT_CHANGE and has[RIGHT_CHANGE]:
            return {RIGHT_CHANGE: par.change_prob_when_changing, LEFT_CHANGE: 0.0, LANE_FOLLOW: par.follow_prob_when_changing}
        if has[LANE_FOLLOW]:
            return {LANE_FOLLOW: par.follow_prob,
                    LEFT_CHANGE: par.change_prob if has[LEFT_CHANGE] and maneuver != LEFT_CHANGE else 0.0,
                    RIGHT_CHANGE: par.change_prob if has[RIGHT_CHANGE] and maneuver != RIGHT_CHANGE else 0.0}
        return {LANE_FOLLOW: 0.0, LEFT_CHANGE: 1.0 if has[LEFT_CHANGE] else 0.0,
                RIGHT_CHANGE: 1.0 if has[RIGHT_CHANGE] else 0.0}

    def _along(self, p, v, ref: ReferencePath, frenet: Tuple[float, float, float]) -> np.ndarray:
        """(T, 2): the quintic lateral path along the reference path at constant speed (module
        docstring); ``frenet`` = (s0, d0, heading) of the object on the path's first lane, where
        every branch from that lane starts."""
        par = self.params
        s0, d0, heading = frenet
        tan = np.array([math.cos(heading), math.sin(heading)])
        nrm = np.array([-tan[1], tan[0]])
        s_vel, d_vel = float(v @ tan), float(v @ nrm)
        c3, c4, c5 = self._quintic @ np.array([-d0 - d_vel * par.lateral_time, -d_vel, 0.0])
        t = self._t
        d = np.where(t < par.lateral_time, d0 + d_vel * t + c3 * t ** 3 + c4 * t ** 4 + c5 * t ** 5, 0.0)
        pts, tangents = ref.at(s0 + s_vel * t)
        return pts + d[:, None] * np.stack([-tangents[:, 1], tangents[:, 0]], axis=1)

    def _merge(self, paths: np.ndarray, conf: np.ndarray, man: List[str]):
        total = float(conf.sum())
        conf = conf / total if total > 0 and math.isfinite(total) else np.full(len(conf), 1.0 / len(conf))
        keep: List[int] = []
        merged = conf.copy()
        for k in np.argsort(-conf, kind="stable"):
            for j in keep:
                if float(np.max(np.hypot(*(paths[k] - paths[j]).T))) < self.params.merge_distance:
                    merged[j] += merged[k]
                    break
            else:
                keep.append(int(k))
        return paths[keep], merged[keep] / merged[keep].sum(), [man[k] for k in keep]

    # ------------------------------------------------------------------ pedestrians
    @staticmethod
    def _heads_for(p, direction, end, horizon, walk_speed) -> bool:
        """Autoware's ``hasPotentialToReach``: the direction of motion lies between the directions to
        the end's two corners and the end is reached within ``horizon`` at max(speed, the minimum)."""
        centre, c1, c2 = end
        to_c = math.atan2(centre[1] - p[1], centre[0] - p[0])
        r1 = float(wrap_angle(math.atan2(c1[1] - p[1], c1[0] - p[0]) - to_c))
        r2 = float(wrap_angle(math.atan2(c2[1] - p[1], c2[0] - p[0]) - to_c))
        rel = float(wrap_angle(direction - to_c))
        if not (min(r1, r2) < rel < max(r1, r2)):
            return False
        return float(np.hypot(*(centre - p))) / walk_speed <= horizon

    def _pedestrian(self, p, v, yaw, speed):
        par = self.params
        paths = [self._straight(p, v)[0]]
        man = ["straight"]
        direction = math.atan2(v[1], v[0]) if speed > 1e-3 else yaw
        walk = max(speed, par.min_crosswalk_user_speed)
        for cw in self._crosswalks:
            if _inside(cw.polygon, p):
                for end in (cw.front, cw.back):
                    if self._heads_for(p, direction, end, math.inf, walk):
                        paths.append(self._walk([p, end[0]], walk))
                        man.append("crosswalk")
                continue
            reach = [end for end in (cw.front, cw.back) if self._heads_for(p, direction, end, par.horizon, walk)]
            if not reach:
                continue
            entry = min(reach, key=lambda e: float(np.hypot(*(e[0] - p))))
            exit_ = cw.back if entry is cw.front else cw.front
            paths.append(self._walk([p, entry[0], exit_[0]], walk))
            man.append("crosswalk")
        conf = np.full(len(paths), 1.0 / len(paths))
        return np.stack(paths), conf, man

    def _walk(self, points, speed: float) -> np.ndarray:
        """(T, 2): along the polyline ``points`` at the walking speed, standing at its end once there."""
        poly = np.asarray(points, float)
        seg = np.hypot(*np.diff(poly, axis=0).T)
        poly = np.concatenate([poly[:1], poly[1:][seg > 1e-6]])
        if len(poly) < 2:
            return self._standing(poly[0])[0]
        length = float(np.sum(np.hypot(*np.diff(poly, axis=0).T)))
        pts, _ = along_polyline(poly, np.minimum(speed * self._t, length))
        return pts
