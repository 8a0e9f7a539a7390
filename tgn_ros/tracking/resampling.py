"""Resampling stored observations onto the model's grid: pure array functions.

For each grid time g of each track (``t - (H-1)*dt, ..., t``), using its stored observations
(stamps s_0 < ... < s_n):

1. g between two observations s_k <= g <= s_{k+1} with s_{k+1} - s_k <= max_gap: observed;
   position, input velocity (when both brackets give one) linearly interpolated.
2. else, the nearest observation s_k with |g - s_k| <= ``match_tolerance``: observed;
   position p_k + v_k (g - s_k).
3. else, g after the newest observation s_n with g - s_n <= ``max_extrapolation``: observed,
   extrapolated p_n + v_n (g - s_n), velocity v_n.
4. else: not observed (mask False, position and velocity 0).

v_k is the input velocity of observation k when given, else estimated.  Estimated velocities
come from the piecewise-linear position interpolant P over [s_0, s_n] with h = dt/2:
central difference (P(g+h) - P(g-h)) / 2h when [g-h, g+h] is covered, else the second-order
one-sided difference (3P(g) - 4P(g-h) + P(g-2h)) / 2h (or its forward mirror) when covered,
else the chord slope over the covered part of [g-h, g+h]; a track with a single observation
gets velocity 0 (``velocity_unknown``).  P bridges gaps linearly, so an estimate next to a long
gap averages over it.  The current heading is the heading at the current grid time:
interpolated along the shorter arc (across +-pi) between the brackets in case 1, the anchor
observation's heading in cases 2 and 3.

Shapes: A tracks, m stored entries per track (right-aligned, entries before ``first`` unused,
stamp -inf), H grid times, Q query times.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import numpy as np

from ..geometry import wrap_angle


class Timeline:
    """Right-aligned sorted stamps ts (A, m) (-inf = unused) prepared for batched look-ups.

    ``first`` (A,): index of each row's oldest entry; ``t_ref``: s, a time near the stamps.
    All rows are laid out on one sorted axis (row r shifted by r * span), so the brackets of
    any (A, Q) query times come from a single ``np.searchsorted``.
    """

    def __init__(self, ts: np.ndarray, first: np.ndarray, t_ref: float):
        self.ts = ts
        self.first = first
        a_n, m = ts.shape
        self.m = m
        rel = ts - t_ref
        fin = np.isfinite(rel)
        self.t_ref = t_ref
        self.bound = (float(np.abs(rel[fin]).max()) if fin.any() else 0.0) + 2.0
        self.span = 2.0 * self.bound + 4.0
        self.offset = np.arange(a_n, dtype=np.float64)[:, None] * self.span
        flat = np.where(fin, rel, -self.bound - 1.0) + self.offset
        self.flat = flat.ravel()
        self.row_start = (np.arange(a_n) * m)[:, None]
        self.rows = np.arange(a_n)[:, None]

    def brackets(self, q: np.ndarray):
        """q (A, Q) -> lo, hi (A, Q) indices (clipped), lo_ok, hi_ok (A, Q), weight w in [0, 1]."""
        ts, m = self.ts, self.m
        qr = np.clip(q - self.t_ref, -self.bound, self.bound) + self.offset
        u = np.searchsorted(self.flat, qr.ravel(), side="right").reshape(q.shape) - self.row_start
        lo_ok = (u - 1) >= self.first[:, None]
        hi_ok = u < m
        lo = np.clip(u - 1, 0, m - 1)
        hi = np.clip(u, 0, m - 1)
        t0 = ts[self.rows, lo]
        t1 = ts[self.rows, hi]
        both = lo_ok & hi_ok
        w = np.where(both, (q - np.where(both, t0, 0.0)) / np.where(both, t1 - t0, 1.0), 0.0)
        return lo, hi, lo_ok, hi_ok, w

    def interp_clamped(self, vals: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Piecewise-linear interpolation of vals (A, m, F) at q (A, Q), clamped to the data."""
        lo, hi, lo_ok, hi_ok, w = self.brackets(q)
        rows = self.rows
        firstv = vals[rows[:, 0], self.first][:, None, :]
        lastv = vals[:, -1][:, None, :]
        wv = w[..., None]
        v = (1 - wv) * vals[rows, lo] + wv * vals[rows, hi]
        v = np.where((~lo_ok)[..., None], firstv, v)
        v = np.where((lo_ok & ~hi_ok)[..., None], lastv, v)
        return v


def estimate_velocity(tl: Timeline, pos: np.ndarray, s_old: np.ndarray, s_new: np.ndarray,
                      tau: np.ndarray, dt: float) -> Tuple[np.ndarray, np.ndarray]:
    """Velocities (A, Q, 2) at times tau (A, Q) from the position interpolant of pos (A, m, 2)
    (module docstring), and (A, Q) True where no estimate exists; s_old, s_new (A,): oldest and
    newest stamp of each track, dt: grid step (s)."""
    h = 0.5 * dt
    eps = 1e-9
    so = s_old[:, None]
    sn = s_new[:, None]
    offs = np.array([-2 * h, -h, 0.0, h, 2 * h])
    q = tau[..., None] + offs                       # (A, Q, 5)
    a_n, n_q = tau.shape
    p = tl.interp_clamped(pos, q.reshape(a_n, -1)).reshape(a_n, n_q, 5, 2)
    central = (tau - h >= so - eps) & (tau + h <= sn + eps)
    backward = (tau - 2 * h >= so - eps) & (tau <= sn + eps)
    forward = (tau + 2 * h <= sn + eps) & (tau >= so - eps)
    v_c = (p[:, :, 3] - p[:, :, 1]) / (2 * h)
    v_b = (3 * p[:, :, 2] - 4 * p[:, :, 1] + p[:, :, 0]) / (2 * h)
    v_f = (-3 * p[:, :, 2] + 4 * p[:, :, 3] - p[:, :, 4]) / (2 * h)
    # chord over the covered part of [tau - h, tau + h]
    a = np.clip(tau - h, so, sn)
    b = np.clip(tau + h, so, sn)
    pc = tl.interp_clamped(pos, np.concatenate([a, b], axis=1))
    span = b - a
    ok_chord = span > 1e-3
    v_ch = (pc[:, n_q:] - pc[:, :n_q]) / np.where(ok_chord, span, 1.0)[..., None]
    v = np.where(central[..., None], v_c,
                 np.where(backward[..., None], v_b,
                          np.where(forward[..., None], v_f,
                                   np.where(ok_chord[..., None], v_ch, 0.0))))
    unknown = ~(central | backward | forward | ok_chord)
    return v, unknown


@dataclass(frozen=True)
class GridStates:
    """Every track's states on the grid (A tracks, H grid times, the current one last).

    * ``positions``, ``velocities``: (A, H, 2), 0 where not observed
    * ``observed``: (A, H) bool
    * ``velocity_unknown``: (A, H) bool, observed but neither given nor estimable
    * ``yaw``: (A,) current heading in [-pi, pi)
    """

    positions: np.ndarray
    velocities: np.ndarray
    observed: np.ndarray
    velocity_unknown: np.ndarray
    yaw: np.ndarray


def resample(stamps: np.ndarray, first: np.ndarray, positions: np.ndarray, yaw: np.ndarray,
             velocities: np.ndarray, has_velocity: np.ndarray, stamp: float, history: int,
             dt: float, max_gap: float, match_tolerance: float, max_extrapolation: float
             ) -> GridStates:
    """States on the grid ``stamp - (history-1)*dt, ..., stamp`` (module docstring for the rules).

    Stored observations: ``stamps`` (A, m) right-aligned (entries before ``first`` (A,) unused),
    ``positions`` (A, m, 2), ``yaw`` (A, m), input ``velocities`` (A, m, 2) where
    ``has_velocity`` (A, m); ``max_gap``, ``match_tolerance``, ``max_extrapolation`` in s.
    """
    ts, pos = stamps, positions
    t = float(stamp)
    a_n, m = ts.shape
    rows = np.arange(a_n)
    s_old = ts[rows, first]
    s_new = ts[:, -1]
    grid = t - dt * np.arange(history - 1, -1, -1)  # (H,)
    g = np.broadcast_to(grid, (a_n, history))

    # ---- grid positions: brackets
    tl = Timeline(ts, first, t)
    lo, hi, lo_ok, hi_ok, w = tl.brackets(g)
    t_lo = ts[rows[:, None], lo]
    t_hi = ts[rows[:, None], hi]
    interp = lo_ok & hi_ok & ((t_hi - t_lo) <= max_gap)
    d_lo = np.where(lo_ok, g - t_lo, np.inf)
    d_hi = np.where(hi_ok, t_hi - g, np.inf)
    near = np.where(d_lo <= d_hi, lo, hi)
    near_ok = ~interp & (np.minimum(d_lo, d_hi) <= match_tolerance)
    extra = ~interp & ~near_ok & lo_ok & ~hi_ok & ((g - s_new[:, None]) <= max_extrapolation)
    anchor = np.where(near_ok, near, m - 1)       # observation index for cases 2 and 3
    use_anchor = near_ok | extra
    observed = interp | use_anchor

    # ---- velocities: interpolated input, else estimated at g (case 1) / the anchor (2, 3)
    hasv = has_velocity
    vin = velocities
    tau = np.where(use_anchor, ts[rows[:, None], anchor], g)
    v_est, v_unknown = estimate_velocity(tl, pos, s_old, s_new, tau, dt)
    both_v = hasv[rows[:, None], lo] & hasv[rows[:, None], hi] & lo_ok & hi_ok
    wv = w[..., None]
    v_interp_in = (1 - wv) * vin[rows[:, None], lo] + wv * vin[rows[:, None], hi]
    anc_hasv = hasv[rows[:, None], anchor]
    vel = np.where(use_anchor[..., None],
                   np.where(anc_hasv[..., None], vin[rows[:, None], anchor], v_est),
                   np.where(both_v[..., None], v_interp_in, v_est))
    p_interp = (1 - wv) * pos[rows[:, None], lo] + wv * pos[rows[:, None], hi]
    p_anchor = pos[rows[:, None], anchor] + vel * (g - tau)[..., None]
    out_pos = np.where(use_anchor[..., None], p_anchor, p_interp)
    out_pos = np.where(observed[..., None], out_pos, 0.0)
    vel = np.where(observed[..., None], vel, 0.0)
    vel_unknown = observed & v_unknown & ~np.where(use_anchor, anc_hasv, both_v)

    # ---- current heading
    c_lo, c_hi, c_w, c_anchor = lo[:, -1], hi[:, -1], w[:, -1], anchor[:, -1]
    y0 = yaw[rows, c_lo]
    dy = wrap_angle(yaw[rows, c_hi] - y0)
    cur_yaw = wrap_angle(np.where(use_anchor[:, -1], yaw[rows, c_anchor], y0 + c_w * dy))
    return GridStates(positions=out_pos, velocities=vel, observed=observed,
                      velocity_unknown=vel_unknown, yaw=cur_yaw)
