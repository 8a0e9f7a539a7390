"""Spatial index of vehicle lane centrelines: distance from query points to the nearest one.

Used by the parked rule of ``tgn_ros.tracking.history.HistoryBuffer`` (a stationary vehicle far from
every vehicle lane is parked).

The centrelines of lanes with ``allows_vehicles`` are cut into pieces of at most ``spacing``
metres (the polyline vertices are kept, so the pieces lie exactly on the centreline) and each
piece is bucketed by its midpoint into a uniform grid of ``cell`` metre cells.  A query looks at
the 3 x 3 cells around its own cell and returns the exact point-to-segment distance to the
nearest piece found there.

Range: a piece within distance r of a query has its midpoint within r + spacing / 2 of it, so
every distance up to ``max_distance = cell - spacing / 2`` is exact.  Farther results are not
reliable and are returned as ``inf`` ("no vehicle lane within ``max_distance``").
"""
from __future__ import annotations

import math

import numpy as np

from .map_format import MapData


class VehicleLaneIndex:
    """Uniform-grid index over vehicle-lane centreline pieces.

    ``spacing`` (m): maximum piece length; ``cell`` (m): grid cell size, must exceed
    ``spacing``.  ``num_segments`` pieces are indexed; ``max_distance`` is the exact range.
    """

    def __init__(self, map_data: MapData, spacing: float = 1.0, cell: float = 10.0):
        if not (math.isfinite(spacing) and spacing > 0):
            raise ValueError(f"VehicleLaneIndex: spacing must be a positive number, got {spacing!r}")
        if not (math.isfinite(cell) and cell > spacing):
            raise ValueError(f"VehicleLaneIndex: cell must be a number > spacing ({spacing}), got {cell!r}")
        self.spacing = float(spacing)
        self.cell = float(cell)
        self.max_distance = self.cell - 0.5 * self.spacing
        starts, ends = [], []
        for lane in map_data.lanes:
            if not lane.allows_vehicles:
                continue
            a, b = _split_polyline(np.asarray(lane.centerline, np.float64), self.spacing)
            starts.append(a)
            ends.append(b)
        if starts:
            a = np.concatenate(starts)
            b = np.concatenate(ends)
        else:
            a = np.zeros((0, 2))
            b = np.zeros((0, 2))
        self.num_segments = int(a.shape[0])
        if self.num_segments:
            mid = 0.5 * (a + b)
            self._origin = mid.min(axis=0) - self.cell
            ij = np.floor((mid - self._origin) / self.cell).astype(np.int64)
            self._nx = int(ij[:, 0].max()) + 2
            self._ny = int(ij[:, 1].max()) + 2
            keys = ij[:, 0] * self._ny + ij[:, 1]
            order = np.argsort(keys, kind="stable")
            self._keys = keys[order]
            d = (b - a)[order]
            dd = np.einsum("ij,ij->i", d, d)
            # packed per piece: ax, ay, dx, dy, 1 / |d|^2 (0 for a zero-length piece)
            self._seg = np.column_stack([a[order], d, np.where(dd > 0, 1.0 / np.where(dd > 0, dd, 1.0), 0.0)])
        else:
            self._origin = np.zeros(2)
            self._nx = self._ny = 0
            self._keys = np.zeros((0,), np.int64)
            self._seg = np.zeros((0, 5))

    def distance(self, points: np.ndarray) -> np.ndarray:
        """points (K, 2) map frame -> (K,) distance (m) to the nearest vehicle centreline.

        ``inf`` where no vehicle centreline lies within ``max_distance``; ``nan`` for a
        non-finite query point.
        """
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"VehicleLaneIndex.distance: points must have shape (K, 2), got {p.shape}")
        k = p.shape[0]
        out = np.full((k,), np.inf)
        finite = np.all(np.isfinite(p), axis=1)
        out[~finite] = np.nan
        if k == 0 or self.num_segments == 0 or not finite.any():
            return out
        qi = np.flatnonzero(finite)
        q = p[qi]
        ij = np.floor((q - self._origin) / self.cell).astype(np.int64)  # (Q, 2)
        off = np.array([(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)], np.int64)  # (9, 2)
        nij = ij[:, None, :] + off[None]  # (Q, 9, 2)
        inside = (nij[..., 0] >= 0) & (nij[..., 0] < self._nx) & (nij[..., 1] >= 0) & (nij[..., 1] < self._ny)
        nk = np.where(inside, nij[..., 0] * self._ny + nij[..., 1], -1)
        lo = np.searchsorted(self._keys, nk, side="left")
        hi = np.searchsorted(self._keys, nk, side="right")
        cnt = np.where(inside, hi - lo, 0).ravel()  # (Q*9,)
        total = int(cnt.sum())
        if total == 0:
            return out
        # flat candidate list: segment index lo + (0 .. cnt-1) for every (query, cell)
        first = np.repeat(lo.ravel(), cnt)
        run_start = np.repeat(np.cumsum(cnt) - cnt, cnt)
        seg = first + (np.arange(total) - run_start)
        qid = np.repeat(np.repeat(np.arange(q.shape[0]), 9), cnt)
        s = self._seg[seg]  # (N, 5)
        qq = q[qid]
        rx = qq[:, 0] - s[:, 0]
        ry = qq[:, 1] - s[:, 1]
        t = np.clip((rx * s[:, 2] + ry * s[:, 3]) * s[:, 4], 0.0, 1.0)
        dist = np.hypot(rx - t * s[:, 2], ry - t * s[:, 3])
        # candidates are grouped by query (row-major over (query, cell)): reduce per group
        per_q = cnt.reshape(-1, 9).sum(axis=1)
        has = per_q > 0
        best = np.full((q.shape[0],), np.inf)
        best[has] = np.minimum.reduceat(dist, (np.cumsum(per_q) - per_q)[has])
        best[best > self.max_distance] = np.inf
        out[qi] = best
        return out


def _split_polyline(pts: np.ndarray, spacing: float):
    """(P, 2) polyline -> pieces (starts (N, 2), ends (N, 2)) of length <= spacing."""
    a = pts[:-1]
    d = pts[1:] - a
    length = np.hypot(d[:, 0], d[:, 1])
    n = np.maximum(1, np.ceil(length / spacing).astype(np.int64))
    seg = np.repeat(np.arange(a.shape[0]), n)
    k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
    f0 = (k / n[seg])[:, None]
    f1 = ((k + 1) / n[seg])[:, None]
    return a[seg] + f0 * d[seg], a[seg] + f1 * d[seg]
