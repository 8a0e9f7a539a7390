"""Per-track observation history resampled onto the model's 2 Hz grid, and light states.

``HistoryBuffer`` takes tracked-object observations at any rate (jittery, with gaps) and turns
them into ``ActorHistories`` on the grid ``t - (H-1)*dt, ..., t`` (``HistorySpec``: H = 5 states,
dt = 0.5 s).  ``LightStateBuffer`` keeps the latest observed state of every map traffic light.

Input checks (``HistoryBuffer.add``): an observation is dropped -- never stored, counted in
``counters`` under the reason -- when

* ``frame_id`` differs from the buffer's fixed frame: ``wrong_frame``;
* ``stamp``, ``x``, ``y``, ``yaw``, ``length``, ``width`` or a given ``vx``/``vy`` is NaN or
  inf: ``non_finite``;  ``length`` or ``width`` <= 0: ``bad_size``;
* ``x`` or ``y`` lies outside ``bounds.extent`` (the map's extent plus a margin, when set) or
  beyond ``bounds.max_abs_coordinate`` in absolute value: ``implausible_position``;
  ``length`` or ``width`` above ``bounds.max_size``: ``implausible_size``; a given velocity
  faster than ``bounds.max_speed``: ``implausible_speed`` (``InputBounds``; the defaults only
  reject what no real scene holds, the node passes its parameters);
* its stamp equals the last accepted stamp of its track: ``duplicate``; is earlier:
  ``out_of_order``;
* its stamp lies more than ``max_future`` seconds after the reference time -- the newest stamp
  accepted so far (any track) or the latest ``snapshot`` stamp, whichever is later:
  ``future_stamp`` (``max_future=None`` disables the check; with no track stored the reference
  is forgotten, so the first observation after an input outage is always accepted);
* it would start a new track while ``max_tracks`` tracks exist (after expiring tracks older
  than ``max_track_age`` relative to the newest stamp): ``too_many_tracks``.

Velocity is "given" only when both ``vx`` and ``vy`` are set; otherwise it is estimated.

Memory per track is bounded: a ring of ``capacity`` observations, sized so that it spans
``window`` seconds even at high input rates: an observation arriving less than
``min_store_interval`` after the second-newest stored one replaces the newest instead of being
appended (so stored observations are at least ``min_store_interval`` apart, and the newest one
is always the latest input).  ``window = max((H-1)*dt + max_gap + max_track_age,
parked_min_history + max_gap) + 0.5`` s.

Resampling rule (``snapshot(t)``), for each grid time g of each track, using its stored
observations (stamps s_0 < ... < s_n):

1. g between two observations s_k <= g <= s_{k+1} with s_{k+1} - s_k <= max_gap: observed;
   position, input velocity (when both brackets give one) linearly interpolated.
2. else, the nearest observation s_k with |g - s_k| <= ``match_tolerance``: observed;
   position p_k + v_k (g - s_k).
3. else, g after the newest observation s_n with g - s_n <= ``max_extrapolation`` (default
   ``spec.max_gap``): observed, extrapolated p_n + v_n (g - s_n), velocity v_n.
4. else: not observed (mask False, position and velocity 0).

v_k is the input velocity of observation k when given, else estimated.  Estimated velocities
come from the piecewise-linear position interpolant P over [s_0, s_n] with h = dt/2:
central difference (P(g+h) - P(g-h)) / 2h when [g-h, g+h] is covered, else the second-order
one-sided difference (3P(g) - 4P(g-h) + P(g-2h)) / 2h (or its forward mirror) when covered,
else the chord slope over the covered part of [g-h, g+h]; a track with a single observation
gets velocity 0 (counted ``velocity_unknown`` per snapshot).  P bridges gaps linearly, so an
estimate next to a long gap averages over it.  The current heading ``yaw`` is the heading at
the current grid time: interpolated along the shorter arc (across +-pi) between the brackets
in case 1, the anchor observation's heading in cases 2 and 3.  ``sizes`` and
``object_classes`` come from the newest observation.

A track is an actor at ``t`` only if its current grid state (g = t) is observed
(else counted ``no_current_state``) and it is not parked.  Parked rule: a track is parked
(excluded; every snapshot counts its parked tracks under ``parked``) if its newest observation carries
``parked=True``, or if it is *stationary* and farther than ``spec.parked_lane_distance`` from
every vehicle lane centreline (``VehicleLaneIndex``; without a lane index only the flag
applies).  Stationary: every stored observation of the last ``spec.parked_min_history``
seconds (before the newest one) lies within ``spec.parked_speed * spec.parked_min_history`` of
the newest position -- i.e. its mean speed over that span is below ``parked_speed`` -- and the
observations cover that span (the track has been stationary for at least
``parked_min_history - match_tolerance`` seconds of observations).  Input velocities are not
used for this test (tracker velocities of standing objects are noisy).  ``parked=False`` in
the input does not override the rule.

Expiry: ``snapshot(t)`` removes tracks whose newest observation is older than
``t - spec.max_track_age`` (``expired``) or newer than ``t + max_future`` (``expired_future``,
e.g. after time jumped back in a replay).  Actors are returned sorted by track id.
Object classes are not filtered here (the graph builder keeps the vehicle classes).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Iterable, List, Optional, Tuple

import numpy as np

from .config import HistorySpec
from .lane_index import VehicleLaneIndex
from .types import ActorHistories, LightObservation, LightState, ObjectObservation, TrackEnd

# stored per observation, in this column order
_X, _Y, _YAW, _VX, _VY, _HASV = range(6)
_NF = 6


def _isfinite(v) -> bool:
    try:
        return math.isfinite(v)
    except TypeError:
        return False


@dataclass(frozen=True)
class InputBounds:
    """Plausibility bounds of one observation (``HistoryBuffer.add`` drops what lies outside).

    ``extent``: (xmin, ymin, xmax, ymax) in the fixed frame, None = no extent check;
    ``max_abs_coordinate``: m, bound on ``|x|`` and ``|y|`` (1e8 m is beyond any Earth frame);
    ``max_size``: m, bound on ``length`` and ``width``; ``max_speed``: m/s, bound on a given
    velocity's norm.
    """

    extent: Optional[Tuple[float, float, float, float]] = None
    max_abs_coordinate: float = 1e8
    max_size: float = 100.0
    max_speed: float = 150.0

    @classmethod
    def around(cls, bounds: Tuple[float, float, float, float], margin: float, **kwargs) -> "InputBounds":
        """Bounds of a map's ``(xmin, ymin, xmax, ymax)`` grown by ``margin`` metres on each side."""
        xmin, ymin, xmax, ymax = (float(v) for v in bounds)
        m = float(margin)
        return cls(extent=(xmin - m, ymin - m, xmax + m, ymax + m), **kwargs)

    def violation(self, x: float, y: float, length: float, width: float,
                  vx: Optional[float] = None, vy: Optional[float] = None) -> Optional[str]:
        """The drop reason for finite values outside the bounds, else None."""
        lim = self.max_abs_coordinate
        if not (abs(x) <= lim and abs(y) <= lim):
            return "implausible_position"
        if self.extent is not None:
            xmin, ymin, xmax, ymax = self.extent
            if not (xmin <= x <= xmax and ymin <= y <= ymax):
                return "implausible_position"
        if not (length <= self.max_size and width <= self.max_size):
            return "implausible_size"
        if vx is not None and vy is not None and not math.hypot(vx, vy) <= self.max_speed:
            return "implausible_speed"
        return None


class _Counted:
    """Drop / event counters by reason, readable for diagnostics (``self._counters`` dict)."""

    _counters: Dict[str, int]

    @property
    def counters(self) -> Dict[str, int]:
        """Copy of the drop / event counters (reason -> count)."""
        return dict(self._counters)

    def reset_counters(self) -> None:
        self._counters.clear()

    def _count_event(self, key: str, n: int = 1) -> None:
        if n:
            self._counters[key] = self._counters.get(key, 0) + int(n)


class HistoryBuffer(_Counted):
    """Per-track ring buffers of observations; ``snapshot`` resamples them (module docstring).

    Parameters: ``spec`` (grid, gaps, ages, parked rule), ``fixed_frame`` (only this frame is
    accepted), ``lane_index`` (for the parked rule), ``max_tracks`` (bound on live tracks),
    ``max_future`` (s, future-stamp check, None = off), ``match_tolerance`` (s),
    ``max_extrapolation`` (s, default ``spec.max_gap``), ``min_store_interval`` (s),
    ``bounds`` (``InputBounds``, default ``InputBounds()``; the attribute may be replaced).
    """

    def __init__(self, spec: HistorySpec, fixed_frame: str = "map",
                 lane_index: Optional[VehicleLaneIndex] = None, max_tracks: int = 4096,
                 max_future: Optional[float] = 10.0, match_tolerance: float = 0.05,
                 max_extrapolation: Optional[float] = None, min_store_interval: float = 0.05,
                 bounds: Optional[InputBounds] = None):
        if spec.history < 1 or not spec.dt > 0:
            raise ValueError(f"HistoryBuffer: spec.history must be >= 1 and spec.dt > 0, got {spec}")
        if max_tracks < 1:
            raise ValueError(f"HistoryBuffer: max_tracks must be >= 1, got {max_tracks}")
        if not min_store_interval > 0:
            raise ValueError(f"HistoryBuffer: min_store_interval must be > 0, got {min_store_interval}")
        self.spec = spec
        self.fixed_frame = str(fixed_frame)
        self.lane_index = lane_index
        self.max_tracks = int(max_tracks)
        self.max_future = None if max_future is None else float(max_future)
        self.match_tolerance = float(match_tolerance)
        self.max_extrapolation = float(spec.max_gap if max_extrapolation is None else max_extrapolation)
        self.min_store_interval = float(min_store_interval)
        self.bounds = InputBounds() if bounds is None else bounds
        self.window = max((spec.history - 1) * spec.dt + spec.max_gap + spec.max_track_age,
                          spec.parked_min_history + spec.max_gap) + 0.5
        self.capacity = int(math.ceil(self.window / self.min_store_interval)) + 4
        self._counters: Dict[str, int] = {}
        self._slot: Dict[str, int] = {}  # track id -> slot
        self._free: List[int] = []
        self._newest_seen = -math.inf
        self._query_time = -math.inf  # stamp of the latest snapshot (the consumer's clock)
        n0 = min(64, self.max_tracks)
        self._ts = np.full((n0, self.capacity), -np.inf)
        self._val = np.zeros((n0, self.capacity, _NF))
        self._head = np.zeros((n0,), np.int64)   # next write position
        self._count = np.zeros((n0,), np.int64)
        self._last = np.full((n0,), -np.inf)      # newest stamp per slot
        self._cls: List[str] = [""] * n0
        self._size = np.zeros((n0, 2))
        self._pflag = np.zeros((n0,), bool)
        self._used = 0  # slots ever handed out (high-water mark)


    def __len__(self) -> int:
        return len(self._slot)

    @property
    def track_ids(self) -> List[str]:
        return sorted(self._slot)

    def num_stored(self, track_id: str) -> int:
        """Observations held for a track (<= ``capacity``); 0 for an unknown track."""
        s = self._slot.get(str(track_id))
        return 0 if s is None else int(self._count[s])

    def _grow(self) -> None:
        old = self._ts.shape[0]
        new = min(self.max_tracks, max(old * 2, 1))
        add = new - old
        self._ts = np.concatenate([self._ts, np.full((add, self.capacity), -np.inf)])
        self._val = np.concatenate([self._val, np.zeros((add, self.capacity, _NF))])
        self._head = np.concatenate([self._head, np.zeros((add,), np.int64)])
        self._count = np.concatenate([self._count, np.zeros((add,), np.int64)])
        self._last = np.concatenate([self._last, np.full((add,), -np.inf)])
        self._cls.extend([""] * add)
        self._size = np.concatenate([self._size, np.zeros((add, 2))])
        self._pflag = np.concatenate([self._pflag, np.zeros((add,), bool)])

    def _new_slot(self) -> int:
        if self._free:
            s = self._free.pop()
        else:
            if self._used >= self._ts.shape[0]:
                self._grow()
            s = self._used
            self._used += 1
        self._ts[s] = -np.inf
        self._head[s] = 0
        self._count[s] = 0
        self._last[s] = -np.inf
        return s

    def _remove(self, track_id: str) -> None:
        s = self._slot.pop(track_id)
        self._ts[s] = -np.inf
        self._count[s] = 0
        self._last[s] = -np.inf
        self._free.append(s)

    def _expire_older_than(self, limit: float, key: str = "expired") -> None:
        if not self._slot:
            return
        old = [tid for tid, s in self._slot.items() if self._last[s] < limit]
        for tid in old:
            self._remove(tid)
        self._count_event(key, len(old))

    # ------------------------------------------------------------------ input
    def add(self, obs: ObjectObservation) -> bool:
        """Store one observation; False (and a counted reason) when it is dropped."""
        if obs.frame_id != self.fixed_frame:
            self._count_event("wrong_frame")
            return False
        has_v = obs.vx is not None and obs.vy is not None
        vals = (obs.stamp, obs.x, obs.y, obs.yaw, obs.length, obs.width) + ((obs.vx, obs.vy) if has_v else ())
        if not all(_isfinite(v) for v in vals):
            self._count_event("non_finite")
            return False
        if not (obs.length > 0 and obs.width > 0):
            self._count_event("bad_size")
            return False
        reason = self.bounds.violation(obs.x, obs.y, obs.length, obs.width,
                                       obs.vx if has_v else None, obs.vy if has_v else None)
        if reason is not None:
            self._count_event(reason)
            return False
        stamp = float(obs.stamp)
        ref = max(self._newest_seen, self._query_time) if self._slot else self._query_time
        if self.max_future is not None and ref > -math.inf and stamp > ref + self.max_future:
            self._count_event("future_stamp")
            return False
        tid = str(obs.track_id)
        s = self._slot.get(tid)
        if s is None:
            if len(self._slot) >= self.max_tracks:
                self._expire_older_than(self._newest_seen - self.spec.max_track_age)
            if len(self._slot) >= self.max_tracks:
                self._count_event("too_many_tracks")
                return False
            s = self._new_slot()
            self._slot[tid] = s
        else:
            last = self._last[s]
            if stamp == last:
                self._count_event("duplicate")
                return False
            if stamp < last:
                self._count_event("out_of_order")
                return False
        cap = self.capacity
        n = self._count[s]
        head = self._head[s]
        if n >= 2 and stamp - self._ts[s, (head - 2) % cap] < self.min_store_interval:
            pos = (head - 1) % cap  # replace the newest (decimation at high input rates)
        else:
            pos = head
            self._head[s] = (head + 1) % cap
            self._count[s] = min(n + 1, cap)
        self._ts[s, pos] = stamp
        row = self._val[s, pos]
        row[_X] = obs.x
        row[_Y] = obs.y
        row[_YAW] = obs.yaw
        if has_v:
            row[_VX] = obs.vx
            row[_VY] = obs.vy
            row[_HASV] = 1.0
        else:
            row[_VX] = row[_VY] = row[_HASV] = 0.0
        self._last[s] = stamp
        self._cls[s] = str(obs.object_class)
        self._size[s, 0] = obs.length
        self._size[s, 1] = obs.width
        self._pflag[s] = bool(obs.parked)
        if stamp > self._newest_seen:
            self._newest_seen = stamp
        return True

    def end_track(self, end: TrackEnd) -> None:
        """Remove one track (``end.track_id``), all tracks (``track_id`` None) or all tracks of one
        class (``track_id`` None, ``object_class`` set)."""
        if end.track_id is None:
            gone = [tid for tid, s in self._slot.items()
                    if end.object_class is None or self._cls[s] == end.object_class]
            for tid in gone:
                self._remove(tid)
            self._count_event("deleted", len(gone))
        elif str(end.track_id) in self._slot:
            self._remove(str(end.track_id))
            self._count_event("deleted")
        else:
            self._count_event("delete_unknown")

    # ------------------------------------------------------------------ output
    def snapshot(self, stamp: float) -> ActorHistories:
        """Actors at ``stamp`` with their (H,) grid history (module docstring for the rules).

        Returns ``ActorHistories``: positions / velocities (A, H, 2), mask (A, H), yaw (A,),
        sizes (A, 2), map frame.
        """
        if not _isfinite(stamp):
            raise ValueError(f"HistoryBuffer.snapshot: stamp must be finite, got {stamp!r}")
        t = float(stamp)
        self._query_time = t
        spec = self.spec
        hist = spec.history
        self._expire_older_than(t - spec.max_track_age)
        if self.max_future is not None:
            fut = [tid for tid, s in self._slot.items() if self._last[s] > t + self.max_future]
            for tid in fut:
                self._remove(tid)
            self._count_event("expired_future", len(fut))
        if not self._slot:
            return ActorHistories.empty(t, hist)
        tids = sorted(self._slot)
        slots = np.fromiter((self._slot[k] for k in tids), np.int64, len(tids))
        a_n = slots.shape[0]
        cap = self.capacity
        cnt = self._count[slots]
        # entries older than t - window are never needed (one more is kept as a bracket)
        recent = (self._ts[slots] >= t - self.window).sum(axis=1)
        m = int(min(max(int(recent.max()) + 1, 1), int(cnt.max())))
        # chronological, right-aligned view of the last m entries; unused entries are -inf
        col = (self._head[slots][:, None] + np.arange(cap - m, cap)[None, :]) % cap  # (A, m)
        ts = self._ts[slots[:, None], col]           # (A, m)
        val = self._val[slots[:, None], col]         # (A, m, F)
        first = np.maximum(m - cnt, 0)                # index of the oldest entry in the view
        rows = np.arange(a_n)
        s_old = ts[rows, first]
        s_new = ts[:, -1]
        pos = val[..., [_X, _Y]]                      # (A, m, 2)
        grid = t - spec.dt * np.arange(hist - 1, -1, -1)  # (H,)
        g = np.broadcast_to(grid, (a_n, hist))

        # ---- grid positions: brackets
        tl = _Timeline(ts, first, t)
        lo, hi, lo_ok, hi_ok, w = tl.brackets(g)
        t_lo = ts[rows[:, None], lo]
        t_hi = ts[rows[:, None], hi]
        interp = lo_ok & hi_ok & ((t_hi - t_lo) <= spec.max_gap)
        d_lo = np.where(lo_ok, g - t_lo, np.inf)
        d_hi = np.where(hi_ok, t_hi - g, np.inf)
        near = np.where(d_lo <= d_hi, lo, hi)
        near_ok = ~interp & (np.minimum(d_lo, d_hi) <= self.match_tolerance)
        extra = ~interp & ~near_ok & lo_ok & ~hi_ok & ((g - s_new[:, None]) <= self.max_extrapolation)
        anchor = np.where(near_ok, near, m - 1)       # observation index for cases 2 and 3
        use_anchor = near_ok | extra
        observed = interp | use_anchor

        # ---- velocities: interpolated input, else estimated at g (case 1) / the anchor (2, 3)
        hasv = val[..., _HASV] > 0.5
        vin = val[..., [_VX, _VY]]
        tau = np.where(use_anchor, ts[rows[:, None], anchor], g)
        v_est, v_unknown = self._estimate_velocity(tl, pos, s_old, s_new, tau)
        both_v = hasv[rows[:, None], lo] & hasv[rows[:, None], hi] & lo_ok & hi_ok
        wv = w[..., None]
        v_interp_in = (1 - wv) * vin[rows[:, None], lo] + wv * vin[rows[:, None], hi]
        anc_hasv = hasv[rows[:, None], anchor]
        vel = np.where(use_anchor[..., None],
                       np.where(anc_hasv[..., None], vin[rows[:, None], anchor], v_est),
                       np.where(both_v[..., None], v_interp_in, v_est))
        p_interp = (1 - wv) * pos[rows[:, None], lo] + wv * pos[rows[:, None], hi]
        p_anchor = pos[rows[:, None], anchor] + vel * (g - tau)[..., None]
        positions = np.where(use_anchor[..., None], p_anchor, p_interp)
        positions = np.where(observed[..., None], positions, 0.0)
        vel = np.where(observed[..., None], vel, 0.0)
        vel_unknown = observed & v_unknown & ~np.where(use_anchor, anc_hasv, both_v)

        # ---- current heading
        yaw_all = val[..., _YAW]
        c_lo, c_hi, c_w, c_anchor = lo[:, -1], hi[:, -1], w[:, -1], anchor[:, -1]
        y0 = yaw_all[rows, c_lo]
        dy = _wrap(yaw_all[rows, c_hi] - y0)
        yaw = _wrap(np.where(use_anchor[:, -1], yaw_all[rows, c_anchor], y0 + c_w * dy))

        current = observed[:, -1]
        self._count_event("no_current_state", int((~current).sum()))
        parked = self._parked(slots, ts, pos, first, s_new, positions[:, -1], current)
        self._count_event("parked", int(parked.sum()))
        keep = current & ~parked
        self._count_event("velocity_unknown", int((vel_unknown[:, -1] & keep).sum()))
        idx = np.flatnonzero(keep)
        return ActorHistories(
            stamp=t,
            track_ids=[tids[i] for i in idx],
            object_classes=[self._cls[slots[i]] for i in idx],
            positions=positions[idx].astype(np.float64),
            velocities=vel[idx].astype(np.float64),
            mask=observed[idx].copy(),
            yaw=yaw[idx].astype(np.float64),
            sizes=self._size[slots[idx]].copy(),
        )

    def _estimate_velocity(self, tl, pos, s_old, s_new, tau):
        """Velocity (A, Q, 2) at times tau (A, Q) from the position interpolant; see module doc."""
        h = 0.5 * self.spec.dt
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

    def _parked(self, slots, ts, pos, first, s_new, cur_pos, current) -> np.ndarray:
        spec = self.spec
        parked = self._pflag[slots] & current
        if self.lane_index is None or spec.parked_min_history <= 0:
            return parked
        m = ts.shape[1]
        valid = np.arange(m)[None, :] >= first[:, None]
        in_win = valid & (ts >= (s_new - spec.parked_min_history)[:, None])
        newest = pos[:, -1]
        dist = np.hypot(*(pos - newest[:, None, :]).transpose(2, 0, 1))
        radius = spec.parked_speed * spec.parked_min_history
        bad = valid & (dist > radius)
        # the track must not have moved within the window and the observations must cover it
        moved = (bad & in_win).any(axis=1)
        # earliest observation of the span: the latest one at or before the window start
        before = valid & (ts <= (s_new - spec.parked_min_history + self.match_tolerance)[:, None])
        covered = before.any(axis=1)
        k_start = np.where(covered, m - 1 - np.argmax(before[:, ::-1], axis=1), 0)
        start_bad = bad[np.arange(len(slots)), k_start]
        stationary = current & covered & ~moved & ~start_bad & ~parked
        if stationary.any():
            cand = np.flatnonzero(stationary)
            d = self.lane_index.distance(cur_pos[cand])
            off = d > spec.parked_lane_distance
            parked[cand[off]] = True
        return parked


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class _Timeline:
    """Right-aligned sorted stamps ts (A, m) (-inf = unused) prepared for batched look-ups.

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


class LightStateBuffer(_Counted):
    """Latest observed state per map traffic light.

    ``add`` drops (returns False, counts): an id not in ``light_ids`` (``unknown_light_id``), a
    non-finite stamp (``non_finite``), a state that is not a ``LightState`` (``bad_state``), a
    stamp equal to the light's last one (``duplicate``) or earlier (``out_of_order``).
    ``states(t)`` gives every map light: its latest state if ``t - stamp <= max_age`` (an
    observation stamped after ``t`` counts as current), else UNKNOWN -- counted ``stale`` when
    the light had an (old) observation, ``never_seen`` when it had none.
    """

    def __init__(self, light_ids: Iterable[int], max_age: float):
        self.light_ids = sorted({int(i) for i in light_ids})
        self._ids = frozenset(self.light_ids)
        self.max_age = float(max_age)
        self._latest: Dict[int, tuple] = {}
        self._counters: Dict[str, int] = {}


    def add(self, obs: LightObservation) -> bool:
        lid = obs.light_id
        try:
            known = int(lid) == lid and int(lid) in self._ids
        except (TypeError, ValueError, OverflowError):
            known = False
        if not known:
            self._count_event("unknown_light_id")
            return False
        lid = int(lid)
        if not _isfinite(obs.stamp):
            self._count_event("non_finite")
            return False
        try:
            state = LightState(obs.state)
        except ValueError:
            self._count_event("bad_state")
            return False
        prev = self._latest.get(lid)
        if prev is not None:
            if obs.stamp == prev[0]:
                self._count_event("duplicate")
                return False
            if obs.stamp < prev[0]:
                self._count_event("out_of_order")
                return False
        self._latest[lid] = (float(obs.stamp), state)
        return True

    def states(self, stamp: float) -> Dict[int, LightState]:
        """Light id -> state at ``stamp`` for every map light (UNKNOWN when stale or unseen)."""
        if not _isfinite(stamp):
            raise ValueError(f"LightStateBuffer.states: stamp must be finite, got {stamp!r}")
        out: Dict[int, LightState] = {}
        for lid in self.light_ids:
            prev = self._latest.get(lid)
            if prev is None:
                out[lid] = LightState.UNKNOWN
                self._count_event("never_seen")
            elif stamp - prev[0] <= self.max_age:
                out[lid] = prev[1]
            else:
                out[lid] = LightState.UNKNOWN
                self._count_event("stale")
        return out
