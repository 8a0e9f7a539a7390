"""The one path from observations to model tensors (docs/design.md "One path for data").

``ScenePipeline`` owns the history buffers and the graph builder for one map.  The live node,
MCAP replay and dataset building all feed it core observations (decoded by ``msg_adapters``) and
ask it for a ``GraphBatch`` at a query stamp; nothing else turns observations into tensors.
"""
from __future__ import annotations

import time
from collections import Counter
from typing import Dict, Iterable, List, Optional, Tuple

from .config import PipelineConfig
from .scene.driving_side import mirror_map, mirror_snapshot
from .scene.graph_batch import GraphBatch
from .scene.graph_builder import GraphBuilder
from .scene.lane_index import VehicleLaneIndex
from .scene.map_format import MapData
from .tracking.history import HistoryBuffer
from .tracking.light_buffer import LightStateBuffer
from .types import LightObservation, SceneSnapshot, TrackEnd


class ScenePipeline:
    """Observations in, ``GraphBatch`` out, for one map and one ``PipelineConfig``.

    ``ego_id``: track id of the self-driving vehicle (centre of the ego-radius filter); may be
    set later through the attribute.
    ``mirror``: build the graph of the mirrored scene (``tgn_ros.scene.driving_side``: the map and
    the actor histories mirrored y -> -y, ``batch.meta["mirrored"]``), the left-hand map the model
    sees as right-hand traffic; the inputs, history buffers and snapshot stay in the real frame.
    """

    def __init__(self, map_data: MapData, config: PipelineConfig, fixed_frame: str = "map",
                 ego_id: Optional[str] = None, mirror: bool = False):
        self.map = map_data
        self.config = config
        self.fixed_frame = fixed_frame
        self.ego_id = ego_id
        self.lane_index = VehicleLaneIndex(map_data)
        self.history = HistoryBuffer(config.history, fixed_frame=fixed_frame, lane_index=self.lane_index)
        self.lights = LightStateBuffer(map_data.light_ids(), config.history.max_light_age)
        self.mirror = bool(mirror)
        self.builder = GraphBuilder(mirror_map(map_data) if self.mirror else map_data, config)
        self.timings: Dict[str, float] = {}

    # ---------------------------------------------------------------- inputs
    def admit_objects(self, observations: Iterable, now: Optional[float] = None,
                      max_future: Optional[float] = None) -> List:
        """Add ObjectObservation / TrackEnd items in order; returns those that took effect: the
        observations the history buffer accepted and every ``TrackEnd``, in order.  ``now``: the
        caller's clock at receipt (s; reference of the future-stamp check, None = the buffer's
        own), ``max_future``: how far after it a stamp may lie (s; None = the buffer's
        ``max_future``) -- ``tgn_ros.tracking.track_store``."""
        out = []
        for item in observations:
            if isinstance(item, TrackEnd):
                self.history.end_track(item)
                out.append(item)
            elif self.history.add(item, now, max_future):
                out.append(item)
        return out

    def add_objects(self, observations: Iterable, now: Optional[float] = None,
                    max_future: Optional[float] = None) -> int:
        """``admit_objects``; returns how many observations were accepted."""
        return sum(1 for it in self.admit_objects(observations, now, max_future) if not isinstance(it, TrackEnd))

    def add_lights(self, observations: Iterable[LightObservation], now: Optional[float] = None,
                   max_future: Optional[float] = None) -> int:
        """Add light observations; returns how many were accepted.  ``now`` / ``max_future``: the
        future-stamp check (``tgn_ros.tracking.light_buffer``; without ``now`` none)."""
        return sum(1 for o in observations if self.lights.add(o, now, max_future))

    # ---------------------------------------------------------------- outputs
    def build(self, stamp: float) -> Tuple[GraphBatch, SceneSnapshot]:
        """GraphBatch (one scene) at ``stamp`` and the snapshot it was built from (in the real
        frame; with ``mirror`` the batch is of its mirror image).

        The one step that changes the buffers on the consumer's clock: tracks stale or in the
        future at ``stamp`` and light states in the future are expired first, then the
        snapshot's counts are added to the counters.  ``self.timings`` gets ``history`` and
        ``graph`` seconds of this call.
        """
        t0 = time.perf_counter()
        self.history.expire(stamp)
        self.lights.expire(stamp)
        actors = self.history.snapshot(stamp)
        lights = self.lights.states(stamp)
        self.history.add_counts(actors.counts)
        self.lights.add_counts(lights.counts)
        snap = SceneSnapshot(stamp=stamp, actors=actors.actors, light_states=lights.states, ego_id=self.ego_id)
        t1 = time.perf_counter()
        batch = self.builder.build(mirror_snapshot(snap) if self.mirror else snap)
        batch.meta["mirrored"] = self.mirror
        t2 = time.perf_counter()
        self.timings = {"history": t1 - t0, "graph": t2 - t1}
        return batch, snap

    @property
    def counters(self) -> Dict[str, int]:
        """Dropped / expired / stale input counts by reason (``objects.*`` and ``lights.*``)."""
        c: Counter = Counter()
        for k, v in self.history.counters.items():
            c[f"objects.{k}"] += v
        for k, v in self.lights.counters.items():
            c[f"lights.{k}"] += v
        return dict(c)
