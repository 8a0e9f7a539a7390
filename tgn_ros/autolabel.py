"""Interaction autolabeler for actor -> actor edges (paper 3.2).

``label_interactions(positions, mask, sizes, edges, dt)`` gives every directed edge (i, j)
(``i = edges[0]``, ``j = edges[1]``) the label ``Interaction.IGNORING`` / ``GOING`` /
``YIELDING`` of i towards j, or -1 (unlabelled), from the actors' ground-truth future
positions in the map frame.

Time axis: ``positions[:, k]`` is the state at time ``k * dt``.  Pass the current state as
index 0 followed by the horizon (T = 1 + 12): a path then starts where the actor is now, so a
conflict at t = 0 and the leader / follower test below see the present configuration.  (Only
differences of times are compared, so a future-only array works too, it just cannot see t=0.)

Rule, for the unordered pair {i, j} (so labels are antisymmetric by construction):

1. Paths: the polyline through each actor's valid future positions (``mask`` True and finite),
   in time order; masked steps are bridged by a straight segment.  An actor with fewer than
   two valid positions leaves all its edges unlabelled (-1); self-edges are -1 too.
2. Tolerance ``tol`` = mean of the two widths (``sizes[:, 1]``), or ``tolerance`` if given.
   The paths *conflict* if some segment of one comes within ``tol`` of some segment of the
   other.  No conflict -> IGNORING (this covers parallel lanes: side by side, same direction,
   lateral gap > tol).
3. Conflict point on each path: the first point along i's path (continuous, not only at
   vertices) whose distance to j's path is <= tol, reached at time ``t_i`` (linear in time along
   each segment); likewise ``t_j`` along j's path.  I.e. the moment each actor enters the
   other's swept corridor.
4. Following (same lane, same direction): if one actor *starts* inside the other's corridor
   (its first valid position is within tol of the other's path -- it is ahead on the other's
   path at the start, the leader) and the path headings at the two conflict points differ by
   at most ``follow_angle`` (30 deg), the pair is IGNORING both ways.  Headings are the chord
   direction over +-``heading_arc`` m of path around the conflict point.
5. Otherwise: ``|t_i - t_j| <= tie_time`` -> IGNORING (simultaneous; rare); ``t_i < t_j`` ->
   (i, j) GOING and (j, i) YIELDING; ``t_i > t_j`` -> (i, j) YIELDING and (j, i) GOING.
   Merges (paths joining from headings > ``follow_angle`` apart, neither starting in the
   other's corridor) are conflicts like crossings: who enters the shared part first goes.
   A cut-in ahead of another actor is likewise a conflict (the cut-in actor goes).

Stationary actors (case d): a path shorter than ``min_path_length`` (0.5 m) is a point (or a
small blob) and has no heading, so rule 4 never applies to it.  It conflicts with every
actor whose path passes within tol of it; being there from the start (t = its first valid
time) it GOES and the passing actor YIELDS -- unless that actor also starts within tol (tie
-> IGNORING).  With ground-truth futures a path can only pass that close to a standing
vehicle when it squeezes by it, so this is rare.

Known limitation: a vehicle that stops within tol of a crossing path and waits there before
the other passes "arrives" first and is labelled GOING; with ``tol`` = mean width (~1.8 m) and
stop lines set back from crossing lanes this does not happen in normal traffic.

Vectorised over unordered pairs: a bounding-box test per path pair, then per segment pair,
exact segment-segment distances on the survivors, and a closed-form corridor entry point
(capsule = two disks + a band) per close segment pair.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from .types import Interaction

_IGN, _GO, _YLD = int(Interaction.IGNORING), int(Interaction.GOING), int(Interaction.YIELDING)


def label_interactions(positions: np.ndarray, mask: np.ndarray, sizes: np.ndarray, edges: np.ndarray,
                       dt: float = 0.5, tolerance: Optional[float] = None,
                       follow_angle: float = math.radians(30.0), tie_time: float = 0.05,
                       min_path_length: float = 0.5, heading_arc: float = 1.0) -> np.ndarray:
    """Labels of directed actor edges.

    positions (A, T, 2) map frame, index k at time k*dt (index 0 = current state);
    mask (A, T) bool; sizes (A, 2) (length, width); edges (2, E) int actor indices.
    Returns (E,) int64: ``Interaction`` value of i towards j, or -1 (unlabelled).
    """
    return _analyse(positions, mask, sizes, edges, dt, tolerance, follow_angle, tie_time,
                    min_path_length, heading_arc)[0]


def conflict_times(positions: np.ndarray, mask: np.ndarray, sizes: np.ndarray, edges: np.ndarray,
                   dt: float = 0.5, tolerance: Optional[float] = None,
                   min_path_length: float = 0.5) -> np.ndarray:
    """Diagnostics: (E, 2) times (s) at which i enters j's corridor and j enters i's (rule 3).

    NaN where the paths do not conflict or the edge is unlabelled.
    """
    return _analyse(positions, mask, sizes, edges, dt, tolerance, math.radians(30.0), 0.05,
                    min_path_length, 1.0)[1]


def _analyse(positions, mask, sizes, edges, dt, tolerance, follow_angle, tie_time,
             min_path_length, heading_arc):
    pos = np.asarray(positions, dtype=np.float64)
    msk = np.asarray(mask, dtype=bool)
    siz = np.asarray(sizes, dtype=np.float64)
    edg = np.asarray(edges)
    if pos.ndim != 3 or pos.shape[2] != 2:
        raise ValueError(f"label_interactions: positions must have shape (A, T, 2), got {pos.shape}")
    a_n, t_n = pos.shape[:2]
    if msk.shape != (a_n, t_n):
        raise ValueError(f"label_interactions: mask must have shape {(a_n, t_n)}, got {msk.shape}")
    if siz.shape != (a_n, 2):
        raise ValueError(f"label_interactions: sizes must have shape {(a_n, 2)}, got {siz.shape}")
    if edg.ndim != 2 or edg.shape[0] != 2:
        raise ValueError(f"label_interactions: edges must have shape (2, E), got {edg.shape}")
    if edg.size and not np.issubdtype(edg.dtype, np.integer):
        raise ValueError(f"label_interactions: edges must be integer, got {edg.dtype}")
    edg = edg.astype(np.int64)
    e_n = edg.shape[1]
    if e_n and (edg.min() < 0 or edg.max() >= a_n):
        raise ValueError(f"label_interactions: edges index actors outside [0, {a_n})")
    if tolerance is None and not (np.all(np.isfinite(siz[:, 1])) and np.all(siz[:, 1] > 0)):
        raise ValueError("label_interactions: sizes[:, 1] (width) must be finite and > 0")
    if tolerance is not None and not (math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"label_interactions: tolerance must be finite and >= 0, got {tolerance!r}")
    out = np.full((e_n,), -1, np.int64)
    times = np.full((e_n, 2), np.nan)
    if e_n == 0 or t_n < 2:
        return out, times

    # ---- compressed paths: valid points first (time order kept), tail padded with the last one
    valid = msk & np.all(np.isfinite(pos), axis=2)
    n_valid = valid.sum(axis=1)
    order = np.argsort(~valid, axis=1, kind="stable")
    pc = np.take_along_axis(pos, order[..., None], axis=1)
    tc = order.astype(np.float64) * float(dt)
    last = np.maximum(n_valid - 1, 0)
    tail = np.arange(t_n)[None, :] > last[:, None]
    rows = np.arange(a_n)
    pc = np.where(tail[..., None], pc[rows, last][:, None, :], pc)
    tc = np.where(tail, tc[rows, last][:, None], tc)
    pc = np.where(np.isfinite(pc), pc, 0.0)  # actors with no valid point (never used)
    seg = pc[:, 1:] - pc[:, :-1]                                  # (A, S, 2)
    seg_len = np.hypot(seg[..., 0], seg[..., 1])                  # (A, S)
    cum = np.concatenate([np.zeros((a_n, 1)), np.cumsum(seg_len, axis=1)], axis=1)  # (A, T)
    path_len = cum[:, -1]
    has_heading = path_len >= min_path_length
    usable = n_valid >= 2

    # ---- unordered pairs
    i_e, j_e = edg
    lo_e = np.minimum(i_e, j_e)
    hi_e = np.maximum(i_e, j_e)
    key = lo_e * a_n + hi_e
    ukey, inv = np.unique(key, return_inverse=True)
    pu = ukey // a_n
    pv = ukey % a_n
    n_p = ukey.shape[0]
    pair_lab = np.full((n_p,), -1, np.int64)  # label of pu towards pv
    pair_t = np.full((n_p, 2), np.nan)         # entry times of pu, pv
    ok = (pu != pv) & usable[pu] & usable[pv]
    pair_lab[ok] = _IGN
    if tolerance is None:
        tol_p = 0.5 * (siz[pu, 1] + siz[pv, 1])
    else:
        tol_p = np.full((n_p,), float(tolerance))

    # path bounding boxes
    bmin = pc.min(axis=1)
    bmax = pc.max(axis=1)
    cand = ok & np.all(bmin[pu] - tol_p[:, None] <= bmax[pv], axis=1) & \
        np.all(bmin[pv] - tol_p[:, None] <= bmax[pu], axis=1)
    cp = np.flatnonzero(cand)
    if cp.size:
        _label_candidates(cp, pu, pv, tol_p, pc, tc, seg, seg_len, cum, has_heading,
                          follow_angle, tie_time, heading_arc, pair_lab, pair_t)

    # ---- back to directed edges
    lab = pair_lab[inv]
    swap = (i_e != lo_e) & (lab > _IGN)
    lab = np.where(swap, np.where(lab == _GO, _YLD, _GO), lab)
    out[:] = lab
    pt = pair_t[inv]
    times[:] = np.where((i_e == lo_e)[:, None], pt, pt[:, ::-1])
    return out, times


def _label_candidates(cp, pu, pv, tol_p, pc, tc, seg, seg_len, cum, has_heading,
                      follow_angle, tie_time, heading_arc, pair_lab, pair_t):
    """Fill pair_lab for candidate pairs cp (indices into the unordered-pair arrays)."""
    u = pu[cp]
    v = pv[cp]
    tol = tol_p[cp]
    p0 = pc[:, :-1]
    p1 = pc[:, 1:]
    smin = np.minimum(p0, p1)  # (A, S, 2)
    smax = np.maximum(p0, p1)
    # segment-pair bounding boxes (C, S, S)
    t3 = tol[:, None, None]
    near = (smin[u][:, :, None, 0] - t3 <= smax[v][:, None, :, 0]) & \
           (smin[v][:, None, :, 0] - t3 <= smax[u][:, :, None, 0]) & \
           (smin[u][:, :, None, 1] - t3 <= smax[v][:, None, :, 1]) & \
           (smin[v][:, None, :, 1] - t3 <= smax[u][:, :, None, 1])
    c_idx, a_idx, b_idx = np.nonzero(near)
    if c_idx.size == 0:
        return
    uu = u[c_idx]
    vv = v[c_idx]
    tt = tol[c_idx]
    a0 = p0[uu, a_idx]
    da = seg[uu, a_idx]
    b0 = p0[vv, b_idx]
    db = seg[vv, b_idx]
    dist, sa, sb = _segment_distance(a0, da, b0, db)
    close = dist <= tt
    if not close.any():
        return
    c_idx, a_idx, b_idx = c_idx[close], a_idx[close], b_idx[close]
    uu, vv, tt = uu[close], vv[close], tt[close]
    a0, da, b0, db, sa, sb = a0[close], da[close], b0[close], db[close], sa[close], sb[close]
    # corridor entry: first parameter on each segment within tol of the other segment
    ea = _entry(a0, da, b0, db, sa, tt)
    eb = _entry(b0, db, a0, da, sb, tt)
    time_u = tc[uu, a_idx] + ea * (tc[uu, a_idx + 1] - tc[uu, a_idx])
    time_v = tc[vv, b_idx] + eb * (tc[vv, b_idx + 1] - tc[vv, b_idx])
    arc_u = cum[uu, a_idx] + ea * seg_len[uu, a_idx]
    arc_v = cum[vv, b_idx] + eb * seg_len[vv, b_idx]
    start_u = (a_idx == 0) & (ea == 0.0)
    start_v = (b_idx == 0) & (eb == 0.0)
    n_c = cp.shape[0]
    # per candidate: earliest entry (ties: the first in the arrays)
    fu = _argmin_per_group(c_idx, time_u, n_c)
    fv = _argmin_per_group(c_idx, time_v, n_c)
    hit = fu >= 0
    ci = np.flatnonzero(hit)
    fu, fv = fu[hit], fv[hit]
    tu, tv = time_u[fu], time_v[fv]
    su, sv = start_u[fu], start_v[fv]
    hu = _path_heading(pc, cum, u[ci], arc_u[fu], heading_arc)
    hv = _path_heading(pc, cum, v[ci], arc_v[fv], heading_arc)
    dh = np.abs((hu - hv + np.pi) % (2 * np.pi) - np.pi)
    following = (su | sv) & has_heading[u[ci]] & has_heading[v[ci]] & (dh <= follow_angle)
    lab = np.where(tu < tv, _GO, _YLD)
    lab = np.where(following | (np.abs(tu - tv) <= tie_time), _IGN, lab)
    pair_lab[cp[ci]] = lab
    pair_t[cp[ci], 0] = tu
    pair_t[cp[ci], 1] = tv


def _cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _point_segment(p, s0, d):
    """Distance (N,) and clamped parameter (N,) of points p to segments s0 + t d."""
    dd = np.einsum("ij,ij->i", d, d)
    rel = p - s0
    t = np.where(dd > 0, np.einsum("ij,ij->i", rel, d) / np.where(dd > 0, dd, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    diff = rel - t[:, None] * d
    return np.hypot(diff[:, 0], diff[:, 1]), t


def _segment_distance(a0, da, b0, db):
    """Exact 2-D segment-segment distance (N,) and parameters (sa, sb) of a closest pair."""
    n = a0.shape[0]
    d1, t1 = _point_segment(a0, b0, db)          # a0 -> b: sa 0, sb t1
    d2, t2 = _point_segment(a0 + da, b0, db)     # a1 -> b: sa 1, sb t2
    d3, t3 = _point_segment(b0, a0, da)          # b0 -> a: sa t3, sb 0
    d4, t4 = _point_segment(b0 + db, a0, da)     # b1 -> a: sa t4, sb 1
    d = np.stack([d1, d2, d3, d4])
    k = np.argmin(d, axis=0)
    r = np.arange(n)
    sa = np.stack([np.zeros(n), np.ones(n), t3, t4])[k, r]
    sb = np.stack([t1, t2, np.zeros(n), np.ones(n)])[k, r]
    dist = d[k, r]
    # proper intersection
    den = _cross(da, db)
    w = b0 - a0
    safe = np.where(np.abs(den) > 1e-12, den, 1.0)
    ia = _cross(w, db) / safe
    ib = _cross(w, da) / safe
    inter = (np.abs(den) > 1e-12) & (ia >= 0) & (ia <= 1) & (ib >= 0) & (ib <= 1)
    dist = np.where(inter, 0.0, dist)
    sa = np.where(inter, ia, sa)
    sb = np.where(inter, ib, sb)
    return dist, sa, sb


def _entry(a0, da, b0, db, s_star, tol):
    """First s in [0, 1] with dist(a0 + s da, segment b0 + t db) <= tol (N,).

    Exact: the tol-capsule around segment b is the union of two disks and a band; the entry
    into each along the line is solved in closed form and the earliest one in [0, 1] is
    taken.  ``s_star`` (a parameter known to be within tol) is the fallback against rounding.
    """
    best = np.full(s_star.shape, np.inf)
    aa = np.einsum("ij,ij->i", da, da)
    t2 = tol * tol
    for c in (b0, b0 + db):  # the two end disks
        w = a0 - c
        bq = np.einsum("ij,ij->i", da, w)
        cq = np.einsum("ij,ij->i", w, w) - t2
        disc = bq * bq - aa * cq
        moving = aa > 0
        root = np.sqrt(np.maximum(disc, 0.0))
        safe = np.where(moving, aa, 1.0)
        s_in = np.where(moving, (-bq - root) / safe, np.where(cq <= 0, -np.inf, np.inf))
        s_out = np.where(moving, (-bq + root) / safe, np.where(cq <= 0, np.inf, -np.inf))
        hit = (disc >= 0) & (s_out >= 0) & (s_in <= 1)
        best = np.where(hit, np.minimum(best, np.maximum(s_in, 0.0)), best)
    # the band: 0 <= along <= |db|, |across| <= tol, both linear in s
    lb = np.hypot(db[:, 0], db[:, 1])
    ok_b = lb > 0
    inv = np.where(ok_b, 1.0 / np.where(ok_b, lb, 1.0), 0.0)
    ux, uy = db[:, 0] * inv, db[:, 1] * inv
    w = a0 - b0
    x0 = w[:, 0] * ux + w[:, 1] * uy
    xs = da[:, 0] * ux + da[:, 1] * uy
    y0 = -w[:, 0] * uy + w[:, 1] * ux
    ys = -da[:, 0] * uy + da[:, 1] * ux
    lo = np.zeros(s_star.shape)
    hi = np.ones(s_star.shape)
    for c0, cs, vmin, vmax in ((x0, xs, 0.0, lb), (y0, ys, -tol, tol)):
        flat = np.abs(cs) < 1e-15
        safe = np.where(flat, 1.0, cs)
        r1 = (vmin - c0) / safe
        r2 = (vmax - c0) / safe
        inside_flat = (c0 >= vmin) & (c0 <= vmax)
        lo = np.maximum(lo, np.where(flat, np.where(inside_flat, -np.inf, np.inf), np.minimum(r1, r2)))
        hi = np.minimum(hi, np.where(flat, np.where(inside_flat, np.inf, -np.inf), np.maximum(r1, r2)))
    band = ok_b & (lo <= hi)
    best = np.where(band, np.minimum(best, lo), best)
    best = np.minimum(best, s_star)
    return np.clip(best, 0.0, 1.0)


def _argmin_per_group(group, value, n_groups):
    """Index (into value) of the minimum per group id in [0, n_groups); -1 for empty groups."""
    out = np.full((n_groups,), -1, np.int64)
    if group.size == 0:
        return out
    order = np.lexsort((value, group))
    g_sorted = group[order]
    first = np.ones(g_sorted.shape, bool)
    first[1:] = g_sorted[1:] != g_sorted[:-1]
    out[g_sorted[first]] = order[first]
    return out


def _path_heading(pc, cum, actor, arc, half):
    """Heading (N,) of the chord over [arc - half, arc + half] (clamped) along each path."""
    length = cum[actor, -1]
    pa = _point_at(pc, cum, actor, np.clip(arc - half, 0.0, length))
    pb = _point_at(pc, cum, actor, np.clip(arc + half, 0.0, length))
    d = pb - pa
    return np.arctan2(d[:, 1], d[:, 0])


def _point_at(pc, cum, actor, s):
    """Point (N, 2) at arc length s (N,) along the compressed paths of ``actor`` (N,)."""
    t_n = pc.shape[1]
    c = cum[actor]  # (N, T)
    k = np.clip((c <= s[:, None]).sum(axis=1) - 1, 0, t_n - 2)
    r = np.arange(actor.shape[0])
    c0 = c[r, k]
    ln = c[r, k + 1] - c0
    w = np.where(ln > 0, (s - c0) / np.where(ln > 0, ln, 1.0), 0.0)
    p0 = pc[actor, k]
    p1 = pc[actor, k + 1]
    return p0 + np.clip(w, 0.0, 1.0)[:, None] * (p1 - p0)
