"""Ground truth of a recording: every object track with its poses and sizes, and true light states.

Built from the same decoded observations the node sees: ``from_events`` (a
``tgn_ros.training.dataset.ScenarioRecord``'s events) or ``from_bag`` (a bag through the node's decoders,
as ``tgn replay --metrics`` and ``tgn demo`` read it).  Positions at query times use ``tgn_ros.training.dataset.interpolate_track``, the
rule of the training labels.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np

from msg_adapters.autoware import decode_tracked_objects
from msg_adapters.bag import BagReader, BagReadError
from msg_adapters.lights import decode_marker_lights
from msg_adapters.node_types import Odometry, TrackedObjects
from msg_adapters.objects import decode_marker_objects, decode_odometry
from msg_adapters.scenario import TOPIC_OBJECTS, TOPIC_TRUE_LIGHTS

from ..tracking.recording import interpolate_track
from ..types import LightState, ObjectObservation


@dataclass
class Track:
    """Observations of one track as they arrive (lists, sorted by ``GroundTruth.finish``)."""

    stamps: List[float] = field(default_factory=list)
    xy: List[Tuple[float, float]] = field(default_factory=list)
    yaw: List[float] = field(default_factory=list)
    size: List[Tuple[float, float]] = field(default_factory=list)
    cls: str = ""


@dataclass
class GroundTruth:
    """``tracks``: track id -> (stamps (K,), xy (K, 2), yaw (K,), size (K, 2)), strictly increasing
    stamps; ``classes``: track id -> object class; ``lights``: time-ordered (stamp, {light id: state
    int}) of the true states; ``error``: why reading stopped early ("" when complete)."""

    tracks: Dict[str, Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
    lights: List[Tuple[float, Dict[int, int]]]
    error: str = ""
    classes: Dict[str, str] = field(default_factory=dict)

    @classmethod
    def build(cls, observations: Iterable[ObjectObservation],
              lights: Sequence[Tuple[float, Dict[int, int]]] = (), error: str = "") -> "GroundTruth":
        """From object observations in any order (non-finite ones skipped; for equal stamps the
        first one is kept)."""
        raw: Dict[str, Track] = {}
        for o in observations:
            if not isinstance(o, ObjectObservation):
                continue
            if not all(math.isfinite(v) for v in (o.stamp, o.x, o.y, o.yaw)):
                continue
            tr = raw.setdefault(o.track_id, Track())
            tr.stamps.append(o.stamp)
            tr.xy.append((o.x, o.y))
            tr.yaw.append(o.yaw)
            tr.size.append((o.length, o.width))
            tr.cls = o.object_class
        out = {}
        for tid, tr in raw.items():
            st = np.asarray(tr.stamps, float)
            order = np.argsort(st, kind="stable")
            st = st[order]
            keep = np.concatenate([[True], np.diff(st) > 0]) if len(st) else np.zeros(0, bool)
            idx = order[keep]
            out[tid] = (st[keep], np.asarray(tr.xy, float)[idx], np.asarray(tr.yaw, float)[idx],
                        np.asarray(tr.size, float)[idx])
        return cls(out, sorted(lights, key=lambda x: x[0]), error, {t: r.cls for t, r in raw.items()})

    @classmethod
    def from_events(cls, events: Sequence[Tuple[float, str, list]],
                    true_lights: Sequence[Tuple[float, Dict[int, LightState]]] = ()) -> "GroundTruth":
        """From a ``ScenarioRecord``'s events and true light states."""
        obs = (o for _, kind, items in events if kind == "objects" for o in items)
        lights = [(t, {int(k): int(v) for k, v in s.items() if v != LightState.UNKNOWN}) for t, s in true_lights]
        return cls.build(obs, lights)

    @classmethod
    def from_bag(cls, bag: str, fixed_frame: str, light_ids: Iterable[int], objects_topic: str = TOPIC_OBJECTS,
                 true_lights_topic: str = TOPIC_TRUE_LIGHTS) -> "GroundTruth":
        """Every object observation (the node's decoders, MarkerArray or Odometry) and the true
        light states of a bag (MarkerArray, Odometry or Autoware TrackedObjects); reading stops at damage (``error`` set)."""
        observations: List[ObjectObservation] = []
        lights: List[Tuple[float, Dict[int, int]]] = []
        error = ""
        ids = set(light_ids)
        try:
            for topic, msg, log_ns in BagReader(bag).messages(topics=[objects_topic, true_lights_topic]):
                t = log_ns * 1e-9
                if topic == objects_topic:
                    if isinstance(msg, TrackedObjects):
                        res = decode_tracked_objects(msg, fixed_frame, default_stamp=t)
                    elif isinstance(msg, Odometry):
                        res = decode_odometry(msg, fixed_frame, default_stamp=t)
                    else:
                        res = decode_marker_objects(msg, fixed_frame, default_stamp=t)
                    observations.extend(o for o in res.items if isinstance(o, ObjectObservation))
                else:
                    res = decode_marker_lights(msg, ids, default_stamp=t)
                    lights.append((t, {l.light_id: int(l.state) for l in res.lights if l.state != LightState.UNKNOWN}))
        except BagReadError as exc:
            error = str(exc)
        return cls.build(observations, lights, error)

    def positions_at(self, track_id: str, query: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(T, 2) positions and (T,) validity of ``track_id`` at ``query`` (T,) times."""
        tr = self.tracks.get(track_id)
        q = np.asarray(query, float)
        if tr is None:
            return np.zeros((len(q), 2)), np.zeros(len(q), bool)
        pos, _, valid = interpolate_track(tr[0], tr[1], q)
        return pos, valid

    def state_at(self, track_id: str, t: float) -> Optional[Tuple[float, float, float]]:
        """(yaw, length, width) of the latest observation at or before ``t`` (None if none)."""
        tr = self.tracks.get(track_id)
        if tr is None:
            return None
        i = int(np.searchsorted(tr[0], t + 1e-9, side="right")) - 1
        if i < 0:
            return None
        return float(tr[2][i]), float(tr[3][i, 0]), float(tr[3][i, 1])

    def light_states_at(self, t: float) -> Dict[int, int]:
        stamps = [s for s, _ in self.lights]
        i = int(np.searchsorted(stamps, t + 1e-9, side="right")) - 1
        return dict(self.lights[i][1]) if i >= 0 else {}
