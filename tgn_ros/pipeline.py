"""The one path from observations to model tensors (docs/design.md "One path for data").

``ScenePipeline`` owns the history buffers and the graph builder for one map.  The live node,
MCAP replay and dataset building all feed it core observations (decoded by ``msg_adapters``) and
ask it for a ``GraphBatch`` at a query stamp; nothing else turns observations into tensors.
"""
from __future__ import annotations

import time
from collections import Counter
from typing import Dict, Iterable, Optional, Tuple

from .config import PipelineConfig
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
    """

    def __init__(self, map_data: MapData, config: PipelineConfig, fixed_frame: str = "map",
                 ego_id: Optional[str] = None):
        self.map = map_data
        self.config = config
        self.fixed_frame = fixed_frame
        self.ego_id = ego_id
        self.lane_index = VehicleLaneIndex(map_data)
        self.history = HistoryBuffer(config.history, fixed_frame=fixed_frame, lane_index=self.lane_index)
        self.lights = LightStateBuffer(map_data.light_ids(), config.history.max_light_age)
        self.builder = GraphBuilder(map_data, config)
        self.timings: Dict[str, float] = {}

    # ---------------------------------------------------------------- inputs
    def add_objects(self, observations: Iterable) -> int:
        """Add ObjectObservation / TrackEnd items in order; returns how many were accepted."""
        n = 0
        for item in observations:
            if isinstance(item, TrackEnd):
                self.history.end_track(item)
            elif self.history.add(item):
                n += 1
        return n

    def add_lights(self, observations: Iterable[LightObservation]) -> int:
        return sum(1 for o in observations if self.lights.add(o))

    # ---------------------------------------------------------------- outputs
    def build(self, stamp: float) -> Tuple[GraphBatch, SceneSnapshot]:
        """GraphBatch (one scene) at ``stamp`` and the snapshot it was built from.

        The one step that changes the buffers on the consumer's clock: tracks stale or in the
        future at ``stamp`` are expired first, then the snapshot's counts are added to the
        counters.  ``self.timings`` gets ``history`` and ``graph`` seconds of this call.
        """
        t0 = time.perf_counter()
        self.history.expire(stamp)
        actors = self.history.snapshot(stamp)
        lights = self.lights.states(stamp)
        self.history.add_counts(actors.counts)
        self.lights.add_counts(lights.counts)
        snap = SceneSnapshot(stamp=stamp, actors=actors.actors, light_states=lights.states, ego_id=self.ego_id)
        t1 = time.perf_counter()
        batch = self.builder.build(snap)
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
