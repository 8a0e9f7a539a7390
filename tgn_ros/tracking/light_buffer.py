"""The latest observed state of every map traffic light, and its age rule."""
from __future__ import annotations

from typing import Dict, Iterable, NamedTuple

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
    stamp equal to the light's last one (``duplicate``) or earlier (``out_of_order``).
    ``states(t)`` gives every map light: its latest state if ``t - stamp <= max_age`` (an
    observation stamped after ``t`` counts as current), else UNKNOWN -- ``stale`` when the light
    had an (old) observation, ``never_seen`` when it had none (in ``LightStates.counts``; the
    caller adds them to ``counters`` with ``add_counts``).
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
        if not is_finite(obs.stamp):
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
