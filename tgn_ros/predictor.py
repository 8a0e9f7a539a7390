"""ROS-free inference runner: pipeline -> model -> Predictions.

``Predictor`` is the path from inputs to ``Predictions`` of the node (``tgn_ros.ros``), replay
and ``tgn_ros.evaluation.runner``; ``run_model`` is the one call of a model (``forward``, or
``decode`` with overrides) for the Predictor, ``tgn evaluate`` and ``tgn_ros.whatif.counterfactual``.
The pipeline configuration comes from the model's metadata: the node rasterizes what the model
was trained on.

Every live tracked object gets paths: the model predicts the actors of its graph (the classes of
``GraphSpec.vehicle_classes``, the node's ``model_classes``); every other live track (other
classes, parked, without a current state, beyond ``max_actors``, dropped by the graph filters, or
whose model output was not finite) gets the map-based predictor's paths
(``tgn_ros.model.map_based``) in ``Predictions.map_based``.
"""
from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Union

import numpy as np
import torch

from .config import GraphSpec, PipelineConfig
from .interactions.interaction_decision import InteractionDecision
from .model.device import module_device
from .model.export import LoadedModel
from .model.cv_blend import CVBlend
from .model.kinematic_fallback import FallbackSpec, reason_names
from .model.map_based import MapBasedParams, MapBasedPredictor
from .model.onnx_runtime import OnnxModule
from .model.path_checks import checked_paths
from .model.postprocess import to_predictions
from .model.precision import set_map_encoder_precision
from .pipeline import ScenePipeline
from .predictions import ObjectPaths, Predictions, drop_non_finite
from .scene.driving_side import mirror_points, mirror_poses, resolve_driving_side
from .scene.map_format import MapData
from .tracking.history import HistoryBuffer
from .tracking.input_checks import InputBounds
from .types import SceneSnapshot


@dataclass
class ObjectStates:
    """Every live track at a build's stamp (``Predictor.build`` puts it in
    ``batch.meta["object_states"]``): the map-based predictor's input for the tracks the model
    does not predict.  B tracks: ``ids``, ``classes``; map frame: ``positions`` (B, 2),
    ``velocities`` (B, 2), ``yaws`` (B,), ``sizes`` (B, 2) (length, width), ``past`` (B, H - 1, 2)
    positions at stamp - (H - 1 - h) * dt, NaN where not observed.

    The snapshot's actors take their current grid state; a live track the snapshot leaves out
    (parked, no current state) takes its newest observation, moved on to the stamp at its velocity
    (the input's, else that of its two newest observations, 0 for a track flagged parked)."""

    ids: List[str]
    classes: List[str]
    positions: np.ndarray
    velocities: np.ndarray
    yaws: np.ndarray
    sizes: np.ndarray
    past: np.ndarray


def object_states(snap: SceneSnapshot, history: HistoryBuffer, stamp: float) -> ObjectStates:
    """``ObjectStates`` of every live track of ``history`` at ``stamp`` (``snap``: the snapshot
    read at that stamp, after the buffer's expiry)."""
    act = snap.actors
    ids, classes = list(act.track_ids), list(act.object_classes)
    h = act.positions.shape[1]
    pos, vel = act.positions[:, -1].copy(), act.velocities[:, -1].copy()
    yaws, sizes = act.yaw.copy(), act.sizes.copy()
    past = np.where(act.mask[:, :-1, None], act.positions[:, :-1], np.nan)
    missing = sorted(set(history.track_ids).difference(ids))
    if missing:
        win = history.recent(stamp)
        index = {t: i for i, t in enumerate(win.track_ids)}
        rows = np.array([index[t] for t in missing], np.int64)
        m = win.stamps.shape[1]
        p, t_new = win.positions[rows, -1], win.stamps[rows, -1]
        v = np.where(win.has_velocity[rows, -1, None], win.velocities[rows, -1], np.nan)
        if m >= 2:  # not given: from the two newest observations
            span = t_new - win.stamps[rows, -2]
            ok = (win.first[rows] <= m - 2) & (span > 1e-3)
            with np.errstate(divide="ignore", invalid="ignore"):
                est = (p - win.positions[rows, -2]) / span[:, None]
            v = np.where(np.isnan(v) & ok[:, None], est, v)
        v = np.where(np.isfinite(v), v, 0.0)
        v[win.parked_flags[rows]] = 0.0
        ids += missing
        classes += [win.object_classes[i] for i in rows]
        pos = np.concatenate([pos, p + v * np.maximum(stamp - t_new, 0.0)[:, None]])
        vel = np.concatenate([vel, v])
        yaws = np.concatenate([yaws, win.yaw[rows, -1]])
        sizes = np.concatenate([sizes, win.sizes[rows]])
        past = np.concatenate([past, np.full((len(rows), h - 1, 2), np.nan)])
    return ObjectStates(ids, classes, pos, vel, yaws, sizes, past)


@dataclass
class Cycle:
    """What ``Predictor.predict`` made of one batch: ``predictions`` (finite outputs only, with
    ``current_poses``), ``non_finite`` (``output.non_finite_<what>`` -> dropped count) and
    ``counts`` (those, ``output.fallback_<reason>`` and the map-based predictor's
    ``map_based.unknown_class`` (objects of a class it does not know: straight constant velocity)
    / ``map_based.no_path``: for the caller's diagnostics; the graph's drops are in
    ``Predictor.counters``)."""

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
    ``cv_blend``: True = blend the paths with constant velocity by the weights of the model's
    metadata (``tgn_ros.model.cv_blend``; a model without them is not blended); False = the model's
    paths; a ``CVBlend`` = those weights.
    ``driving_side``: auto (the map's), right or left; on a left-hand side the model sees the
    mirrored scene and its outputs are mirrored back (``tgn_ros.scene.driving_side``; the side in
    effect and why: ``driving_side``, ``mirror``, ``driving_side_note``).
    The map-based predictor of the tracks the model does not predict (module docstring) runs on
    the same map and time grid (``map_based_predictor``, built on first use).
    """

    def __init__(self, model: LoadedModel, map_data: MapData, fixed_frame: str = "map",
                 torch_threads: int = 1, graph_overrides: Optional[Dict[str, object]] = None,
                 history_overrides: Optional[Dict[str, object]] = None, node_bucket: int = 16,
                 edge_bucket: int = 128, map_encoder_precision: str = "float32",
                 fallback: FallbackSpec = FallbackSpec(), driving_side: str = "auto",
                 cv_blend: Union[bool, CVBlend] = True):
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
        self.driving_side, self.mirror, self.driving_side_note = resolve_driving_side(driving_side, map_data)
        self.pipeline = ScenePipeline(map_data, cfg, fixed_frame=fixed_frame, mirror=self.mirror)
        self.input_bounds: Optional[InputBounds] = None  # None: the pipeline's default bounds
        self._base_counters: Counter = Counter()  # counters of the pipelines replaced by reset
        self.fallback = fallback
        # the constant-velocity blend in effect (None: none)
        self.cv_blend: Optional[CVBlend] = (cv_blend if isinstance(cv_blend, CVBlend) else
                                            CVBlend.from_meta(model.meta) if cv_blend else None)
        # the calibrated interaction rule of the model's metadata (None: argmax labels)
        self.interaction_decision = InteractionDecision.from_meta(model.meta)
        # the inference backend in effect, and why (the node's start-up: tgn_ros.model.backend)
        self.backend_note = self.backend
        self._map_based: Optional[MapBasedPredictor] = None

    @property
    def map_based_predictor(self) -> MapBasedPredictor:
        """The map-based predictor on this map (``tgn_ros.model.map_based``; built on first use,
        ``load_map_based``)."""
        return self.load_map_based()

    def load_map_based(self) -> MapBasedPredictor:
        """The map-based predictor, built now unless it is already (the map's lane graph: the node
        builds it at start-up, not in its first cycle with an object to predict): the model's time
        grid (``history.dt``, ``history.horizon`` steps); vehicles are the default vehicle classes
        and the model's."""
        if self._map_based is None:
            h = self.config.history
            vehicles = tuple(dict.fromkeys(tuple(GraphSpec().vehicle_classes) + tuple(self.config.graph.vehicle_classes)))
            self._map_based = MapBasedPredictor(self.map, MapBasedParams(horizon=h.horizon * h.dt, dt=h.dt),
                                                vehicle_classes=vehicles)
        return self._map_based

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
        self.pipeline = ScenePipeline(self.map, self.config, fixed_frame=self.fixed_frame, ego_id=old.ego_id,
                                      mirror=self.mirror)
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
        ``meta["build_timings"]`` holds the seconds of its stages and ``meta["object_states"]``
        the ``ObjectStates`` of every live track (``predict`` gives those the model does not
        predict the map-based paths).

        This is the only step that reads the input buffers.
        """
        batch, snap = self.pipeline.build(stamp)
        t0 = time.perf_counter()
        batch.meta["object_states"] = object_states(snap, self.pipeline.history, stamp)
        batch.meta["build_timings"] = dict(self.pipeline.timings, object_states=time.perf_counter() - t0)
        self._base_counters.update({f"graph.{k}": int(v) for k, v in batch.meta.get("dropped", {}).items()})
        return batch, snap

    def step(self, stamp: float) -> "Cycle":
        """``build`` then ``predict`` at ``stamp`` (callers that feed inputs from the same thread)."""
        batch, _ = self.build(stamp)
        return self.predict(batch, stamp)

    def predict(self, batch, stamp: float) -> "Cycle":
        """``infer`` on a batch of ``build``, then the output checks: non-finite actors / edges /
        lights dropped (``drop_non_finite``), everything counted (``Cycle.counts``); then the
        map-based paths of every live track of ``batch.meta["object_states"]`` that is not
        among the model's actors left (``with_map_based``; a batch without it: none)."""
        pred = self.infer(batch, stamp, batch.meta.get("build_timings"))
        counts = Counter(f"output.fallback_{r}" for r in pred.fallback if r)
        pred, non_finite = drop_non_finite(pred)
        counts.update(non_finite)
        states = batch.meta.get("object_states")
        if states is not None:
            t0 = time.perf_counter()
            pred = self.with_map_based(pred, states, counts)
            pred.timings["map_based"] = time.perf_counter() - t0
        return Cycle(pred, non_finite, dict(counts))

    def with_map_based(self, pred: Predictions, states: ObjectStates, counts: Counter) -> Predictions:
        """``pred`` with its actors' classes (``Predictions.classes``) and, in ``pred.map_based``,
        the map-based paths of the tracks of ``states`` that are not among its actors (in the
        order of ``states``): finite paths only, most likely first, confidences summing to 1.
        ``counts`` gets ``map_based.unknown_class`` (a class the map-based predictor does not
        know: straight constant velocity) and ``map_based.no_path`` (no finite path: left out)."""
        row = {tid: i for i, tid in enumerate(states.ids)}
        pred.classes = [states.classes[row[a]] if a in row else "" for a in pred.actor_ids]
        covered = set(pred.actor_ids)
        rest = np.array([i for i, tid in enumerate(states.ids) if tid not in covered], np.int64)
        if not len(rest):
            return pred
        classes = [states.classes[i] for i in rest]
        res = self.map_based_predictor.predict(states.positions[rest], states.velocities[rest], states.yaws[rest],
                                               classes, states.past[rest], past_dt=self.config.history.dt)
        keep, paths, confs = [], [], []
        for k, (p, c) in enumerate(zip(res.paths, res.confidences)):
            p, c = np.asarray(p, np.float64), np.asarray(c, np.float64)
            ok = np.isfinite(p).all(axis=(1, 2)) & np.isfinite(c) & (c >= 0) if len(c) else np.zeros(0, bool)
            if not ok.any() or not c[ok].sum() > 0:
                counts["map_based.no_path"] += 1
                continue
            p, c = p[ok], c[ok] / c[ok].sum()
            order = np.argsort(-c, kind="stable")
            keep.append(k)
            paths.append(p[order])
            confs.append(c[order])
        unknown = sum(1 for r in res.rule if r == "unknown_class")
        if unknown:
            counts["map_based.unknown_class"] += unknown
        rows = rest[keep]
        pose = np.concatenate([states.positions[rows], states.yaws[rows, None]], axis=1)
        pred.map_based = ObjectPaths([states.ids[i] for i in rows], [states.classes[i] for i in rows], pose,
                                     states.sizes[rows].astype(np.float64), paths, confs,
                                     [res.rule[k] for k in keep])
        return pred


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
        outputs, reason = checked_paths(outputs, batch.past_states, batch.rasters, batch.is_actor,
                                        batch.edge_index, self.config.history.dt, self.fallback, self.cv_blend)
        pred = to_predictions(batch, outputs, frame_id=self.fixed_frame, dt=self.config.history.dt)[0]
        if reason.any():
            pred.fallback = reason_names(reason[np.asarray(batch.is_actor, bool)])
        rows = {nid: r for r, nid in enumerate(batch.node_ids)}
        if all(a in rows for a in pred.actor_ids):  # the actors' poses and sizes now (the interaction rule's)
            r = [rows[a] for a in pred.actor_ids]
            pred.current_poses = np.asarray(batch.node_poses, np.float64)[r, :3]
            if batch.actor_sizes is not None:
                pred.actor_sizes = np.asarray(batch.actor_sizes, np.float64)[r]
        to_map_frame(pred, batch)
        pred.interaction_decision = self.interaction_decision
        t2 = time.perf_counter()
        timings.update(inference=t1 - t0, postprocess=t2 - t1)
        pred.timings = timings
        return pred

    def run_model(self, inputs: Dict[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
        """``run_model`` (module function) with this Predictor's model and node / edge buckets."""
        return run_model(self.model, inputs, node_bucket=self.node_bucket, edge_bucket=self.edge_bucket,
                         device=self.device)


def to_map_frame(pred: Predictions, batch) -> Predictions:
    """``pred`` (the model's outputs on ``batch``) in the real map frame, changed in place: when the
    batch is of the mirrored scene (``batch.meta["mirrored"]``, a left-hand map:
    ``tgn_ros.scene.driving_side``) its positions (A, T, 2), velocities (A, T, 2), modes
    (A, K, T, 2) and current poses (A, 3) are mirrored back; otherwise nothing changes."""
    if batch.meta.get("mirrored"):
        pred.positions, pred.velocities = mirror_points(pred.positions), mirror_points(pred.velocities)
        if pred.mode_positions is not None:
            pred.mode_positions = mirror_points(pred.mode_positions)
        pred.current_poses = None if pred.current_poses is None else mirror_poses(pred.current_poses)
    return pred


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
    ``light_logits`` (N, 3), ``edge_logits`` / ``edge_probs`` (E, 3), and from a K-mode model
    ``mode_traj`` (N, K, T, 4) / ``mode_logits`` (N, K) (``tgn_ros.model.tgn``).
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
    return {k: (v[:n] if k in NODE_OUTPUTS else v[:e] if k in ("edge_logits", "edge_probs") else v)
            for k, v in out.items()}


NODE_OUTPUTS = ("traj", "light_logits", "mode_traj", "mode_logits", "base_traj")  # the model outputs with a row per node
