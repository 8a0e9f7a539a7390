"""Interaction autolabeler for actor -> actor edges (paper 3.2).

Two versions (``LABEL_VERSIONS``; ``tgn build-dataset --labels``): v1 ``label_interactions``
(below, the default) and v2 ``label_interactions_v2`` (its docstring has its rules: a window on
the arrival-time gap, a 12 s look-ahead where the recording has the tracks, a stop-before-the-
conflict-point rule for YIELDING, same-lane followers IGNORING, and -1 for ambiguous pairs, which
the loss skips).  ``label_version_interactions`` dispatches on the version.

v1:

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


# ============================================================================== v2
LABEL_VERSIONS = ("v1", "v2")
#: v2 window on the arrival-time gap |t_i - t_j| (s) of a conflict; pairs with a gap up to
#: ``GAP_AMBIGUOUS_FACTOR`` times it are unlabelled, longer gaps IGNORING.  Chosen from the
#: simulated scenarios (``tgn_ros.dataset_report`` --labels-compare): see ``label_interactions_v2``.
GAP_WINDOW = 2.0  # s; see label_interactions_v2 for how it was chosen
GAP_AMBIGUOUS_FACTOR = 1.5
#: v2 look-ahead (s) beyond the model's 6 s horizon where the recording has the tracks
LOOKAHEAD = 12.0


def label_interactions_v2(positions: np.ndarray, mask: np.ndarray, sizes: np.ndarray, edges: np.ndarray,
                          dt: float = 0.5, headings: Optional[np.ndarray] = None, horizon: float = 6.0,
                          gap_window: float = GAP_WINDOW, ambiguous_factor: float = GAP_AMBIGUOUS_FACTOR,
                          conflict_distance: float = 0.5, follow_angle: float = math.radians(30.0),
                          tie_time: float = 0.05, min_path_length: float = 0.5,
                          stop_speed: float = 1.0, stop_time: float = 1.5, stop_distance: float = 10.0,
                          diagnostics: Optional[dict] = None) -> np.ndarray:
    """Labels v2 of directed actor edges: ``Interaction`` of i towards j, or -1 (unlabelled).

    positions (A, T, 2) map frame, index 0 = the current state, index k at time k*dt, over the
    look-ahead window (``LOOKAHEAD`` = 12 s where the recording has the tracks: T = 1 + 24;
    steps past the end of a track are masked); mask (A, T) bool; sizes (A, 2) (length, width);
    edges (2, E); headings (A,) current yaw (rad) or None.  ``horizon`` (s): the model's horizon.

    Rules, per unordered pair {i, j} (labels antisymmetric by construction), in this order:

    0. An actor with fewer than two valid positions, or a self-edge: -1 (as v1).
    1. Same-lane following -> IGNORING: v1's rule 4 (one starts inside the other's corridor,
       headings at the conflict points within ``follow_angle``), or, with ``headings``, now: the
       two yaws within ``follow_angle`` and one actor ahead of the other with a lateral offset
       (in the rear actor's frame) within the corridor tolerance (mean width) -- a follower
       behind a leader that then turns is IGNORING too.
    2. Stop before the conflict point -> YIELDING: j *waits* (speed below ``stop_speed`` for at
       least ``stop_time``, the wait starting within ``horizon``) and, while it waits, i's path
       crosses the ray of ``stop_distance`` metres ahead of j's waiting position (j's heading
       there), within the tolerance, at a heading more than ``follow_angle`` from j's (a crossing
       or merging path, not a leader on j's lane): (i, j) GOING, (j, i) YIELDING -- even when j
       never enters i's path inside the window (a car that waits before a crossing for the whole
       horizon).  Unless the paths conflict with j arriving first inside the gap window; both
       actors waiting for each other -> -1.
    3. Conflict: the two paths come within ``conflict_distance`` (0.5 m: the centrelines cross or
       merge; v1 used the mean width, so a car creeping to 1.5 m short of a crossing path was in
       conflict).  Arrival times t_i, t_j as v1's rule 3 (entry into the other's corridor of
       half-width = mean width), over the look-ahead window; gap = |t_i - t_j|:
       * the first arrival after ``horizon``: -1 when gap <= ``ambiguous_factor`` * window (an
         interaction beyond the model's horizon), else IGNORING;
       * gap <= ``tie_time``: -1 (simultaneous; who goes is not defined);
       * gap <= ``gap_window``: the first to arrive GOES, the other YIELDS;
       * gap <= ``ambiguous_factor`` * window: -1;  longer: IGNORING (the two use the same road
         space in turn, not an interaction).
    4. Near miss: the paths come within the mean width but not within ``conflict_distance``:
       IGNORING when one of them stands still (path shorter than ``min_path_length``: passing a
       standing vehicle) or gap > window, else -1.
    5. Otherwise IGNORING.

    Why a window of 2 s (``python -m tgn_ros.dataset_report compare-labels``, six training bags
    of six networks, 276 samples): the gaps of conflicting, non-following pairs set in sharply at
    2 s and peak at 2.5 - 3 s -- the headway at which vehicles pass the same point one after
    another (a queue discharging into a merge, turning traffic slotting in behind), which is
    "using the same road space in turn"; only 3 % of the conflicts where the later actor gave way
    and 18 % of the others have a gap under 2 s, and these are the close crossings.  v1's
    positives sit in the headway peak (median 2.75 s, 38 % over 3 s).  The 2 - 3 s band, where
    both kinds mix, is unlabelled; a real yield with a longer gap (the later actor waits) is found
    by the stop rule (rule 2) instead of the gap.

    ``diagnostics``: a dict to fill with per-edge (E,) arrays: ``gap`` (s, inf without a corridor
    entry), ``first`` (first arrival, s), ``conflict`` (rule 3), ``near`` (corridor entry, v1's
    conflict), ``following``, ``waits`` (E, 2) (rule 2: i waits, j waits) and ``later_gave_way``
    (the later of the two slowed below half its current speed, or below ``stop_speed``, before it
    arrived).
    """
    pos = np.asarray(positions, dtype=np.float64)
    msk = np.asarray(mask, dtype=bool)
    edg = np.asarray(edges)
    # v1 analysis on the look-ahead window: corridor entry times (mean-width tolerance), following
    lab_w, t_w = _analyse(pos, msk, sizes, edges, dt, None, follow_angle, tie_time, min_path_length, 1.0)
    if not (math.isfinite(conflict_distance) and conflict_distance >= 0):
        raise ValueError(f"label_interactions_v2: conflict_distance must be finite and >= 0, got {conflict_distance!r}")
    for name, val in (("gap_window", gap_window), ("ambiguous_factor", ambiguous_factor), ("horizon", horizon),
                      ("stop_speed", stop_speed), ("stop_time", stop_time), ("stop_distance", stop_distance)):
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"label_interactions_v2: {name} must be finite and > 0, got {val!r}")
    e_n = edg.shape[1]
    out = np.full((e_n,), -1, np.int64)
    if e_n == 0 or pos.shape[1] < 2:
        return out
    _, t_c = _analyse(pos, msk, sizes, edges, dt, conflict_distance, follow_angle, tie_time, min_path_length, 1.0)
    a_n = pos.shape[0]
    siz = np.asarray(sizes, np.float64)
    edg = edg.astype(np.int64)
    i_e, j_e = edg
    usable = lab_w >= 0
    t_i, t_j = t_w[:, 0], t_w[:, 1]
    near = np.isfinite(t_i) & np.isfinite(t_j)
    gap = np.where(near, np.abs(t_i - t_j), np.inf)
    first = np.where(near, np.minimum(t_i, t_j), np.inf)
    order_lab = np.where(t_i < t_j, _GO, _YLD)  # i towards j when i arrives first
    following = near & (lab_w == _IGN) & (gap > tie_time)  # v1 rule 4 (ties are not following)
    tight = np.isfinite(t_c[:, 0]) & np.isfinite(t_c[:, 1])
    tol = 0.5 * (siz[i_e, 1] + siz[j_e, 1])

    valid = msk & np.all(np.isfinite(pos), axis=2)
    if headings is not None:
        yaw = np.asarray(headings, np.float64).reshape(a_n)
        following |= _same_lane_now(pos[:, 0], valid[:, 0], yaw, i_e, j_e, tol, follow_angle)
    else:
        yaw = None
    waits = _stop_rule(pos, valid, yaw, tol, i_e, j_e, dt, horizon, stop_speed, stop_time, stop_distance,
                       follow_angle, min_path_length)  # (E, 2): i waits for j, j waits for i

    win, amb = float(gap_window), float(gap_window) * float(ambiguous_factor)
    lab = np.full((e_n,), _IGN, np.int64)
    # 4. near miss
    still = _path_length(pos, valid) < min_path_length
    nm = near & ~tight & ~(still[i_e] | still[j_e]) & (gap <= win)
    lab[nm] = -1
    # 3. conflict
    c = tight & near
    lab[c & (gap <= amb)] = -1
    ordered = c & (gap <= win) & (gap > tie_time) & (first <= horizon)
    lab[ordered] = order_lab[ordered]
    # 2. stop before the conflict point (over a conflict unless the waiting actor went first)
    j_waits, i_waits = waits[:, 1], waits[:, 0]
    went_first_i = c & (gap <= win) & (t_i < t_j)  # i arrived first: it did not wait for j
    went_first_j = c & (gap <= win) & (t_j < t_i)
    sj = j_waits & ~i_waits & ~went_first_j
    si = i_waits & ~j_waits & ~went_first_i
    lab[sj] = _GO
    lab[si] = _YLD
    lab[i_waits & j_waits] = -1
    # 1. following; 0. unusable
    lab[following] = _IGN
    lab[~usable] = -1
    out[:] = lab
    if diagnostics is not None:
        diagnostics.update(gap=gap, first=first, conflict=c, near=near, following=following, waits=waits,
                           later_gave_way=_later_gave_way(pos, valid, i_e, j_e, t_i, t_j, dt, stop_speed))
    return out


def _later_gave_way(pos, valid, i_e, j_e, t_i, t_j, dt, stop_speed):
    """(E,) the later-arriving actor slowed below max(stop_speed, half its current speed) before it arrived."""
    step = np.hypot(*np.diff(pos, axis=1).transpose(2, 0, 1)) / float(dt)  # (A, T - 1)
    ok = valid[:, 1:] & valid[:, :-1]
    spd = np.where(ok, step, np.nan)
    v0 = spd[:, 0]
    later = np.where(t_i > t_j, i_e, j_e)
    t_late = np.where(t_i > t_j, t_i, t_j)
    out = np.zeros(len(i_e), bool)
    fin = np.isfinite(t_late)
    k_end = np.where(fin, np.floor(np.where(fin, t_late, 0.0) / float(dt)).astype(np.int64), 0)
    cols = np.arange(spd.shape[1])[None, :]
    before = cols < k_end[:, None]
    s_l = spd[later]
    lim = np.maximum(stop_speed, 0.5 * np.nan_to_num(v0[later], nan=0.0))[:, None]
    with np.errstate(invalid="ignore"):
        out = fin & np.any(before & (s_l < lim), axis=1)
    return out


def _path_length(pos, valid):
    """(A,) length of the polyline through the valid positions."""
    out = np.zeros(pos.shape[0])
    for a in range(pos.shape[0]):
        p = pos[a, valid[a]]
        if len(p) >= 2:
            out[a] = float(np.hypot(*np.diff(p, axis=0).T).sum())
    return out


def _same_lane_now(cur, cur_valid, yaw, i_e, j_e, tol, follow_angle):
    """(E,) True where i and j are now in the same lane, one ahead of the other (rule 1)."""
    d = cur[j_e] - cur[i_e]
    dh = np.abs((yaw[i_e] - yaw[j_e] + np.pi) % (2 * np.pi) - np.pi)
    c, s = np.cos(yaw[i_e]), np.sin(yaw[i_e])
    lat = np.abs(-d[:, 0] * s + d[:, 1] * c)  # lateral offset in i's frame (j ahead or behind)
    ok = cur_valid[i_e] & cur_valid[j_e] & np.all(np.isfinite(d), axis=1) & np.isfinite(dh)
    return ok & (dh <= follow_angle) & (lat <= tol) & (i_e != j_e)


def _stop_rule(pos, valid, yaw, tol, i_e, j_e, dt, horizon, stop_speed, stop_time, stop_distance,
               follow_angle, min_path_length):
    """(E, 2) bool: [e, 0] i waits before j's path while j passes; [e, 1] j waits for i (rule 2)."""
    e_n = len(i_e)
    out = np.zeros((e_n, 2), bool)
    a_n, t_n = valid.shape
    waits = {}
    for a in range(a_n):
        w = _wait_of(pos[a], valid[a], None if yaw is None else yaw[a], dt, horizon, stop_speed, stop_time)
        if w is not None:
            waits[a] = w
    if not waits:
        return out
    times = np.arange(t_n) * float(dt)
    for a, (p_w, h_w, t_s, t_e) in waits.items():
        r0 = p_w
        rd = stop_distance * np.array([math.cos(h_w), math.sin(h_w)])
        for col, waiter, other in ((0, i_e, j_e), (1, j_e, i_e)):
            sel = np.flatnonzero(waiter == a)
            if not len(sel):
                continue
            for e in sel:
                b = int(other[e])
                if b == a:
                    continue
                vb = valid[b]
                pb, tb = pos[b, vb], times[vb]
                if len(pb) < 2:
                    continue
                seg = pb[1:] - pb[:-1]
                sl = np.hypot(seg[:, 0], seg[:, 1])
                moving = sl > 1e-6
                if not moving.any() or sl.sum() < min_path_length:
                    continue
                k = len(seg)
                dist, sa, sb = _segment_distance(np.repeat(r0[None], k, 0), np.repeat(rd[None], k, 0),
                                                 pb[:-1], seg)
                t_hit = tb[:-1] + sb * (tb[1:] - tb[:-1])
                hb = np.arctan2(seg[:, 1], seg[:, 0])
                dh = np.abs((hb - h_w + np.pi) % (2 * np.pi) - np.pi)
                hit = moving & (dist <= tol[e]) & (t_hit >= t_s) & (t_hit <= t_e) & (dh > follow_angle)
                out[e, col] = bool(hit.any())
    return out


def _wait_of(p, v, yaw, dt, horizon, stop_speed, stop_time):
    """(wait position (2,), heading, start s, end s) of the longest wait starting within
    ``horizon``, or None (rule 2)."""
    idx = np.flatnonzero(v)
    if len(idx) < 2:
        return None
    pts = p[idx]
    t = idx * float(dt)
    step = np.hypot(*np.diff(pts, axis=0).T)
    spd = step / np.maximum(np.diff(t), 1e-9)
    slow = spd < stop_speed
    best = None
    k = 0
    while k < len(slow):
        if not slow[k]:
            k += 1
            continue
        m = k
        while m < len(slow) and slow[m]:
            m += 1
        t_s, t_e = t[k], t[m]
        if t_e - t_s >= stop_time and t_s <= horizon and (best is None or t_e - t_s > best[3] - best[2]):
            best = (k, m, t_s, t_e)
        k = m
    if best is None:
        return None
    k, _, t_s, t_e = best
    p_w = pts[k]
    # heading at the wait: chord of the last 2 m driven before it, else the current yaw
    back = np.cumsum(np.concatenate([[0.0], step[:k][::-1]]))
    if back[-1] >= 2.0:
        q = pts[:k + 1][::-1][int(np.searchsorted(back, 2.0))]
        h = math.atan2(p_w[1] - q[1], p_w[0] - q[0])
    elif yaw is not None and math.isfinite(float(yaw)):
        h = float(yaw)
    else:
        return None
    return p_w, h, t_s, t_e


def label_version_interactions(version: str, positions, mask, sizes, edges, dt: float = 0.5,
                               headings=None, horizon_steps: int = 12) -> np.ndarray:
    """Labels of ``version`` ("v1" | "v2"): v1 on the first ``1 + horizon_steps`` positions, v2
    on all of them (the look-ahead window) with ``headings``."""
    if version == "v1":
        return label_interactions(np.asarray(positions)[:, :1 + horizon_steps], np.asarray(mask)[:, :1 + horizon_steps],
                                  sizes, edges, dt=dt)
    if version == "v2":
        return label_interactions_v2(positions, mask, sizes, edges, dt=dt, headings=headings,
                                     horizon=horizon_steps * dt)
    raise ValueError(f"label version must be one of {LABEL_VERSIONS}, got {version!r}")
