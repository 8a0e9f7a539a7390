"""Queries over a map's lane graph: which lanes a pose lies on, where their successors lead, the
reference paths along every branch ahead.

``LaneGraph(map_data)`` reads the graph of ``tgn_ros.scene.map_format`` (successors, neighbours;
a map made in code without one gets it inferred from the geometry first,
``map_format.infer_lane_graph``).  Which lanes an object may use is a *use*: ``"vehicle"``
(``Lane.allows_vehicles``), ``"bicycle"`` (``Lane.bicycles``) or ``"any"``.

* ``match(xy, yaw, ...)``: the lanes whose centreline passes within ``max_distance`` of a point
  with a heading within ``max_dyaw`` of the object's yaw, best first, each with its arc length,
  signed lateral offset and the matching weight 1 / max(d^2 / sigma_d^2 + dyaw^2 / sigma_yaw^2,
  1e-6) (Autoware ``map_based_prediction``'s lanelet likelihood);
* ``possible_paths(lane, length, use)``: every lane sequence that starts with ``lane`` and
  follows successors until its length (the first lane counted whole) reaches ``length``
  (lanelet2's ``RoutingGraph.possiblePaths``);
* ``reference_paths(lane, length, use, spacing)``: those sequences as centreline polylines
  resampled every ``spacing`` metres (``ReferencePath``);
* ``project(lane, xy)``, ``bound_offsets(lane, xy)``, ``neighbour(lane, side)``, ``length(lane)``,
  ``centerline(lane)``, ``successors(lane, use)``, ``allows(lane, use)``, ``polyline(lanes)``.

Positions are map-frame metres; headings radians, counter-clockwise from +x.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .map_format import Lane, MapData, Neighbour, infer_lane_graph

USES = ("vehicle", "bicycle", "any")
MAX_PATHS = 64  # possible_paths stops branching beyond this many sequences
REFERENCE_CACHE = 4096  # reference paths kept per graph (the lanes do not change, the objects move on them)


@dataclass(frozen=True)
class LaneMatch:
    """One lane a pose lies on."""

    lane: str        # lane id
    s: float         # arc length of the nearest centreline point (m)
    offset: float    # signed lateral offset from the centreline (m, + = left of the direction of travel)
    distance: float  # distance to the centreline (m)
    dyaw: float      # object yaw - lane heading there, wrapped to [-pi, pi] (rad)
    weight: float    # matching weight (module docstring)


@dataclass(frozen=True)
class ReferencePath:
    """A lane sequence and its centreline, ``points`` (M, 2) every ``spacing`` m from the start of
    the first lane (the last point is the end of the last lane), ``s`` (M,) their arc lengths."""

    lanes: Tuple[str, ...]
    points: np.ndarray
    s: np.ndarray


def wrap_angle(a):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def arc_lengths(poly: np.ndarray) -> np.ndarray:
    """(P, 2) polyline -> (P,) cumulative arc length from its first point."""
    p = np.asarray(poly, float)
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])


def along_polyline(polyline: np.ndarray, s: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Points (K, 2) and unit tangents (K, 2) at arc lengths ``s`` (K,) (extrapolated linearly
    before the start and after the end)."""
    p = np.asarray(polyline, float)
    seg = np.diff(p, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    s = np.asarray(s, float)
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    tan = seg[i] / np.maximum(seg_len[i], 1e-12)[:, None]
    return p[i] + tan * (s - cum[i])[:, None], tan


def resample_every(poly: np.ndarray, spacing: float) -> np.ndarray:
    """(P, 2) polyline -> (M, 2) points every ``spacing`` m along it, its last point included."""
    p = np.asarray(poly, float)
    s = arc_lengths(p)
    if s[-1] <= 1e-9:
        return p[:1].copy()
    q = np.arange(0.0, s[-1], spacing)
    q = np.append(q, s[-1]) if s[-1] - q[-1] > 1e-6 else q
    return np.stack([np.interp(q, s, p[:, 0]), np.interp(q, s, p[:, 1])], axis=1)


def project_to_polyline(poly: np.ndarray, xy: np.ndarray, cum: Optional[np.ndarray] = None
                        ) -> Tuple[float, float, float, float]:
    """Nearest point of the polyline ``poly`` (P, 2) to ``xy`` (2,): (arc length s, signed lateral
    offset (+ left), distance, heading of the segment there).  Before the first / after the last
    point the end segments are extended, so s can be negative or beyond the length.  ``cum``
    (P,): the polyline's ``arc_lengths`` when the caller has them."""
    p = np.asarray(poly, float)
    q = np.asarray(xy, float)
    a = p[:-1]
    ab = p[1:] - a
    ll = ab[:, 0] * ab[:, 0] + ab[:, 1] * ab[:, 1]
    seg = np.sqrt(ll)
    if cum is None:
        cum = np.concatenate([[0.0], np.cumsum(seg)])
    if not np.any(ll > 1e-12):
        return 0.0, 0.0, float(math.hypot(q[0] - p[0, 0], q[1] - p[0, 1])), 0.0
    rx, ry = q[0] - a[:, 0], q[1] - a[:, 1]
    t = (rx * ab[:, 0] + ry * ab[:, 1]) / np.where(ll > 1e-12, ll, 1.0)
    t = np.where(ll > 1e-12, t, 0.0)
    tc = np.minimum(np.maximum(t, 0.0), 1.0)
    valid = np.flatnonzero(ll > 1e-12)
    first, last = valid[0], valid[-1]
    tc[first] = min(t[first], 1.0)   # extend the first segment backwards
    tc[last] = max(t[last], 0.0)     # and the last one forwards
    dx, dy = rx - tc * ab[:, 0], ry - tc * ab[:, 1]
    d = np.hypot(dx, dy)
    d[ll <= 1e-12] = np.inf
    k = int(np.argmin(d))
    cross = float(ab[k, 0] * ry[k] - ab[k, 1] * rx[k]) / float(seg[k])
    return float(cum[k] + tc[k] * seg[k]), cross, float(d[k]), math.atan2(float(ab[k, 1]), float(ab[k, 0]))


def join_polylines(parts: Sequence[np.ndarray]) -> np.ndarray:
    """Concatenate polylines (each (P_i, 2)), dropping a point that repeats the previous end."""
    out = [np.asarray(parts[0], float)]
    for p in parts[1:]:
        p = np.asarray(p, float)
        if float(np.hypot(*(p[0] - out[-1][-1]))) < 1e-6:
            p = p[1:]
        if len(p):
            out.append(p)
    return np.concatenate(out, axis=0)


class LaneGraph:
    """The lane graph of one map (module docstring); built once, read by every query."""

    def __init__(self, map_data: MapData):
        if not map_data.lane_graph:
            infer_lane_graph(map_data)
        self.map = map_data
        self.lanes: Dict[str, Lane] = {l.id: l for l in map_data.lanes}
        self._ids: List[str] = [l.id for l in map_data.lanes]
        self._cl: Dict[str, np.ndarray] = {l.id: np.asarray(l.centerline, float) for l in map_data.lanes}
        self._len: Dict[str, float] = {k: float(arc_lengths(v)[-1]) for k, v in self._cl.items()}
        if self._ids:
            lo = np.array([self._cl[k].min(axis=0) for k in self._ids])
            hi = np.array([self._cl[k].max(axis=0) for k in self._ids])
        else:
            lo = hi = np.zeros((0, 2))
        self._lo, self._hi = lo, hi
        self._use = {u: np.array([self._allowed(self.lanes[k], u) for k in self._ids], bool) for u in USES}
        self._refs: Dict[Tuple[Tuple[str, ...], float], ReferencePath] = {}

    @staticmethod
    def _allowed(lane: Lane, use: str) -> bool:
        if use == "vehicle":
            return bool(lane.allows_vehicles)
        if use == "bicycle":
            return lane.bicycles
        if use == "any":
            return True
        raise ValueError(f"LaneGraph: use must be one of {USES}, got {use!r}")

    def allows(self, lane_id: str, use: str) -> bool:
        """The lane allows ``use`` (``USES``)."""
        return self._allowed(self.lanes[lane_id], use)

    # ------------------------------------------------------------------ single lanes
    def length(self, lane_id: str) -> float:
        """Centreline length (m)."""
        return self._len[lane_id]

    def centerline(self, lane_id: str) -> np.ndarray:
        """(P, 2) centreline of the lane."""
        return self._cl[lane_id]

    def project(self, lane_id: str, xy: np.ndarray) -> Tuple[float, float, float, float]:
        """(s, signed offset (+ left), distance, lane heading) of ``xy`` (2,) on the lane's centreline."""
        return project_to_polyline(self._cl[lane_id], xy)

    def bound_offsets(self, lane_id: str, xy: np.ndarray) -> Tuple[float, float]:
        """Distances (m) from ``xy`` (2,) to the lane's left and right boundary, signed positive
        when the point lies inside (right of the left bound, left of the right bound)."""
        lane = self.lanes[lane_id]
        _, off_l, _, _ = project_to_polyline(lane.left_boundary, xy)
        _, off_r, _, _ = project_to_polyline(lane.right_boundary, xy)
        return -off_l, off_r

    def neighbour(self, lane_id: str, side: str) -> Optional[Neighbour]:
        """The lane's ``"left"`` or ``"right"`` neighbour (``Neighbour``: lane id, lane change allowed)."""
        if side not in ("left", "right"):
            raise ValueError(f"LaneGraph.neighbour: side must be 'left' or 'right', got {side!r}")
        n = getattr(self.lanes[lane_id], side)
        return n if n is not None and n.lane in self.lanes else None

    def successors(self, lane_id: str, use: str = "any") -> List[str]:
        """Ids of the lanes that continue ``lane_id`` and allow ``use``."""
        return [s for s in self.lanes[lane_id].successors if s in self.lanes and self.allows(s, use)]

    # ------------------------------------------------------------------ matching
    def match(self, xy: np.ndarray, yaw: float, max_distance: float = 3.0, max_dyaw: float = 0.785,
              use: str = "vehicle", sigma_offset: float = 0.5, sigma_yaw: float = math.radians(5.0)
              ) -> List[LaneMatch]:
        """The lanes ``xy`` (2,) with heading ``yaw`` lies on (module docstring), best weight first.

        A lane matches when its centreline (not extended past its ends) passes within
        ``max_distance`` of the point and |yaw - lane heading| < ``max_dyaw`` there."""
        p = np.asarray(xy, float)
        if not (np.all(np.isfinite(p)) and math.isfinite(yaw)) or not self._ids:
            return []
        near = self._use[use] & np.all(self._lo - max_distance <= p, axis=1) & np.all(p <= self._hi + max_distance, axis=1)
        out: List[LaneMatch] = []
        for k in np.flatnonzero(near):
            lid = self._ids[k]
            cl = self._cl[lid]
            s, off, dist, heading = project_to_polyline(cl, p)
            if s < -1e-6 or s > self._len[lid] + 1e-6:  # beyond an end: the distance to the polyline itself
                end = cl[0] if s < 0 else cl[-1]
                dist = float(np.hypot(*(p - end)))
            if dist > max_distance:
                continue
            dyaw = float(wrap_angle(yaw - heading))
            if abs(dyaw) >= max_dyaw:
                continue
            w = 1.0 / max((off / sigma_offset) ** 2 + (dyaw / sigma_yaw) ** 2, 1e-6)
            out.append(LaneMatch(lid, float(np.clip(s, 0.0, self._len[lid])), off, dist, dyaw, w))
        out.sort(key=lambda m: (-m.weight, m.lane))
        return out

    # ------------------------------------------------------------------ following
    def possible_paths(self, lane_id: str, length: float, use: str = "any") -> List[Tuple[str, ...]]:
        """Every lane sequence from ``lane_id`` along successors allowing ``use`` until its total
        length (``lane_id`` counted whole) reaches ``length`` or it ends; no lane twice in one
        sequence; at most ``MAX_PATHS`` sequences (the first found, depth first, successors in
        map order)."""
        out: List[Tuple[str, ...]] = []
        stack: List[Tuple[Tuple[str, ...], float]] = [((lane_id,), self._len[lane_id])]
        while stack and len(out) < MAX_PATHS:
            seq, total = stack.pop()
            nxt = [s for s in self.successors(seq[-1], use) if s not in seq] if total < length else []
            if not nxt:
                out.append(seq)
                continue
            for s in reversed(nxt):
                stack.append((seq + (s,), total + self._len[s]))
        return out

    def polyline(self, lanes: Sequence[str]) -> np.ndarray:
        """(P, 2) centreline of a lane sequence, joined end to start."""
        return join_polylines([self._cl[l] for l in lanes])

    def reference_path(self, lanes: Sequence[str], spacing: float = 0.5) -> ReferencePath:
        """The centreline of a lane sequence resampled every ``spacing`` m (cached)."""
        key = (tuple(lanes), float(spacing))
        ref = self._refs.get(key)
        if ref is None:
            if len(self._refs) >= REFERENCE_CACHE:
                self._refs.clear()
            pts = resample_every(self.polyline(key[0]), spacing)
            ref = self._refs[key] = ReferencePath(key[0], pts, arc_lengths(pts))
        return ref

    def reference_paths(self, lane_id: str, length: float, use: str = "any",
                        spacing: float = 0.5) -> List[ReferencePath]:
        """``possible_paths`` as centrelines resampled every ``spacing`` m (``ReferencePath``)."""
        return [self.reference_path(seq, spacing) for seq in self.possible_paths(lane_id, length, use)]
