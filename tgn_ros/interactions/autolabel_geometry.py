"""Segment and path geometry of the interaction autolabeler (``tgn_ros.interactions.autolabel``,
``tgn_ros.interactions.autolabel_v2``): vectorised over N rows.

Segments are ``s0 + t d`` with t in [0, 1] (s0, d: (N, 2)); compressed paths are ``pc`` (A, T, 2)
polylines with cumulative arc lengths ``cum`` (A, T).
"""
from __future__ import annotations

import numpy as np


def cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def point_segment(p, s0, d):
    """Distance (N,) and clamped parameter (N,) of points p to segments s0 + t d."""
    dd = np.einsum("ij,ij->i", d, d)
    rel = p - s0
    t = np.where(dd > 0, np.einsum("ij,ij->i", rel, d) / np.where(dd > 0, dd, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    diff = rel - t[:, None] * d
    return np.hypot(diff[:, 0], diff[:, 1]), t


def segment_distance(a0, da, b0, db):
    """Exact 2-D segment-segment distance (N,) and parameters (sa, sb) of a closest pair."""
    n = a0.shape[0]
    # the four end-point distances in one call: a0 -> b, a1 -> b (sa 0 / 1, sb t1 / t2), b0 -> a,
    # b1 -> a (sa t3 / t4, sb 0 / 1)
    d_all, t_all = point_segment(np.concatenate([a0, a0 + da, b0, b0 + db]), np.concatenate([b0, b0, a0, a0]),
                                 np.concatenate([db, db, da, da]))
    d = d_all.reshape(4, n)
    t1, t2, t3, t4 = t_all.reshape(4, n)
    k = np.argmin(d, axis=0)
    r = np.arange(n)
    sa = np.stack([np.zeros(n), np.ones(n), t3, t4])[k, r]
    sb = np.stack([t1, t2, np.zeros(n), np.ones(n)])[k, r]
    dist = d[k, r]
    # proper intersection
    den = cross(da, db)
    w = b0 - a0
    safe = np.where(np.abs(den) > 1e-12, den, 1.0)
    ia = cross(w, db) / safe
    ib = cross(w, da) / safe
    inter = (np.abs(den) > 1e-12) & (ia >= 0) & (ia <= 1) & (ib >= 0) & (ib <= 1)
    dist = np.where(inter, 0.0, dist)
    sa = np.where(inter, ia, sa)
    sb = np.where(inter, ib, sb)
    return dist, sa, sb


def capsule_entry(a0, da, b0, db, s_star, tol):
    """First s in [0, 1] with dist(a0 + s da, segment b0 + t db) <= tol (N,).

    Exact: the tol-capsule around segment b is the union of two disks and a band; the entry
    into each along the line is solved in closed form and the earliest one in [0, 1] is
    taken.  ``s_star`` (a parameter known to be within tol) is the fallback against rounding.
    """
    n = s_star.shape[0]
    aa = np.einsum("ij,ij->i", da, da)
    t2 = tol * tol
    # the two end disks (centres b0 and b0 + db) at once: rows [0, n) and [n, 2n)
    w = np.concatenate([a0 - b0, a0 - (b0 + db)])
    da2, aa2, t22 = np.concatenate([da, da]), np.concatenate([aa, aa]), np.concatenate([t2, t2]) if np.ndim(t2) else t2
    bq = np.einsum("ij,ij->i", da2, w)
    cq = np.einsum("ij,ij->i", w, w) - t22
    disc = bq * bq - aa2 * cq
    moving = aa2 > 0
    root = np.sqrt(np.maximum(disc, 0.0))
    safe = np.where(moving, aa2, 1.0)
    s_in = np.where(moving, (-bq - root) / safe, np.where(cq <= 0, -np.inf, np.inf))
    s_out = np.where(moving, (-bq + root) / safe, np.where(cq <= 0, np.inf, -np.inf))
    hit = ((disc >= 0) & (s_out >= 0) & (s_in <= 1)).reshape(2, n)
    s_in = np.maximum(s_in, 0.0).reshape(2, n)
    best = np.full(s_star.shape, np.inf)
    for k in range(2):  # the order of the minimum taken one disk after the other
        best = np.where(hit[k], np.minimum(best, s_in[k]), best)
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


def argmin_per_group(group, value, n_groups):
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


def path_heading(pc, cum, actor, arc, half):
    """Heading (N,) of the chord over [arc - half, arc + half] (clamped) along each path."""
    length = cum[actor, -1]
    n = actor.shape[0]
    ends = point_at(pc, cum, np.concatenate([actor, actor]),
                    np.concatenate([np.clip(arc - half, 0.0, length), np.clip(arc + half, 0.0, length)]))
    d = ends[n:] - ends[:n]
    return np.arctan2(d[:, 1], d[:, 0])


def point_at(pc, cum, actor, s):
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
