"""ROS-free inference runner: pipeline -> model -> Predictions.

``Predictor`` is the path from inputs to ``Predictions`` of the node (``tgn_ros.ros``), replay
and ``tgn_ros.evaluation.runner``; ``run_model`` is the one call of a model (``forward``, or
``decode`` with overrides) for the Predictor, ``tgn evaluate`` and ``tgn_ros.whatif.counterfactual``.
The pipeline configuration comes from the model's metadata: the node rasterizes what the model
was trained on.
"""
from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np
import torch

from .config import PipelineConfig
from .interactions.interaction_decision import InteractionDecision
from .model.device import module_device
from .model.export import LoadedModel
from .model.kinematic_fallback import FallbackSpec, apply_fallback, reason_names
from .model.onnx_runtime import OnnxModule
from .model.postprocess import to_predictions
from .model.precision import set_map_encoder_precision
from .pipeline import ScenePipeline
from .predictions import Predictions, drop_non_finite
from .scene.map_format import MapData
from .tracking.input_checks import InputBounds


@dataclass
class Cycle:
    """What ``Predictor.predict`` made of one batch: ``predictions`` (finite outputs only, with
    ``current_poses``), ``non_finite`` (``output.non_finite_<what>`` -> dropped count) and
    ``counts`` (those and ``output.fallback_<reason>``: for the caller's diagnostics; the graph's
    drops are in ``Predictor.counters``)."""

    predictions: Predictions
    non_finite: Dict[str, int] = field(default_factory=dict)
    counts: Dict[str, int] = field(default_factory=dict)


class Predictor:
    """Owns a ``ScenePipeline`` and a loaded model: TorchScript (``load_model``) or ONNX Runtime
    (``tgn_ros.model.onnx_runtime.load_onnx_model``), both called the same way in ``run_model``.

    ``graph_overrides``: GraphSpec fields to override (thresholds are node parameters; the
    raster spec and history are fixed by the model).
    ``node_bucket`` / ``edge_bucket``: the model runs on graphs padded to a multiple of this many
    nodes / edges (1 = no padding); a graph whose node count already is a multiple but whose
    edges need padding gets one padding node (k * node_bucket + 1 nodes).  oneDNN / TorchScript
    prepare kernels per input shape and a run at a shape not seen lately is several times
    slower than a normal one; the edge count changes every cycle, so buckets keep the shapes
    few.  Padding nodes are
    isolated except for the padding edges, which are self-loops on the first padding node, so the
    real nodes' outputs do not change (message passing only follows edges; normalisation layers
    run in eval mode); both are cut from the outputs.
    ``map_encoder_precision``: ``tgn_ros.model.precision`` (the node passes its parameter, default
    auto; the library default float32 is the reference evaluation's).
    ``fallback``: when the output of an actor is replaced by constant velocity
    (``tgn_ros.model.kinematic_fallback``; ``Predictions.fallback`` names the reason).
    """

    def __init__(self, model: LoadedModel, map_data: MapData, fixed_frame: str = "map",
                 torch_threads: int = 1, graph_overrides: Optional[Dict[str, object]] = None,
                 history_overrides: Optional[Dict[str, object]] = None, node_bucket: int = 16,
                 edge_bucket: int = 128, map_encoder_precision: str = "float32",
                 fallback: FallbackSpec = FallbackSpec()):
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
        if int(node_bucket) < 1 or int(edge_bucket) < 1:
            raise ValueError(f"node_bucket and edge_bucket must be >= 1, got {node_bucket}, {edge_bucket}")
        self.node_bucket = int(node_bucket)
        self.edge_bucket = int(edge_bucket)
        # where the model's weights are (load_model's map_location); inputs go there each cycle
        self.device = module_device(model.module)
        if torch_threads > 0:
            torch.set_num_threads(int(torch_threads))
        # the precision in effect (float32 for models without a CNN or exported without the option)
        self.map_encoder_precision = set_map_encoder_precision(model.module, map_encoder_precision)
        self.pipeline = ScenePipeline(map_data, cfg, fixed_frame=fixed_frame)
        self.input_bounds: Optional[InputBounds] = None  # None: the pipeline's default bounds
        self._base_counters: Counter = Counter()  # counters of the pipelines replaced by reset
        self.fallback = fallback
        # the calibrated interaction rule of the model's metadata (None: argmax labels)
        self.interaction_decision = InteractionDecision.from_meta(model.meta)
        # the inference backend in effect, and why (the node's start-up: tgn_ros.model.backend)
        self.backend_note = self.backend

    @property
    def backend(self) -> str:
        """``onnx`` (an ONNX Runtime session) or ``torchscript`` (a torch module)."""
        return "onnx" if isinstance(self.model.module, OnnxModule) else "torchscript"

    # ------------------------------------------------------------------ inputs and state
    # A caller feeding inputs from other threads holds one lock around add_objects /
    # admit_objects, add_lights, build, configure, reset and counters (they touch the input
    # buffers); infer and predict then need no lock.
    def add_objects(self, items, now: Optional[float] = None, max_future: Optional[float] = None) -> int:
        """ObjectObservation / TrackEnd items in arrival order; returns how many were accepted.
        ``now``: the caller's clock at receipt (s), ``max_future``: how far after it a stamp may
        lie (s; None = the buffer's) -- ``ScenePipeline.admit_objects``."""
        return self.pipeline.add_objects(items, now, max_future)

    def admit_objects(self, items, now: Optional[float] = None, max_future: Optional[float] = None) -> List:
        """``add_objects``, returning the items that took effect (the accepted observations and
        every ``TrackEnd``, ``ScenePipeline.admit_objects``)."""
        return self.pipeline.admit_objects(items, now, max_future)

    def add_lights(self, lights, now: Optional[float] = None, max_future: Optional[float] = None) -> int:
        """LightObservation items; returns how many were accepted.  ``now`` / ``max_future``: the
        future-stamp check, as for ``add_objects``."""
        return self.pipeline.add_lights(lights, now, max_future)

    @property
    def track_ids(self) -> List[str]:
        """The live tracks of the history buffer (sorted track ids)."""
        return self.pipeline.history.track_ids

    @property
    def max_tracks(self) -> int:
        """The history buffer's bound on live tracks."""
        return self.pipeline.history.max_tracks

    @property
    def ego_id(self) -> Optional[str]:
        """Track id of the self-driving vehicle (centre of the ego-radius filter), None = none."""
        return self.pipeline.ego_id

    @ego_id.setter
    def ego_id(self, value: Optional[str]) -> None:
        self.pipeline.ego_id = value

    def configure(self, config: PipelineConfig, input_bounds: Optional[InputBounds] = None) -> None:
        """The pipeline configuration of the next cycles (graph thresholds, actor cap) and, when
        given, the plausibility bounds of new observations; the history buffers are kept."""
        self.config = self.pipeline.config = self.pipeline.builder.config = config
        if input_bounds is not None:
            self.input_bounds = input_bounds
        if self.input_bounds is not None:
            self.pipeline.history.bounds = self.input_bounds

    def reset(self) -> None:
        """Empty input buffers (the clock went backwards); configuration, ego id and the
        cumulative ``counters`` are kept."""
        old = self.pipeline
        self._base_counters.update(old.counters)
        self.pipeline = ScenePipeline(self.map, self.config, fixed_frame=self.fixed_frame, ego_id=old.ego_id)
        self.configure(self.config)

    @property
    def counters(self) -> Dict[str, int]:
        """Cumulative counts by reason over every ``reset``: dropped / expired / stale inputs
        (``objects.*``, ``lights.*``) and actors the graphs left out (``graph.*``)."""
        c = Counter(self._base_counters)
        c.update(self.pipeline.counters)
        return dict(c)

    # ------------------------------------------------------------------ cycles
    def build(self, stamp: float):
        """(GraphBatch, SceneSnapshot) at ``stamp`` from every input fed so far; the batch's
        ``meta["build_timings"]`` holds the seconds of its stages.

        This is the only step that reads the input buffers.
        """
        batch, snap = self.pipeline.build(stamp)
        batch.meta["build_timings"] = dict(self.pipeline.timings)
        self._base_counters.update({f"graph.{k}": int(v) for k, v in batch.meta.get("dropped", {}).items()})
        return batch, snap

    def step(self, stamp: float) -> "Cycle":
        """``build`` then ``predict`` at ``stamp`` (callers that feed inputs from the same thread)."""
        batch, _ = self.build(stamp)
        return self.predict(batch, stamp)

    def predict(self, batch, stamp: float) -> "Cycle":
        """``infer`` on a batch of ``build``, then the output checks: non-finite actors / edges /
        lights dropped (``drop_non_finite``), everything counted (``Cycle.counts``)."""
        pred = self.infer(batch, stamp, batch.meta.get("build_timings"))
        counts = Counter(f"output.fallback_{r}" for r in pred.fallback if r)
        pred, non_finite = drop_non_finite(pred)
        counts.update(non_finite)
        return Cycle(pred, non_finite, dict(counts))

    def infer(self, batch, stamp: float, timings: Optional[Dict[str, float]] = None) -> Predictions:
        """Run the model on a one-scene ``batch`` and convert to ``Predictions`` (with the actors'
        current poses and sizes, which the ``predicted_paths`` interaction rule reads).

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
        # Graph sizes change every cycle and TorchScript's profiling optimizer re-specialises the
        # graph on every new shape (a slow run each time); without it the steady state is as
        # fast. Switched off for this call only.
        with torch.inference_mode(), torch.jit.optimized_execution(False):
            outputs = self.run_model(batch.to_tensors())
        t1 = time.perf_counter()
        outputs = dict(outputs)
        outputs["traj"], reason = apply_fallback(outputs["traj"].numpy(), batch.past_states, batch.rasters,
                                                 batch.is_actor, self.config.history.dt, self.fallback,
                                                 batch.edge_index)
        pred = to_predictions(batch, outputs, frame_id=self.fixed_frame, dt=self.config.history.dt)[0]
        if reason.any():
            pred.fallback = reason_names(reason[np.asarray(batch.is_actor, bool)])
        rows = {nid: r for r, nid in enumerate(batch.node_ids)}
        if all(a in rows for a in pred.actor_ids):  # the actors' poses and sizes now (the interaction rule's)
            r = [rows[a] for a in pred.actor_ids]
            pred.current_poses = np.asarray(batch.node_poses, np.float64)[r, :3]
            if batch.actor_sizes is not None:
                pred.actor_sizes = np.asarray(batch.actor_sizes, np.float64)[r]
        pred.interaction_decision = self.interaction_decision
        t2 = time.perf_counter()
        timings.update(inference=t1 - t0, postprocess=t2 - t1)
        pred.timings = timings
        return pred

    def run_model(self, inputs: Dict[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
        """``run_model`` (module function) with this Predictor's model and node / edge buckets."""
        return run_model(self.model, inputs, node_bucket=self.node_bucket, edge_bucket=self.edge_bucket,
                         device=self.device)


def run_model(model, inputs: Dict[str, torch.Tensor], edge_probs: Optional[torch.Tensor] = None,
              node_type_override: Optional[torch.Tensor] = None, node_bucket: int = 1,
              edge_bucket: int = 1, device: Optional[torch.device] = None) -> Dict[str, torch.Tensor]:
    """The model on ``inputs`` (``GraphBatch.to_tensors()``, N nodes, E edges): the one call of a
    model's ``forward`` / ``decode`` (node, replay, evaluation, counterfactuals).

    ``model``: a ``LoadedModel`` (TorchScript or ONNX Runtime) or a module (scripted or eager).
    ``edge_probs`` (E, 3) / ``node_type_override`` (N,) int64 (-1 = keep): the overrides of the
    model's ``decode`` (``tgn_ros.whatif.counterfactual``); without them the model's ``forward`` runs.
    A model without ``decode`` (the ONNX file holds ``forward`` only) raises ValueError for them.
    ``node_bucket`` / ``edge_bucket``: pad the graph to multiples of this many nodes / edges
    (``Predictor``; 1 = no padding).  ``device``: where the module's weights are (None: looked
    up, ``tgn_ros.model.device.module_device``); off the CPU the inputs are moved there and the
    outputs come back on the CPU.  Runs without autograd; the caller chooses inference mode
    and the TorchScript executor settings.

    Returns the model's outputs for the N real nodes and E real edges: ``traj`` (N, T, 4),
    ``light_logits`` (N, 3), ``edge_logits`` / ``edge_probs`` (E, 3).
    """
    module = getattr(model, "module", model)
    overridden = edge_probs is not None or node_type_override is not None
    if overridden and not hasattr(module, "decode"):
        raise ValueError("edge_probs / node_type_override need the model's decode(), which this model lacks "
                         "(an ONNX file holds forward only: use the TorchScript file of tgn export)")
    n = int(inputs["node_types"].shape[0])
    e = int(inputs["edge_index"].shape[1])
    pad_n = (-n) % int(node_bucket)
    pad_e = (-e) % int(edge_bucket)
    if pad_e and not pad_n:
        pad_n = 1  # a node to hold the padding edges (a whole bucket would cost 16 nodes' work)
    padded = dict(inputs)
    if pad_n:
        for key in ("node_types", "node_poses", "past_states", "rasters"):
            t = inputs[key]
            padded[key] = torch.cat([t, t.new_zeros((pad_n,) + tuple(t.shape[1:]))], dim=0)
        padded["node_types"][n:, 1] = 1.0  # a valid one-hot type (stop sign)
        if node_type_override is not None:
            node_type_override = torch.cat([node_type_override, node_type_override.new_full((pad_n,), -1)])
    if pad_e:
        loops = torch.full((2, pad_e), n, dtype=inputs["edge_index"].dtype)
        padded["edge_index"] = torch.cat([inputs["edge_index"], loops], dim=1)
        if edge_probs is not None:
            edge_probs = torch.cat([edge_probs, edge_probs.new_zeros((pad_e, edge_probs.shape[1]))], dim=0)
    dev = module_device(module) if device is None else torch.device(device)
    if dev.type != "cpu":
        padded = {k: v.to(dev) for k, v in padded.items()}
        edge_probs = None if edge_probs is None else edge_probs.to(dev)
        node_type_override = None if node_type_override is None else node_type_override.to(dev)
    with torch.no_grad():
        if overridden:
            out = module.decode(padded["node_types"], padded["node_poses"], padded["past_states"],
                                padded["rasters"], padded["edge_index"], edge_probs, node_type_override)
        else:
            out = module(**padded)
    if dev.type != "cpu":
        out = {k: v.cpu() for k, v in out.items()}
    if not pad_n and not pad_e:
        return out
    return {k: (v[:n] if k in ("traj", "light_logits") else v[:e] if k in ("edge_logits", "edge_probs") else v)
            for k, v in out.items()}
