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
* ``reference_path(lanes, spacing)``: one sequence's resampled centreline (cached per graph);
* ``project(lane, xy)``, ``bound_offsets(lane, xy)``, ``neighbour(lane, side)``, ``length(lane)``,
  ``centerline(lane)``, ``successors(lane, use)``, ``allows(lane, use)``, ``polyline(lanes)``.

Positions are map-frame metres; headings radians, counter-clockwise from +x.  ``match`` projects
onto every candidate lane's segments in one vectorised pass; ``Polyline`` holds a polyline ready
for repeated projections (the lanes' centrelines and bounds are kept as such).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..geometry import arc_lengths, wrap_angle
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
    the first lane (the last point is the end of the last lane), ``s`` (M,) their arc lengths,
    ``tangents`` (max(M - 1, 1), 2) the unit direction of each segment."""

    lanes: Tuple[str, ...]
    points: np.ndarray
    s: np.ndarray
    tangents: np.ndarray

    def at(self, s: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Points (K, 2) and unit tangents (K, 2) at arc lengths ``s`` (K,), extrapolated along the
        first / last segment before the start / past the end."""
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.tangents) - 1)
        tan = self.tangents[i]
        return self.points[i] + tan * (np.asarray(s, float) - self.s[i])[:, None], tan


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


class Polyline:
    """A polyline (P, 2) prepared for repeated projections: its non-degenerate segments' starts,
    directions, 1 / length^2, lengths, arc lengths at their starts and headings; the first segment
    extends backwards and the last forwards (``lo`` / ``hi``: the clamp of the segment parameter)."""

    __slots__ = ("ax", "ay", "dx", "dy", "inv", "seg", "cum", "head", "lo", "hi", "start")

    def __init__(self, poly: np.ndarray):
        p = np.asarray(poly, float)
        ab = np.diff(p, axis=0)
        seg = np.hypot(ab[:, 0], ab[:, 1])
        cum = np.concatenate([[0.0], np.cumsum(seg)])[:-1]
        ok = seg > 1e-6
        self.start = p[0].copy()
        self.ax, self.ay = p[:-1][ok, 0].copy(), p[:-1][ok, 1].copy()
        self.dx, self.dy = ab[ok, 0].copy(), ab[ok, 1].copy()
        self.seg, self.cum = seg[ok], cum[ok]
        self.inv = 1.0 / (self.seg * self.seg)
        self.head = np.arctan2(self.dy, self.dx)
        n = len(self.seg)
        self.lo, self.hi = np.zeros(n), np.ones(n)
        if n:
            self.lo[0], self.hi[-1] = -np.inf, np.inf

    def project(self, xy) -> Tuple[float, float, float, float]:
        """(arc length s, signed lateral offset (+ left), distance, heading) of ``xy`` (2,) on the
        polyline (end segments extended)."""
        x, y = float(xy[0]), float(xy[1])
        if not len(self.seg):
            return 0.0, 0.0, math.hypot(x - self.start[0], y - self.start[1]), 0.0
        rx, ry = x - self.ax, y - self.ay
        t = np.minimum(np.maximum((rx * self.dx + ry * self.dy) * self.inv, self.lo), self.hi)
        ex, ey = rx - t * self.dx, ry - t * self.dy
        k = int(np.argmin(ex * ex + ey * ey))
        cross = (self.dx[k] * ry[k] - self.dy[k] * rx[k]) / self.seg[k]
        return (float(self.cum[k] + t[k] * self.seg[k]), float(cross), float(math.hypot(ex[k], ey[k])),
                float(self.head[k]))


def project_to_polyline(poly: np.ndarray, xy: np.ndarray) -> Tuple[float, float, float, float]:
    """Nearest point of the polyline ``poly`` (P, 2) to ``xy`` (2,): (arc length s, signed lateral
    offset (+ left), distance, heading of the segment there).  Before the first / after the last
    point the end segments are extended, so s can be negative or beyond the length."""
    return Polyline(poly).project(xy)


def _first_direction(poly: np.ndarray) -> np.ndarray:
    """(2,) unit direction of the first non-degenerate segment of ``poly`` (P, 2); +x when none."""
    d = np.diff(np.asarray(poly, float), axis=0)
    n = np.hypot(d[:, 0], d[:, 1])
    k = np.flatnonzero(n > 1e-9)
    return d[k[0]] / n[k[0]] if len(k) else np.array([1.0, 0.0])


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
        self._polylines: Dict[Tuple[str, str], Polyline] = {}  # (lane id, "centre" | "left" | "right")
        self._pack_segments()

    def _pack_segments(self) -> None:
        """Every lane's non-degenerate centreline segments in flat arrays (lane by lane), so one
        query projects onto all candidate lanes at once: start (S, 2), direction (S, 2), length
        (S,), arc length at the start (S,), heading (S,), first / last segment of its lane (S,)
        bool; ``_seg_lo`` / ``_seg_hi`` (L,) the lane's range."""
        a, d, length, cum, first, last = [], [], [], [], [], []
        lo, hi, n = [], [], 0
        for k in self._ids:
            cl = self._cl[k]
            ab = np.diff(cl, axis=0)
            seg = np.hypot(ab[:, 0], ab[:, 1])
            c = np.concatenate([[0.0], np.cumsum(seg)])[:-1]
            ok = seg > 1e-6
            m = int(ok.sum())
            lo.append(n)
            hi.append(n + m)
            n += m
            a.append(cl[:-1][ok]); d.append(ab[ok]); length.append(seg[ok]); cum.append(c[ok])
            f = np.zeros(m, bool); e = np.zeros(m, bool)
            if m:
                f[0] = e[-1] = True
            first.append(f); last.append(e)
        cat = lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape)
        self._sa, self._sd = cat(a, (0, 2)).reshape(-1, 2), cat(d, (0, 2)).reshape(-1, 2)
        self._slen, self._scum = cat(length, (0,)), cat(cum, (0,))
        self._shead = np.arctan2(self._sd[:, 1], self._sd[:, 0])
        self._sfirst, self._slast = cat(first, (0,)).astype(bool), cat(last, (0,)).astype(bool)
        self._seg_lo, self._seg_hi = np.asarray(lo, np.int64), np.asarray(hi, np.int64)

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

    def _polyline(self, lane_id: str, which: str) -> Polyline:
        key = (lane_id, which)
        pl = self._polylines.get(key)
        if pl is None:
            lane = self.lanes[lane_id]
            pts = {"centre": lane.centerline, "left": lane.left_boundary, "right": lane.right_boundary}[which]
            pl = self._polylines[key] = Polyline(pts)
        return pl

    def project(self, lane_id: str, xy: np.ndarray) -> Tuple[float, float, float, float]:
        """(s, signed offset (+ left), distance, lane heading) of ``xy`` (2,) on the lane's centreline."""
        return self._polyline(lane_id, "centre").project(xy)

    def bound_offsets(self, lane_id: str, xy: np.ndarray) -> Tuple[float, float]:
        """Distances (m) from ``xy`` (2,) to the lane's left and right boundary, signed positive
        when the point lies inside (right of the left bound, left of the right bound)."""
        _, off_l, _, _ = self._polyline(lane_id, "left").project(xy)
        _, off_r, _, _ = self._polyline(lane_id, "right").project(xy)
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
        x, y = float(p[0]), float(p[1])
        lo, hi = self._lo, self._hi
        near = (self._use[use] & (lo[:, 0] - max_distance <= x) & (x <= hi[:, 0] + max_distance)
                & (lo[:, 1] - max_distance <= y) & (y <= hi[:, 1] + max_distance))
        cand = np.flatnonzero(near)
        cnt = (self._seg_hi - self._seg_lo)[cand]
        cand, cnt = cand[cnt > 0], cnt[cnt > 0]
        if not len(cand):
            return []
        # every segment of every candidate lane: the projection (end segments extended), in one go
        total = int(cnt.sum())
        group = np.repeat(np.arange(len(cand)), cnt)
        idx = np.repeat(self._seg_lo[cand], cnt) + (np.arange(total) - np.repeat(np.cumsum(cnt) - cnt, cnt))
        sa, sd, sl = self._sa[idx], self._sd[idx], self._slen[idx]
        rx, ry = p[0] - sa[:, 0], p[1] - sa[:, 1]
        t = (rx * sd[:, 0] + ry * sd[:, 1]) / (sl * sl)
        tc = np.minimum(np.maximum(t, 0.0), 1.0)
        first, last = self._sfirst[idx], self._slast[idx]
        tc = np.where(first, np.minimum(t, 1.0), tc)
        tc = np.where(last, np.maximum(t, 0.0), tc)
        tc = np.where(first & last, t, tc)
        dist_ext = np.hypot(rx - tc * sd[:, 0], ry - tc * sd[:, 1])
        order = np.lexsort((dist_ext, group))
        best = order[np.searchsorted(group[order], np.arange(len(cand)))]  # nearest segment per lane
        out: List[LaneMatch] = []
        for g, j in zip(range(len(cand)), best.tolist()):
            lid = self._ids[cand[g]]
            sj = float(self._scum[idx[j]] + tc[j] * sl[j])
            off = float(sd[j, 0] * ry[j] - sd[j, 1] * rx[j]) / float(sl[j])
            dist = float(dist_ext[j])
            if sj < -1e-6 or sj > self._len[lid] + 1e-6:  # beyond an end: the distance to the polyline itself
                end = self._cl[lid][0] if sj < 0 else self._cl[lid][-1]
                dist = float(math.hypot(p[0] - end[0], p[1] - end[1]))
            if dist > max_distance:
                continue
            dyaw = float(wrap_angle(yaw - self._shead[idx[j]]))
            if abs(dyaw) >= max_dyaw:
                continue
            w = 1.0 / max((off / sigma_offset) ** 2 + (dyaw / sigma_yaw) ** 2, 1e-6)
            out.append(LaneMatch(lid, min(max(sj, 0.0), self._len[lid]), off, dist, dyaw, w))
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
            if len(pts) < 2:  # a degenerate lane: a point with the lane's first direction
                pts = np.concatenate([pts, pts + 1e-3 * _first_direction(self._cl[key[0][0]])[None]])
            seg = np.diff(pts, axis=0)
            tan = seg / np.maximum(np.hypot(seg[:, 0], seg[:, 1]), 1e-12)[:, None]
            ref = self._refs[key] = ReferencePath(key[0], pts, arc_lengths(pts), tan)
        return ref

    def reference_paths(self, lane_id: str, length: float, use: str = "any",
                        spacing: float = 0.5) -> List[ReferencePath]:
        """``possible_paths`` as centrelines resampled every ``spacing`` m (``ReferencePath``)."""
        return [self.reference_path(seq, spacing) for seq in self.possible_paths(lane_id, length, use)]
