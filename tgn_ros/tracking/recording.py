"""A recorded scenario in core types and its replay into a tracking sink.

``ScenarioRecord`` is what ``msg_adapters.scenario`` decodes from one bag (inputs as time-ordered
events, every track's observed positions, the ground-truth light states); dataset building
(``tgn_ros.training.dataset``) and evaluation (``tgn_ros.evaluation``) replay it with
``ScenarioRecord.replay`` into a ``ScenePipeline`` or a ``Predictor``, and label futures with
``interpolate_track``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Iterable, Iterator, List, Sequence, Tuple

import numpy as np

from ..scene.map_format import MapData
from ..types import LightState

LABEL_TOLERANCE = 0.15  # s: a future state is labelled only if an observation lies this close


@dataclass
class ScenarioRecord:
    """Decoded content of one recorded bag (core types only).

    * ``events``: time-ordered list of (stamp, kind, items): kind "objects" (ObjectObservation /
      TrackEnd items) or "lights" (LightObservation items)
    * ``tracks``: track id -> (stamps (K,), xy (K, 2)) of every object observation (labels)
    * ``true_lights``: time-ordered list of (stamp, {light id: LightState}) ground truth
    """

    name: str
    info: Dict[str, object]
    map_data: MapData
    events: List[Tuple[float, str, list]]
    tracks: Dict[str, Tuple[np.ndarray, np.ndarray]]
    true_lights: List[Tuple[float, Dict[int, LightState]]]
    decode_drops: Dict[str, int] = field(default_factory=dict)

    @property
    def span(self) -> Tuple[float, float]:
        if not self.events:
            return (0.0, 0.0)
        return (self.events[0][0], self.events[-1][0])

    def replay(self, sink, stamps: Iterable[float]) -> Iterator[float]:
        """Feed the events into ``sink`` (``add_objects`` / ``add_lights``) up to each of the
        ascending ``stamps`` in turn and yield that stamp: the sink then holds exactly the inputs
        stamped at or before it."""
        events = self.events
        i = 0
        for t in stamps:
            while i < len(events) and events[i][0] <= t + 1e-9:
                _, kind, items = events[i]
                if kind == "objects":
                    sink.add_objects(items)
                else:
                    sink.add_lights(items)
                i += 1
            yield float(t)


def true_light_states_at(true_lights: Sequence[Tuple[float, Dict[int, LightState]]], stamp: float) -> Dict[int, LightState]:
    """Latest ground-truth light states at or before ``stamp`` ({} before the first)."""
    stamps = [s for s, _ in true_lights]
    i = int(np.searchsorted(stamps, stamp + 1e-9, side="right")) - 1
    return dict(true_lights[i][1]) if i >= 0 else {}


def interpolate_track(stamps: np.ndarray, xy: np.ndarray, query: np.ndarray,
                      tol: float = LABEL_TOLERANCE) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions and velocities of one track at ``query`` times.

    stamps (K,), xy (K, 2), query (T,) -> positions (T, 2), velocities (T, 2), valid (T,) bool.
    Valid where ``query`` lies inside the track's span and an observation is within ``tol``.
    Velocity: central difference of the interpolated positions over +-0.25 s (clamped to span).
    """
    q = np.asarray(query, float)
    pos = np.zeros((len(q), 2))
    vel = np.zeros((len(q), 2))
    if len(stamps) == 0:
        return pos, vel, np.zeros(len(q), bool)
    inside = (q >= stamps[0] - 1e-6) & (q <= stamps[-1] + 1e-6)
    j = np.clip(np.searchsorted(stamps, q), 0, len(stamps) - 1)
    near = np.minimum(np.abs(stamps[j] - q), np.abs(stamps[np.maximum(j - 1, 0)] - q)) <= tol
    valid = inside & near
    pos[:, 0] = np.interp(q, stamps, xy[:, 0])
    pos[:, 1] = np.interp(q, stamps, xy[:, 1])
    if len(stamps) > 1:
        lo = np.clip(q - 0.25, stamps[0], stamps[-1])
        hi = np.clip(q + 0.25, stamps[0], stamps[-1])
        span = np.maximum(hi - lo, 1e-6)
        for k in range(2):
            vel[:, k] = (np.interp(hi, stamps, xy[:, k]) - np.interp(lo, stamps, xy[:, k])) / span
        vel[(hi - lo) < 1e-3] = 0.0
    return pos, vel, valid
