"""Interaction autolabeler v2 for actor -> actor edges (``label_interactions_v2``: its docstring
has the rules), and the switch between the label versions (``label_version_interactions``).

v2 reuses v1's conflict analysis (``tgn_ros.interactions.autolabel.analyse_pairs``: corridor entry times and
the following test) and the segment geometry of ``tgn_ros.interactions.autolabel_geometry``.
"""
from __future__ import annotations

import math
from typing import Optional, Tuple

import numpy as np

from ..types import Interaction
from .autolabel import LABEL_VERSIONS, analyse_pairs, label_interactions
from .autolabel_geometry import segment_distance

_IGN, _GO, _YLD = int(Interaction.IGNORING), int(Interaction.GOING), int(Interaction.YIELDING)

#: v2 window on the arrival-time gap |t_i - t_j| (s) of a conflict; pairs with a gap up to
#: ``GAP_AMBIGUOUS_FACTOR`` times it are unlabelled, longer gaps IGNORING.  Chosen from the
#: simulated scenarios (``tgn_ros.training.dataset_report`` --labels-compare): see ``label_interactions_v2``.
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

    Why a window of 2 s (``python -m tgn_ros.training.dataset_report compare-labels``, six training bags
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
    args = (dt, horizon, gap_window, ambiguous_factor, conflict_distance, follow_angle, tie_time, min_path_length,
            stop_speed, stop_time, stop_distance)
    _check_parameters(horizon, gap_window, ambiguous_factor, conflict_distance, stop_speed, stop_time, stop_distance)
    if diagnostics is not None or not _well_formed(pos, msk, sizes, edg):
        # the full analysis on every edge (it fills the diagnostics, and reports malformed inputs)
        return _label_v2(pos, msk, sizes, edg, headings, *args, diagnostics)
    # Each pair is labelled independently of the others, so the analysis runs only where its
    # outcome is open, with the labels the full analysis gives (test_autolabel_v2 compares them):
    # * rule 1 makes the pairs in one lane now IGNORING whatever the rest finds;
    # * pairs whose paths never come within reach of each other (``_within_reach``) get rule 5;
    # * of the rest, one edge per unordered pair is analysed and its reverse takes the converse
    #   (rules 2-5 decide per unordered pair).
    # Edges with an unusable endpoint (fewer than two valid positions) are -1 either way.
    out = np.full((edg.shape[1],), -1, np.int64)
    edg = edg.astype(np.int64)
    i_e, j_e = edg
    open_, steps = _within_reach(pos, msk, sizes, i_e, j_e, dt, stop_speed, stop_distance)
    n_valid = steps[2]  # valid positions per actor (``_packed_steps``' count)
    usable = (n_valid[i_e] >= 2) & (n_valid[j_e] >= 2)
    if headings is not None:
        now = _following_now(pos, msk, sizes, edg, headings, follow_angle)
        if now is None:  # headings of the wrong size: the full analysis reports them
            return _label_v2(pos, msk, sizes, edg, headings, *args, None)
        open_ &= ~now
    out[usable & ~open_] = _IGN
    sel = np.flatnonzero(open_)
    if not len(sel):
        return out
    a_n = pos.shape[0]
    lo, hi = np.minimum(i_e[sel], j_e[sel]), np.maximum(i_e[sel], j_e[sel])
    _, first, inv = np.unique(lo * a_n + hi, return_index=True, return_inverse=True)
    lab = _label_v2(pos, msk, sizes, edg[:, sel[first]], headings, *args, None, steps)[inv.reshape(-1)]
    flip = (i_e[sel] != i_e[sel[first]][inv.reshape(-1)]) & (lab > _IGN)  # the reverse of the analysed edge
    out[sel] = np.where(flip, np.where(lab == _GO, _YLD, _GO), lab)
    return out


def _check_parameters(horizon, gap_window, ambiguous_factor, conflict_distance, stop_speed, stop_time,
                      stop_distance) -> None:
    """ValueError for a rule parameter out of its range."""
    if not (math.isfinite(conflict_distance) and conflict_distance >= 0):
        raise ValueError(f"label_interactions_v2: conflict_distance must be finite and >= 0, got {conflict_distance!r}")
    for name, val in (("gap_window", gap_window), ("ambiguous_factor", ambiguous_factor), ("horizon", horizon),
                      ("stop_speed", stop_speed), ("stop_time", stop_time), ("stop_distance", stop_distance)):
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"label_interactions_v2: {name} must be finite and > 0, got {val!r}")


def _well_formed(pos, msk, sizes, edg) -> bool:
    """The shapes and indices ``label_interactions_v2`` needs (``analyse_pairs`` reports the others)."""
    siz = np.asarray(sizes)
    a_n = pos.shape[0] if pos.ndim == 3 else -1
    return bool(pos.ndim == 3 and pos.shape[2] == 2 and pos.shape[1] >= 2 and msk.shape == pos.shape[:2]
                and siz.shape == (a_n, 2) and np.all(np.isfinite(siz[:, 1])) and np.all(siz[:, 1] > 0)
                and edg.ndim == 2 and edg.shape[0] == 2 and edg.size and np.issubdtype(edg.dtype, np.integer)
                and edg.min() >= 0 and edg.max() < a_n)


def _within_reach(pos, msk, sizes, i_e, j_e, dt, stop_speed, stop_distance) -> Tuple[np.ndarray, tuple]:
    """(E,) bool, and the actors' ``_packed_steps`` it used: the bounding boxes of the two actors'
    valid positions come within the corridor tolerance (mean width) of each other, or within it
    plus ``stop_distance`` where one of the two
    has a step slower than ``stop_speed`` (a possible wait of rule 2).  Pairs outside reach have no
    corridor entry (rules 3, 4 and v1's following need one within the tolerance) and no stop-rule
    hit (the ray of ``stop_distance`` from a wait position must come within the tolerance of the
    other path), so the rules give them IGNORING."""
    valid = msk & np.all(np.isfinite(pos), axis=2)
    steps = _packed_steps(pos, valid, dt, stop_speed)
    packed, _, count, _, _, slow = steps
    live = (count >= 1)[:, None]  # the packed positions are valid ones there (the last repeated)
    b_min = np.where(live, packed.min(axis=1), np.inf)
    b_max = np.where(live, packed.max(axis=1), -np.inf)
    may_wait = slow.any(axis=1)
    siz = np.asarray(sizes, np.float64)
    # slack of 1 mm over the tolerances: the boxes test is a superset of the rules' own tests
    ray = np.where(may_wait[i_e] | may_wait[j_e], float(stop_distance), 0.0)
    reach = (0.5 * (siz[i_e, 1] + siz[j_e, 1]) + ray + 1e-3)[:, None]
    return np.all((b_min[i_e] - reach <= b_max[j_e]) & (b_min[j_e] - reach <= b_max[i_e]), axis=1), steps


def _following_now(pos, msk, sizes, edg, headings, follow_angle) -> Optional[np.ndarray]:
    """(E,) bool rule 1's same-lane-now test on inputs ``_well_formed`` accepted, or None where
    ``headings`` is not one per actor (the labeller then reports it)."""
    siz = np.asarray(sizes, np.float64)
    a_n = pos.shape[0]
    yaw = np.asarray(headings, np.float64)
    if yaw.size != a_n:
        return None
    i_e, j_e = edg.astype(np.int64)
    valid0 = msk[:, 0] & np.all(np.isfinite(pos[:, 0]), axis=1)
    tol = 0.5 * (siz[i_e, 1] + siz[j_e, 1])
    return _same_lane_now(pos[:, 0], valid0, yaw.reshape(a_n), i_e, j_e, tol, follow_angle)


def _label_v2(pos, msk, sizes, edg, headings, dt, horizon, gap_window, ambiguous_factor, conflict_distance,
              follow_angle, tie_time, min_path_length, stop_speed, stop_time, stop_distance, diagnostics, steps=None):
    """``label_interactions_v2`` on every edge of ``edg`` (its docstring); ``steps``: the actors'
    ``_packed_steps``, given by the caller that has them and has already taken the edges of rule
    1's pairs in one lane now out of ``edg``."""
    _check_parameters(horizon, gap_window, ambiguous_factor, conflict_distance, stop_speed, stop_time, stop_distance)
    # v1 analysis on the look-ahead window: corridor entry times (mean-width tolerance), following,
    # and rule 3's tight conflict (the paths within ``conflict_distance``) from the same distances
    lab_w, t_w, tight = analyse_pairs(pos, msk, sizes, edg, dt, None, follow_angle, tie_time, min_path_length, 1.0,
                                      conflict_distance)
    e_n = edg.shape[1]
    out = np.full((e_n,), -1, np.int64)
    if e_n == 0 or pos.shape[1] < 2:
        return out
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
    tol = 0.5 * (siz[i_e, 1] + siz[j_e, 1])

    valid = msk & np.all(np.isfinite(pos), axis=2)
    if headings is not None:
        yaw = np.asarray(headings, np.float64).reshape(a_n)
        if steps is None:  # (with ``steps`` the caller has taken the pairs in one lane out already)
            following |= _same_lane_now(pos[:, 0], valid[:, 0], yaw, i_e, j_e, tol, follow_angle)
    else:
        yaw = None
    length = _path_length(pos, valid)
    waits = _stop_rule(pos, valid, yaw, tol, i_e, j_e, dt, horizon, stop_speed, stop_time, stop_distance,
                       follow_angle, min_path_length, length, steps)  # (E, 2): i waits for j, j waits for i

    win, amb = float(gap_window), float(gap_window) * float(ambiguous_factor)
    lab = np.full((e_n,), _IGN, np.int64)
    # 4. near miss
    still = length < min_path_length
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
    full = valid.all(axis=1)
    if pos.shape[1] >= 2 and full.any():  # the per-row sums of the loop below, in one reduction
        out[full] = np.hypot(*np.diff(pos[full], axis=1).transpose(2, 0, 1)).sum(axis=1)
    for a in np.flatnonzero(~full):
        p = pos[a, valid[a]]
        if len(p) >= 2:
            out[a] = float(np.hypot(*np.diff(p, axis=0).T).sum())
    return out


def _same_lane_now(cur, cur_valid, yaw, i_e, j_e, tol, follow_angle):
    """(E,) True where i and j are now in the same lane, one ahead of the other (rule 1); the
    same for (i, j) and (j, i)."""
    d = cur[j_e] - cur[i_e]
    lo, hi = np.minimum(i_e, j_e), np.maximum(i_e, j_e)  # the same arithmetic for both directions
    dh = np.abs((yaw[lo] - yaw[hi] + np.pi) % (2 * np.pi) - np.pi)
    c_i, s_i, c_j, s_j = np.cos(yaw[i_e]), np.sin(yaw[i_e]), np.cos(yaw[j_e]), np.sin(yaw[j_e])
    # the lateral offset in the rear actor's frame: i is behind when j lies ahead along the pair's
    # mean direction (u_i + u_j); side by side (exactly across it) the larger of the two offsets
    ahead = d[:, 0] * (c_i + c_j) + d[:, 1] * (s_i + s_j)
    lat_i = np.abs(-d[:, 0] * s_i + d[:, 1] * c_i)
    lat_j = np.abs(-d[:, 0] * s_j + d[:, 1] * c_j)
    lat = np.where(ahead > 0, lat_i, np.where(ahead < 0, lat_j, np.maximum(lat_i, lat_j)))
    ok = cur_valid[i_e] & cur_valid[j_e] & np.all(np.isfinite(d), axis=1) & np.isfinite(dh)
    return ok & (dh <= follow_angle) & (lat <= tol) & (i_e != j_e)


def _stop_rule(pos, valid, yaw, tol, i_e, j_e, dt, horizon, stop_speed, stop_time, stop_distance,
               follow_angle, min_path_length, length=None, steps=None):
    """(E, 2) bool: [e, 0] i waits before j's path while j passes; [e, 1] j waits for i (rule 2).
    ``length`` (A,): ``_path_length(pos, valid)``, ``steps``: ``_packed_steps(pos, valid, dt,
    stop_speed)``, when the caller has them.

    Waits: ``_waits``.  The ray of
    ``stop_distance`` ahead of a waiter's wait position is tested against every segment between
    consecutive valid positions of the other actor, vectorised over the (edge, segment) pairs."""
    e_n = len(i_e)
    out = np.zeros((e_n, 2), bool)
    a_n, t_n = valid.shape
    if t_n < 2 or e_n == 0:
        return out
    packed, p_times, count, seg, sl, slow = _packed_steps(pos, valid, dt, stop_speed) if steps is None else steps
    seg_ok = np.arange(t_n - 1)[None, :] < (count - 1)[:, None]
    moving = seg_ok & (sl > 1e-6)
    has_wait, w_pos, w_head, w_start, w_end = _waits(packed, p_times, count, sl, slow, yaw, horizon, stop_time)
    if not has_wait.any():
        return out
    w_dir = np.where(has_wait[:, None], stop_distance * np.stack([np.cos(w_head), np.sin(w_head)], axis=1), 0.0)
    if length is None:
        length = _path_length(pos, valid)
    passes = (count >= 2) & moving.any(axis=1) & (length >= min_path_length)
    seg_h = np.arctan2(seg[..., 1], seg[..., 0])
    # boxes of the rays (waiters) and of the paths (within tol of each other or no hit)
    r_min = np.minimum(w_pos, w_pos + w_dir)
    r_max = np.maximum(w_pos, w_pos + w_dir)
    # (the packed positions of an actor that passes are valid ones, its last repeated)
    p_min = np.where(passes[:, None], packed.min(axis=1), 0.0)
    p_max = np.where(passes[:, None], packed.max(axis=1), 0.0)
    for col, waiter, other in ((0, i_e, j_e), (1, j_e, i_e)):
        reach = np.all((r_min[waiter] - tol[:, None] <= p_max[other]) & (p_min[other] - tol[:, None] <= r_max[waiter]),
                       axis=1)
        sel = np.flatnonzero(has_wait[waiter] & (other != waiter) & passes[other] & reach)
        if not len(sel):
            continue
        a, b = waiter[sel], other[sel]
        tb = p_times[b]
        dh = np.abs((seg_h[b] - w_head[a][:, None] + np.pi) % (2 * np.pi) - np.pi)
        # the distances are needed only for moving segments at a crossing heading whose time span
        # meets the wait and whose box comes within the tolerance of the ray's (1 um of slack
        # against rounding: a hit always passes these)
        t_sel = tol[sel][:, None] + 1e-6
        s0, s1 = packed[b, :-1], packed[b, 1:]
        cand = (moving[b] & (dh > follow_angle) & (tb[:, 1:] >= w_start[a][:, None] - 1e-9)
                & (tb[:, :-1] <= w_end[a][:, None] + 1e-9)
                & np.all((np.minimum(s0, s1) - t_sel[..., None] <= r_max[a][:, None])
                         & (r_min[a][:, None] - t_sel[..., None] <= np.maximum(s0, s1)), axis=2))
        e_k, k_k = np.nonzero(cand)
        if not len(e_k):
            continue
        dist, _, sb = segment_distance(w_pos[a[e_k]], w_dir[a[e_k]], s0[e_k, k_k], seg[b[e_k], k_k])
        t_hit = tb[e_k, k_k] + sb * (tb[e_k, k_k + 1] - tb[e_k, k_k])
        hit = (dist <= tol[sel][e_k]) & (t_hit >= w_start[a[e_k]]) & (t_hit <= w_end[a[e_k]])
        out[sel[np.unique(e_k[hit])], col] = True
    return out


def _packed_steps(pos, valid, dt, stop_speed):
    """Each actor's valid positions packed to the front, the rest repeating the last valid one:
    ``packed`` (A, T, 2), their times ``p_times`` (A, T) (s), ``count`` (A,) valid positions, the
    steps ``seg`` (A, T - 1, 2) between them, their lengths ``sl`` (A, T - 1) (0 past the last
    valid one) and ``slow`` (A, T - 1): steps slower than ``stop_speed``."""
    t_n = valid.shape[1]
    count = valid.sum(axis=1)
    order = np.argsort(~valid, axis=1, kind="stable")
    slot = np.minimum(np.arange(t_n)[None, :], np.maximum(count - 1, 0)[:, None])
    idx = np.take_along_axis(order, slot, axis=1)
    packed = np.take_along_axis(pos, idx[:, :, None], axis=1)
    p_times = idx * float(dt)
    seg = packed[:, 1:] - packed[:, :-1]
    seg_ok = np.arange(t_n - 1)[None, :] < (count - 1)[:, None]
    sl = np.where(seg_ok, np.hypot(seg[..., 0], seg[..., 1]), 0.0)
    slow = seg_ok & (sl / np.maximum(np.diff(p_times, axis=1), 1e-9) < stop_speed)
    return packed, p_times, count, seg, sl, slow


def _waits(packed, p_times, count, step, slow, yaw, horizon, stop_time):
    """Rule 2's wait of every actor: the longest run of slow steps (the first of equal ones)
    lasting at least ``stop_time`` and starting within ``horizon``, over the packed valid
    positions ``packed`` (A, T, 2) at times ``p_times`` (A, T) (``count`` (A,) valid ones; ``step``
    (A, T - 1) their step lengths, ``slow`` (A, T - 1) the steps slower than the stop speed).

    Returns ``has_wait`` (A,) bool, the wait position (A, 2), heading (A,) -- the chord of the last
    2 m driven before the wait, else the current yaw -- start and end times (A,) (s).  Actors
    without a heading at their wait (no 2 m driven before it, no finite yaw) have no wait."""
    a_n, t_n = p_times.shape
    rows = np.arange(a_n)
    best_k = np.full(a_n, -1, np.int64)
    best_s = np.zeros(a_n)
    best_e = np.zeros(a_n)
    # the runs of slow steps: a run starting at step j starts at position j and ends at the
    # position after its last step (column t_n - 1 closes the runs that reach the last step);
    # in row-major order each row's starts and ends alternate, so they pair up
    edge = np.diff(np.pad(slow, ((0, 0), (1, 1))).astype(np.int8), axis=1)  # (A, T)
    r_s, c_s = np.nonzero(edge == 1)
    _, c_e = np.nonzero(edge == -1)
    t_s, t_e = p_times[r_s, c_s], p_times[r_s, c_e]
    dur = t_e - t_s
    ok = (dur >= stop_time) & (t_s <= horizon)
    if ok.any():
        r_s, c_s, t_s, t_e, dur = r_s[ok], c_s[ok], t_s[ok], t_e[ok], dur[ok]
        order = np.lexsort((c_s, -dur, r_s))  # per actor the longest run, the first of equal ones
        first = np.ones(len(order), bool)
        first[1:] = r_s[order][1:] != r_s[order][:-1]
        pick = order[first]
        best_k[r_s[pick]], best_s[r_s[pick]], best_e[r_s[pick]] = c_s[pick], t_s[pick], t_e[pick]
    has = (best_k >= 0) & (count >= 2)
    k = np.maximum(best_k, 0)
    w_pos = packed[rows, k]
    # the point 2 m back along the path from the wait: distances summed step by step backwards
    back = np.zeros(a_n)
    q_idx = np.full(a_n, -1, np.int64)
    for i in range(1, t_n):
        live = has & (k - i >= 0) & (q_idx < 0)
        if not live.any():
            break
        back[live] += step[rows[live], (k - i)[live]]
        q_idx[live & (back >= 2.0)] = (k - i)[live & (back >= 2.0)]
    yaw_ok = np.zeros(a_n, bool) if yaw is None else np.isfinite(yaw)
    q = packed[rows, np.maximum(q_idx, 0)]
    chord = np.arctan2(w_pos[:, 1] - q[:, 1], w_pos[:, 0] - q[:, 0])
    driven = has & (q_idx >= 0)
    head = np.where(driven, chord, np.where(has & yaw_ok, np.zeros(a_n) if yaw is None else yaw, 0.0))
    has &= driven | yaw_ok
    return has, w_pos, head, best_s, best_e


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
