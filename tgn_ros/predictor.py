"""ROS-free inference runner: pipeline -> scripted model -> Predictions.

Used by the node (``tgn_ros.node``), by replay and by evaluation, so all three run the exact
same code.  The pipeline configuration comes from the model's metadata: the node rasterizes what
the model was trained on.
"""
from __future__ import annotations

import time
from typing import Dict, Optional

import numpy as np
import torch

from .config import GraphSpec, PipelineConfig
from .map_format import MapData
from .model.export import LoadedModel
from .model.postprocess import to_predictions
from .pipeline import ScenePipeline
from .predictions import Predictions


class Predictor:
    """Owns a ``ScenePipeline`` and a loaded TorchScript model.

    ``graph_overrides``: GraphSpec fields to override (thresholds are node parameters; the
    raster spec and history are fixed by the model).
    """

    def __init__(self, model: LoadedModel, map_data: MapData, fixed_frame: str = "map",
                 torch_threads: int = 1, graph_overrides: Optional[Dict[str, object]] = None,
                 history_overrides: Optional[Dict[str, object]] = None):
        cfg = model.pipeline_config
        if graph_overrides or history_overrides:
            d = cfg.to_dict()
            d["graph"].update(graph_overrides or {})
            d["history"].update(history_overrides or {})
            cfg = PipelineConfig.from_dict(d)
        self.config = cfg
        self.model = model
        self.map = map_data
        self.fixed_frame = fixed_frame
        if torch_threads > 0:
            torch.set_num_threads(int(torch_threads))
        self.pipeline = ScenePipeline(map_data, cfg, fixed_frame=fixed_frame)

    def build(self, stamp: float):
        """(GraphBatch, SceneSnapshot) at ``stamp`` from everything fed to ``self.pipeline``.

        This is the only step that reads the input buffers (a caller feeding inputs from other
        threads holds its lock around this call only); ``infer`` then needs no lock.
        """
        return self.pipeline.build(stamp)

    def infer(self, batch, stamp: float, timings: Optional[Dict[str, float]] = None) -> Predictions:
        """Run the model on a one-scene ``batch`` and convert to ``Predictions``.

        ``Predictions.timings`` holds seconds for the stages in ``timings`` plus inference and
        postprocess.
        """
        timings = dict(timings or {})
        t0 = time.perf_counter()
        if batch.num_nodes == 0:
            pred = Predictions.empty(stamp, self.fixed_frame, self.config.history.dt, self.config.history.horizon)
            timings.update(inference=0.0, postprocess=0.0)
            pred.timings = timings
            return pred
        # Graph sizes change every cycle; TorchScript's profiling optimizer re-specialises on new
        # shapes, which cost 100-300 ms spikes (64 vehicles: inference p95 336 ms). Without it the
        # steady state is as fast and the spikes go (p95 78 ms); scoped to this call only.
        with torch.inference_mode(), torch.jit.optimized_execution(False):
            outputs = self.model.module(**batch.to_tensors())
        t1 = time.perf_counter()
        pred = to_predictions(batch, outputs, frame_id=self.fixed_frame, dt=self.config.history.dt)[0]
        t2 = time.perf_counter()
        timings.update(inference=t1 - t0, postprocess=t2 - t1)
        pred.timings = timings
        return pred

    def predict(self, stamp: float) -> Predictions:
        """``build`` then ``infer`` (timings: history, graph, inference, postprocess)."""
        batch, _ = self.build(stamp)
        return self.infer(batch, stamp, self.pipeline.timings)
