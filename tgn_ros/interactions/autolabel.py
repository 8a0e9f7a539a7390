"""Interaction autolabeler for actor -> actor edges (paper 3.2).

Two versions (``LABEL_VERSIONS``; ``tgn build-dataset --labels``): v1 ``label_interactions``
(below, the default) and v2 ``tgn_ros.interactions.autolabel_v2.label_interactions_v2`` (its docstring has its
rules: a window on the arrival-time gap, a 12 s look-ahead where the recording has the tracks, a
stop-before-the-conflict-point rule for YIELDING, same-lane followers IGNORING, and -1 for
ambiguous pairs, which the loss skips; it reuses v1's conflict analysis ``analyse_pairs``).
``tgn_ros.interactions.autolabel_v2.label_version_interactions`` dispatches on the version.  The segment
geometry of both is in ``tgn_ros.interactions.autolabel_geometry``.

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

from ..types import Interaction
from .autolabel_geometry import argmin_per_group, capsule_entry, path_heading, segment_distance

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
    return analyse_pairs(positions, mask, sizes, edges, dt, tolerance, follow_angle, tie_time,
                         min_path_length, heading_arc)[0]


def conflict_times(positions: np.ndarray, mask: np.ndarray, sizes: np.ndarray, edges: np.ndarray,
                   dt: float = 0.5, tolerance: Optional[float] = None,
                   min_path_length: float = 0.5) -> np.ndarray:
    """Diagnostics: (E, 2) times (s) at which i enters j's corridor and j enters i's (rule 3).

    NaN where the paths do not conflict or the edge is unlabelled.
    """
    return analyse_pairs(positions, mask, sizes, edges, dt, tolerance, math.radians(30.0), 0.05,
                         min_path_length, 1.0)[1]


def analyse_pairs(positions, mask, sizes, edges, dt, tolerance, follow_angle, tie_time,
                  min_path_length, heading_arc, tight_tolerance=None):
    """v1's rules 1-5 (module docstring) on every edge: labels (E,) int64 and corridor entry
    times (E, 2) (s; NaN without a conflict), for ``label_interactions``, ``conflict_times``
    and v2 (``tgn_ros.interactions.autolabel_v2``).

    With ``tight_tolerance`` (m) a third result, (E,) bool: the two paths come within it (what
    this analysis at ``tolerance=tight_tolerance`` reports as finite entry times), from the same
    segment distances."""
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
    if tight_tolerance is not None and not (math.isfinite(tight_tolerance) and tight_tolerance >= 0):
        raise ValueError(f"label_interactions: tight_tolerance must be finite and >= 0, got {tight_tolerance!r}")
    out = np.full((e_n,), -1, np.int64)
    times = np.full((e_n, 2), np.nan)
    if e_n == 0 or t_n < 2:
        return (out, times) if tight_tolerance is None else (out, times, np.zeros((e_n,), bool))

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
    pair_tight = np.zeros((n_p,), bool)        # within tight_tolerance
    ok = (pu != pv) & usable[pu] & usable[pv]
    pair_lab[ok] = _IGN
    if tolerance is None:
        tol_p = 0.5 * (siz[pu, 1] + siz[pv, 1])
    else:
        tol_p = np.full((n_p,), float(tolerance))

    # path bounding boxes (within the larger of the two tolerances: the tests below tell them apart)
    tight_p = None if tight_tolerance is None else np.full((n_p,), float(tight_tolerance))
    box_p = tol_p if tight_p is None else np.maximum(tol_p, tight_p)
    bmin = pc.min(axis=1)
    bmax = pc.max(axis=1)
    cand = ok & np.all(bmin[pu] - box_p[:, None] <= bmax[pv], axis=1) & \
        np.all(bmin[pv] - box_p[:, None] <= bmax[pu], axis=1)
    cp = np.flatnonzero(cand)
    if cp.size:
        _label_candidates(cp, pu, pv, tol_p, pc, tc, seg, seg_len, cum, has_heading,
                          follow_angle, tie_time, heading_arc, pair_lab, pair_t, tight_p, pair_tight)

    # ---- back to directed edges
    lab = pair_lab[inv]
    swap = (i_e != lo_e) & (lab > _IGN)
    lab = np.where(swap, np.where(lab == _GO, _YLD, _GO), lab)
    out[:] = lab
    pt = pair_t[inv]
    times[:] = np.where((i_e == lo_e)[:, None], pt, pt[:, ::-1])
    return (out, times) if tight_tolerance is None else (out, times, pair_tight[inv])


def _boxes_within(smin_u, smax_u, smin_v, smax_v, t):
    """Segment-pair boxes within tolerance ``t`` (broadcast) of each other, in both axes."""
    return ((smin_u[..., 0] - t <= smax_v[..., 0]) & (smin_v[..., 0] - t <= smax_u[..., 0]) &
            (smin_u[..., 1] - t <= smax_v[..., 1]) & (smin_v[..., 1] - t <= smax_u[..., 1]))


def _label_candidates(cp, pu, pv, tol_p, pc, tc, seg, seg_len, cum, has_heading,
                      follow_angle, tie_time, heading_arc, pair_lab, pair_t, tight_p=None, pair_tight=None):
    """Fill pair_lab for candidate pairs cp (indices into the unordered-pair arrays); with
    ``tight_p`` (pairs' tight tolerances) also ``pair_tight``: a segment pair within it."""
    u = pu[cp]
    v = pv[cp]
    tol = tol_p[cp]
    p0 = pc[:, :-1]
    p1 = pc[:, 1:]
    smin = np.minimum(p0, p1)  # (A, S, 2)
    smax = np.maximum(p0, p1)
    # segment-pair bounding boxes (C, S, S)
    box = tol if tight_p is None else np.maximum(tol, tight_p[cp])
    su_min, su_max = smin[u][:, :, None], smax[u][:, :, None]
    sv_min, sv_max = smin[v][:, None, :], smax[v][:, None, :]
    near = _boxes_within(su_min, su_max, sv_min, sv_max, box[:, None, None])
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
    dist, sa, sb = segment_distance(a0, da, b0, db)
    if tight_p is None:
        close = dist <= tt
    else:  # each tolerance with its own box test, as a separate analysis at it would run them
        s_u = (smin[uu, a_idx], smax[uu, a_idx])
        s_v = (smin[vv, b_idx], smax[vv, b_idx])
        t_t = tight_p[cp][c_idx]
        tight = _boxes_within(*s_u, *s_v, t_t) & (dist <= t_t)
        pair_tight[cp[np.unique(c_idx[tight])]] = True
        close = _boxes_within(*s_u, *s_v, tt) & (dist <= tt)
    if not close.any():
        return
    c_idx, a_idx, b_idx = c_idx[close], a_idx[close], b_idx[close]
    uu, vv, tt = uu[close], vv[close], tt[close]
    a0, da, b0, db, sa, sb = a0[close], da[close], b0[close], db[close], sa[close], sb[close]
    # corridor entry: first parameter on each segment within tol of the other segment
    n_close = a0.shape[0]
    e_ab = capsule_entry(np.concatenate([a0, b0]), np.concatenate([da, db]), np.concatenate([b0, a0]),
                         np.concatenate([db, da]), np.concatenate([sa, sb]), np.concatenate([tt, tt]))
    ea, eb = e_ab[:n_close], e_ab[n_close:]
    time_u = tc[uu, a_idx] + ea * (tc[uu, a_idx + 1] - tc[uu, a_idx])
    time_v = tc[vv, b_idx] + eb * (tc[vv, b_idx + 1] - tc[vv, b_idx])
    arc_u = cum[uu, a_idx] + ea * seg_len[uu, a_idx]
    arc_v = cum[vv, b_idx] + eb * seg_len[vv, b_idx]
    start_u = (a_idx == 0) & (ea == 0.0)
    start_v = (b_idx == 0) & (eb == 0.0)
    n_c = cp.shape[0]
    # per candidate: earliest entry (ties: the first in the arrays)
    fu = argmin_per_group(c_idx, time_u, n_c)
    fv = argmin_per_group(c_idx, time_v, n_c)
    hit = fu >= 0
    ci = np.flatnonzero(hit)
    fu, fv = fu[hit], fv[hit]
    tu, tv = time_u[fu], time_v[fv]
    su, sv = start_u[fu], start_v[fv]
    hu = path_heading(pc, cum, u[ci], arc_u[fu], heading_arc)
    hv = path_heading(pc, cum, v[ci], arc_v[fv], heading_arc)
    dh = np.abs((hu - hv + np.pi) % (2 * np.pi) - np.pi)
    following = (su | sv) & has_heading[u[ci]] & has_heading[v[ci]] & (dh <= follow_angle)
    lab = np.where(tu < tv, _GO, _YLD)
    lab = np.where(following | (np.abs(tu - tv) <= tie_time), _IGN, lab)
    pair_lab[cp[ci]] = lab
    pair_t[cp[ci], 0] = tu
    pair_t[cp[ci], 1] = tv


LABEL_VERSIONS = ("v1", "v2")  # label_interactions, tgn_ros.interactions.autolabel_v2.label_interactions_v2
