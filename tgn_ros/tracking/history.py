"""Per-track observation history on the model's 2 Hz grid (``HistoryBuffer``).

``HistoryBuffer`` is a ``TrackStore`` (``tgn_ros.tracking.track_store``: input checks, bounded ring
buffers, ``expire``) that reads ``ActorHistories`` on the grid ``t - (H-1)*dt, ..., t``
(``HistorySpec``: H = 5 states, dt = 0.5 s).  One cycle of a consumer at stamp ``t``:

    buffer.expire(t)                 # removes stale / future tracks, moves the consumer's clock
    snap = buffer.snapshot(t)        # pure: changes neither tracks nor counters
    buffer.add_counts(snap.counts)   # no_current_state, parked, velocity_unknown

The grid states come from ``tgn_ros.tracking.resampling`` (interpolation, extrapolation, velocity
estimates, current heading), the parked tracks from ``tgn_ros.tracking.parked_rule``.  Velocities are
estimated from the positions unless ``HistorySpec.input_velocity`` is set, in which case an
observation's own velocity (Odometry, Autoware twist) is used where it carries one.  A track is an
actor at ``t`` only if its current grid state (g = t) is observed (else counted
``no_current_state``) and it is not parked (counted ``parked``); an actor whose current velocity
is neither given nor estimable is counted ``velocity_unknown``.  ``sizes`` and
``object_classes`` come from the newest observation.  Actors are returned sorted by track id.
Object classes are not filtered here (the graph builder keeps the vehicle classes).
"""
from __future__ import annotations

from typing import Dict, NamedTuple, Optional

import numpy as np

from ..config import HistorySpec
from ..scene.lane_index import VehicleLaneIndex
from ..types import ActorHistories
from .input_checks import InputBounds, is_finite
from .parked_rule import parked_mask
from .resampling import resample
from .track_store import TrackStore


class HistorySnapshot(NamedTuple):
    """What ``HistoryBuffer.snapshot`` reads at one stamp: the ``actors`` and the ``counts`` of
    tracks left out or incomplete (``no_current_state``, ``parked``, ``velocity_unknown``)."""

    actors: ActorHistories
    counts: Dict[str, int]


class HistoryBuffer(TrackStore):
    """Per-track ring buffers of observations; ``snapshot`` resamples them (module docstring).

    Parameters: those of ``TrackStore`` (``spec``, ``fixed_frame``, ``max_tracks``,
    ``max_future``, ``min_store_interval``, ``bounds``), and ``lane_index`` (for the parked
    rule), ``match_tolerance`` (s), ``max_extrapolation`` (s, default ``spec.max_gap``).
    """

    def __init__(self, spec: HistorySpec, fixed_frame: str = "map",
                 lane_index: Optional[VehicleLaneIndex] = None, max_tracks: int = 4096,
                 max_future: Optional[float] = 10.0, match_tolerance: float = 0.05,
                 max_extrapolation: Optional[float] = None, min_store_interval: float = 0.05,
                 bounds: Optional[InputBounds] = None):
        super().__init__(spec, fixed_frame=fixed_frame, max_tracks=max_tracks, max_future=max_future,
                         min_store_interval=min_store_interval, bounds=bounds)
        self.lane_index = lane_index
        self.match_tolerance = float(match_tolerance)
        self.max_extrapolation = float(spec.max_gap if max_extrapolation is None else max_extrapolation)

    def snapshot(self, stamp: float) -> HistorySnapshot:
        """Actors at ``stamp`` with their (H,) grid history (module docstring for the rules);
        changes nothing (``expire`` first to leave out stale tracks).

        ``HistorySnapshot.actors``: positions / velocities (A, H, 2), mask (A, H), yaw (A,),
        sizes (A, 2), map frame.
        """
        if not is_finite(stamp):
            raise ValueError(f"HistoryBuffer.snapshot: stamp must be finite, got {stamp!r}")
        t = float(stamp)
        spec = self.spec
        if not len(self):
            return HistorySnapshot(ActorHistories.empty(t, spec.history), {})
        win = self.recent(t)
        # the observations' own velocities only when the spec asks for them, else estimated
        has_velocity = win.has_velocity if spec.input_velocity else np.zeros_like(win.has_velocity)
        grid = resample(win.stamps, win.first, win.positions, win.yaw, win.velocities, has_velocity,
                        t, spec.history, spec.dt, spec.max_gap, self.match_tolerance, self.max_extrapolation)
        current = grid.observed[:, -1]
        parked = parked_mask(win.parked_flags, win.stamps, win.positions, win.first,
                             grid.positions[:, -1], current, spec, self.match_tolerance, self.lane_index)
        keep = current & ~parked
        counts = {"no_current_state": int((~current).sum()), "parked": int(parked.sum()),
                  "velocity_unknown": int((grid.velocity_unknown[:, -1] & keep).sum())}
        idx = np.flatnonzero(keep)
        actors = ActorHistories(
            stamp=t,
            track_ids=[win.track_ids[i] for i in idx],
            object_classes=[win.object_classes[i] for i in idx],
            positions=grid.positions[idx].astype(np.float64),
            velocities=grid.velocities[idx].astype(np.float64),
            mask=grid.observed[idx].copy(),
            yaw=grid.yaw[idx].astype(np.float64),
            sizes=win.sizes[idx].copy(),
        )
        return HistorySnapshot(actors, counts)
