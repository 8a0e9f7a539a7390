"""Per-track ring buffers of tracked-object observations: input checks, bounded memory, expiry.

``TrackStore.add`` takes observations at any rate (jittery, with gaps).  An observation is
dropped -- never stored, counted in ``counters`` under the reason -- when

* ``frame_id`` differs from the store's fixed frame: ``wrong_frame``;
* ``stamp``, ``x``, ``y``, ``yaw``, ``length``, ``width`` or a given ``vx``/``vy`` is NaN or
  inf: ``non_finite``;  ``length`` or ``width`` <= 0: ``bad_size``;
* ``x`` or ``y`` lies outside ``bounds.extent`` (the map's extent plus a margin, when set) or
  beyond ``bounds.max_abs_coordinate`` in absolute value: ``implausible_position``;
  ``length`` or ``width`` above ``bounds.max_size``: ``implausible_size``; a given velocity
  faster than ``bounds.max_speed``: ``implausible_speed`` (``InputBounds``; the defaults only
  reject what no real scene holds, the node passes its parameters);
* its stamp equals the last accepted stamp of its track: ``duplicate``; is earlier:
  ``out_of_order``;
* its stamp lies more than ``max_future`` seconds after the reference time: ``future_stamp``
  (``max_future=None`` disables the check).  The reference time is the caller's clock when
  ``add`` is given one (``now``: the node clock at receipt), else the newest stamp of the live
  tracks or the latest ``expire`` stamp, whichever is later.  The newest stamp follows the live
  tracks: when tracks are removed it is that of the remaining ones, so a track with a future
  stamp, once expired, leaves no trace; with no track stored only the ``expire`` stamp is left,
  so the first observation after an input outage is accepted;
* it would start a new track while ``max_tracks`` tracks exist (after expiring the tracks older
  than ``max_track_age`` at the caller's clock, or without one at the newest live stamp, never
  later than the latest ``expire`` stamp plus ``max_future``): ``too_many_tracks``.

Velocity is "given" only when both ``vx`` and ``vy`` are set; otherwise it is estimated later
(``tgn_ros.tracking.resampling``).

Memory per track is bounded: a ring of ``capacity`` observations, sized so that it spans
``window`` seconds even at high input rates: an observation arriving less than
``min_store_interval`` after the second-newest stored one replaces the newest instead of being
appended (so stored observations are at least ``min_store_interval`` apart, and the newest one
is always the latest input).  ``window = max((H-1)*dt + max_gap + max_track_age,
parked_min_history + max_gap) + 0.5`` s.

Expiry is an explicit call: ``expire(t)`` (the consumer's clock, once per cycle before the
snapshot) removes tracks whose newest observation is older than ``t - spec.max_track_age``
(``expired``) or newer than ``t + max_future`` (``expired_future``, e.g. after time jumped back
in a replay).  ``end_track`` removes tracks on a ``TrackEnd``.  ``recent(t)`` reads the stored
observations a snapshot at ``t`` can use, without changing anything.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional

import numpy as np

from ..config import HistorySpec
from ..types import ObjectObservation, TrackEnd
from .input_checks import Counted, InputBounds, is_finite

# stored per observation, in this column order
_X, _Y, _YAW, _VX, _VY, _HASV = range(6)
_NF = 6


@dataclass(frozen=True)
class TrackWindow:
    """The stored observations of A tracks that a read at one stamp can use.

    Chronological and right-aligned: m entries per track, the newest last; entries before
    ``first`` are unused (stamp -inf, values 0).

    * ``track_ids``, ``object_classes``: A track ids (sorted) and their newest class
    * ``stamps``: (A, m) s
    * ``positions``: (A, m, 2) map frame; ``yaw``: (A, m)
    * ``velocities``: (A, m, 2) input velocities (0 where none); ``has_velocity``: (A, m) bool
    * ``first``: (A,) index of each track's oldest entry in the view
    * ``sizes``: (A, 2) newest (length, width); ``parked_flags``: (A,) newest ``parked`` input
    """

    track_ids: List[str]
    object_classes: List[str]
    stamps: np.ndarray
    positions: np.ndarray
    yaw: np.ndarray
    velocities: np.ndarray
    has_velocity: np.ndarray
    first: np.ndarray
    sizes: np.ndarray
    parked_flags: np.ndarray


class TrackStore(Counted):
    """Per-track ring buffers of observations (module docstring for the rules).

    Parameters: ``spec`` (grid, gaps, ages, parked rule: they size the window), ``fixed_frame``
    (only this frame is accepted), ``max_tracks`` (bound on live tracks), ``max_future`` (s,
    future-stamp check, None = off), ``min_store_interval`` (s), ``bounds`` (``InputBounds``,
    default ``InputBounds()``; the attribute may be replaced).
    """

    def __init__(self, spec: HistorySpec, fixed_frame: str = "map", max_tracks: int = 4096,
                 max_future: Optional[float] = 10.0, min_store_interval: float = 0.05,
                 bounds: Optional[InputBounds] = None):
        name = type(self).__name__
        if spec.history < 1 or not spec.dt > 0:
            raise ValueError(f"{name}: spec.history must be >= 1 and spec.dt > 0, got {spec}")
        if max_tracks < 1:
            raise ValueError(f"{name}: max_tracks must be >= 1, got {max_tracks}")
        if not min_store_interval > 0:
            raise ValueError(f"{name}: min_store_interval must be > 0, got {min_store_interval}")
        self.spec = spec
        self.fixed_frame = str(fixed_frame)
        self.max_tracks = int(max_tracks)
        self.max_future = None if max_future is None else float(max_future)
        self.min_store_interval = float(min_store_interval)
        self.bounds = InputBounds() if bounds is None else bounds
        self.window = max((spec.history - 1) * spec.dt + spec.max_gap + spec.max_track_age,
                          spec.parked_min_history + spec.max_gap) + 0.5
        self.capacity = int(math.ceil(self.window / self.min_store_interval)) + 4
        self._counters: Dict[str, int] = {}
        self._slot: Dict[str, int] = {}  # track id -> slot
        self._free: List[int] = []
        self._newest_seen = -math.inf
        self._query_time = -math.inf  # stamp of the latest expire call (the consumer's clock)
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

    def _follow_live_tracks(self) -> None:
        """The newest stamp back to that of the live tracks (after removals)."""
        self._newest_seen = float(self._last[:self._used].max()) if self._slot else -math.inf

    def _remove_where(self, gone: List[str], key: str) -> None:
        for tid in gone:
            self._remove(tid)
        if gone:
            self._follow_live_tracks()
        self._count_event(key, len(gone))

    @property
    def reference_time(self) -> float:
        """The store's own clock without a caller's (module docstring): the later of the newest
        live stamp and the latest ``expire`` stamp; -inf before either exists."""
        return max(self._newest_seen, self._query_time)

    def _eviction_limit(self, now: Optional[float]) -> float:
        """Tracks whose newest stamp is older than this may make room for a new one."""
        clock = self._newest_seen if now is None else now
        if now is None and self.max_future is not None and self._query_time > -math.inf:
            clock = min(clock, self._query_time + self.max_future)
        return clock - self.spec.max_track_age

    def _expire_older_than(self, limit: float) -> None:
        if self._slot:
            self._remove_where([tid for tid, s in self._slot.items() if self._last[s] < limit], "expired")

    # ------------------------------------------------------------------ input
    def add(self, obs: ObjectObservation, now: Optional[float] = None, max_future: Optional[float] = None) -> bool:
        """Store one observation; False (and a counted reason) when it is dropped.  ``now``: the
        caller's clock (s; the reference of the future-stamp check and the eviction), None =
        the store's own ``reference_time``; ``max_future``: the future-stamp limit of this call
        (s), None = ``self.max_future``."""
        if obs.frame_id != self.fixed_frame:
            self._count_event("wrong_frame")
            return False
        has_v = obs.vx is not None and obs.vy is not None
        vals = (obs.stamp, obs.x, obs.y, obs.yaw, obs.length, obs.width) + ((obs.vx, obs.vy) if has_v else ())
        if not all(is_finite(v) for v in vals):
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
        if now is not None and not is_finite(now):
            now = None
        ref = self.reference_time if now is None else float(now)
        ahead = self.max_future if max_future is None else float(max_future)
        if ahead is not None and ref > -math.inf and stamp > ref + ahead:
            self._count_event("future_stamp")
            return False
        tid = str(obs.track_id)
        s = self._slot.get(tid)
        if s is None:
            if len(self._slot) >= self.max_tracks:
                self._expire_older_than(self._eviction_limit(now))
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
            self._remove_where([tid for tid, s in self._slot.items()
                                if end.object_class is None or self._cls[s] == end.object_class], "deleted")
        elif str(end.track_id) in self._slot:
            self._remove_where([str(end.track_id)], "deleted")
        else:
            self._count_event("delete_unknown")

    def expire(self, stamp: float) -> None:
        """Move the consumer's clock to ``stamp`` and remove the tracks it makes stale or future
        (module docstring); later observations are checked for future stamps against it."""
        if not is_finite(stamp):
            raise ValueError(f"{type(self).__name__}.expire: stamp must be finite, got {stamp!r}")
        t = float(stamp)
        self._query_time = t
        self._expire_older_than(t - self.spec.max_track_age)
        if self.max_future is not None:
            self._remove_where([tid for tid, s in self._slot.items() if self._last[s] > t + self.max_future],
                               "expired_future")

    # ------------------------------------------------------------------ output
    def recent(self, stamp: float) -> TrackWindow:
        """The stored observations a read at ``stamp`` can use (entries older than
        ``stamp - window`` are left out, one more is kept as a bracket); changes nothing.

        Needs at least one track (``len(self) > 0``).
        """
        t = float(stamp)
        tids = sorted(self._slot)
        slots = np.fromiter((self._slot[k] for k in tids), np.int64, len(tids))
        cap = self.capacity
        cnt = self._count[slots]
        recent = (self._ts[slots] >= t - self.window).sum(axis=1)
        m = int(min(max(int(recent.max()) + 1, 1), int(cnt.max())))
        # chronological, right-aligned view of the last m entries; unused entries are -inf
        col = (self._head[slots][:, None] + np.arange(cap - m, cap)[None, :]) % cap  # (A, m)
        val = self._val[slots[:, None], col]         # (A, m, F)
        return TrackWindow(
            track_ids=tids,
            object_classes=[self._cls[s] for s in slots],
            stamps=self._ts[slots[:, None], col],
            positions=val[..., [_X, _Y]],
            yaw=val[..., _YAW],
            velocities=val[..., [_VX, _VY]],
            has_velocity=val[..., _HASV] > 0.5,
            first=np.maximum(m - cnt, 0),
            sizes=self._size[slots],
            parked_flags=self._pflag[slots],
        )
