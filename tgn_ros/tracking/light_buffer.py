"""The latest observed state of every map traffic light, and its age rule."""
from __future__ import annotations

import math
from typing import Dict, Iterable, NamedTuple, Optional

from ..types import LightObservation, LightState
from .input_checks import Counted, is_finite


class LightStates(NamedTuple):
    """What ``LightStateBuffer.states`` reads at one stamp: ``states`` (light id -> state, every
    map light) and ``counts`` (``stale``, ``never_seen``: lights read as UNKNOWN, by reason)."""

    states: Dict[int, LightState]
    counts: Dict[str, int]


class LightStateBuffer(Counted):
    """Latest observed state per map traffic light.

    ``add`` drops (returns False, counts): an id not in ``light_ids`` (``unknown_light_id``), a
    non-finite stamp (``non_finite``), a state that is not a ``LightState`` (``bad_state``), a
    stamp more than ``max_future`` s after the caller's clock ``now`` when one is given
    (``future_stamp``; ``max_future=None`` disables the check), a stamp equal to the light's last
    one (``duplicate``) or earlier (``out_of_order``).  ``expire(t)`` (the consumer's clock, once
    per cycle before ``states``) removes the states stamped more than ``max_future`` after ``t``
    (``expired_future``), so a future stamp that got in (no clock given) holds a light only until
    then: the light's next valid observation is accepted.
    ``states(t)`` gives every map light: its latest state if ``t - stamp <= max_age`` (an
    observation stamped after ``t`` counts as current), else UNKNOWN -- ``stale`` when the light
    had an (old) observation, ``never_seen`` when it had none (in ``LightStates.counts``; the
    caller adds them to ``counters`` with ``add_counts``).
    """

    def __init__(self, light_ids: Iterable[int], max_age: float, max_future: Optional[float] = 10.0):
        self.light_ids = sorted({int(i) for i in light_ids})
        self._ids = frozenset(self.light_ids)
        self.max_age = float(max_age)
        self.max_future = None if max_future is None else float(max_future)
        self._latest: Dict[int, tuple] = {}
        self._counters: Dict[str, int] = {}

    def add(self, obs: LightObservation, now: Optional[float] = None, max_future: Optional[float] = None) -> bool:
        """Store one light observation; False (and a counted reason) when it is dropped.
        ``now``: the caller's clock (s) for the future-stamp check, None = no check;
        ``max_future``: its limit for this call (s), None = ``self.max_future``."""
        lid = obs.light_id
        try:
            known = int(lid) == lid and int(lid) in self._ids
        except (TypeError, ValueError, OverflowError):
            known = False
        if not known:
            self._count_event("unknown_light_id")
            return False
        lid = int(lid)
        if not is_finite(obs.stamp):
            self._count_event("non_finite")
            return False
        try:
            state = LightState(obs.state)
        except ValueError:
            self._count_event("bad_state")
            return False
        ahead = self.max_future if max_future is None else float(max_future)
        if ahead is not None and now is not None and is_finite(now) and obs.stamp > now + ahead:
            self._count_event("future_stamp")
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

    def expire(self, stamp: float) -> None:
        """Remove the states stamped more than ``max_future`` after ``stamp`` (the consumer's
        clock; ``expired_future``)."""
        if not is_finite(stamp):
            raise ValueError(f"LightStateBuffer.expire: stamp must be finite, got {stamp!r}")
        limit = math.inf if self.max_future is None else float(stamp) + self.max_future
        gone = [lid for lid, (t, _) in self._latest.items() if t > limit]
        for lid in gone:
            del self._latest[lid]
        self._count_event("expired_future", len(gone))

    def states(self, stamp: float) -> LightStates:
        """Every map light's state at ``stamp`` (UNKNOWN when stale or unseen); changes nothing."""
        if not is_finite(stamp):
            raise ValueError(f"LightStateBuffer.states: stamp must be finite, got {stamp!r}")
        out: Dict[int, LightState] = {}
        counts: Dict[str, int] = {}
        for lid in self.light_ids:
            prev = self._latest.get(lid)
            if prev is None:
                out[lid] = LightState.UNKNOWN
                counts["never_seen"] = counts.get("never_seen", 0) + 1
            elif stamp - prev[0] <= self.max_age:
                out[lid] = prev[1]
            else:
                out[lid] = LightState.UNKNOWN
                counts["stale"] = counts.get("stale", 0) + 1
        return LightStates(out, counts)
