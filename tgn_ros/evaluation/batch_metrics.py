"""Metrics of a model's outputs on dataset batches (``GraphBatch`` with labels): the accumulator
``tgn evaluate`` and ``tgn calibrate`` fill.

Per batch (``Accumulator.add``): displacement errors of the actors with a full 6 s future, in the
map frame (predictions through ``to_predictions``, the step the node publishes; true futures
turned from the node frames), on all of them and on the paper's "target" subset (future mean
speed differs from past mean speed by >= ``TARGET_SPEED_CHANGE``), with their collision flags;
the model's interaction decision on the labelled edges (plus labelled pairs outside its graph,
counted as predicted IGNORING); the inferred states of lights hidden in the input.
``Accumulator.result`` turns the sums into ADE / FDE / collision rate by subset, the same by speed
band with the along- and cross-track error at 6 s (``tgn_ros.evaluation.speed_bands``; the speed at
t is the input's current velocity, the one the constant-velocity model extrapolates) and
classification reports (``tgn_ros.metrics``).

Every model also gets the metrics of several futures (``tgn_ros.evaluation.multimodal``:
minADE_K / minFDE_K, miss rate, brier-minFDE, Autoware's path deviation; ``result()["all"]
["multimodal"]``): a K-mode model's modes (``out["mode_traj"]`` / ``out["mode_probs"]``, sorted:
``tgn_ros.model.postprocess.sorted_modes``), any other its one path (K = 1).

The map-based baseline (``tgn_ros.evaluation.map_baseline``) on the same actors:
``map_based_positions`` gives its paths from the batch's inputs (current pose and velocity, the
observed past positions, one ``MapBasedPredictor`` per scene of its map) and
``Accumulator.add_positions`` scores them: the most likely path as any model's, the best of paths
(``paths=``) as minADE / minFDE without a collision rate (and with ``confidences=`` the metrics of
several futures on every path).
"""
from __future__ import annotations

import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..geometry import node_to_map_points, node_to_map_vectors
from ..interactions.interaction_decision import (MODES_RULE, InteractionDecision, decide, decide_scored,
                                                 element_pair_mask, pair_margins)
from ..interactions.path_interactions import PathInputs
from ..metrics import classification_report, collision_flags
from ..model.map_based import MapBasedPredictor
from ..model.postprocess import to_predictions
from ..types import INTERACTION_NAMES, LIGHT_CLASS_NAMES
from .map_baseline import map_based_paths
from .multimodal import multimodal_summary
from .speed_bands import band_metrics, best_path_errors, error_summary, sample_errors

TARGET_SPEED_CHANGE = 5.0  # m/s, the paper's "target" subset
_UNGATED_MODES = InteractionDecision(rule=MODES_RULE)  # the candidates ``collect_margins`` keeps


def speed_stats(batch, rows: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Past / future mean speeds (m/s) of ``rows`` (observed past states, labelled future)."""
    past = batch.past_states[rows]
    pm = past[:, :, 4] > 0
    ps = np.linalg.norm(past[:, :, 2:4], axis=-1)
    fut = batch.future[rows]
    fm = batch.future_mask[rows]
    fs = np.linalg.norm(fut[:, :, 2:4], axis=-1)
    p = (ps * pm).sum(1) / np.maximum(pm.sum(1), 1)
    f = (fs * fm).sum(1) / np.maximum(fm.sum(1), 1)
    return p, f


def batch_edge_labels(batch, out: Dict[str, np.ndarray], decision: Optional[InteractionDecision],
                      dt: float, positions: Optional[np.ndarray] = None,
                      modes: Optional[Tuple[np.ndarray, np.ndarray]] = None) -> np.ndarray:
    """(E,) the model's interaction decision on every edge of ``batch`` from its outputs ``out``
    (``edge_probs``, and ``traj`` / ``mode_traj`` with steps of ``dt`` s for the rules that read
    the paths): ``decision``'s rule (actor -> actor edges; edges with an element IGNORING), or the
    argmax without one.  ``positions`` / ``modes``: ``predicted_map_positions(batch, out)`` /
    ``predicted_map_modes(batch, out)`` when the caller has them."""
    ei = np.asarray(batch.edge_index, np.int64)
    actor_edge = batch.is_actor[ei[0]] & batch.is_actor[ei[1]] if ei.shape[1] else np.zeros((0,), bool)
    paths = None
    if decision is not None and decision.needs_paths:
        paths = batch_path_inputs(batch, out, dt, positions, modes if decision.needs_modes else None)
    pairs = batch_element_pairs(batch) if decision is not None and decision.element_pairs else None
    return decide(ei[0], ei[1], out["edge_probs"], decision, actor_edge, paths, pairs)


def batch_element_pairs(batch) -> np.ndarray:
    """(E,) bool ``element_pair_mask`` of ``batch``'s edges (node indices as codes)."""
    ei = np.asarray(batch.edge_index, np.int64)
    return element_pair_mask(ei[0], ei[1], ~np.asarray(batch.is_actor, bool))


def batch_path_inputs(batch, out: Dict[str, np.ndarray], dt: float, positions: Optional[np.ndarray] = None,
                      modes: Optional[Tuple[np.ndarray, np.ndarray]] = None) -> PathInputs:
    """The ``PathInputs`` of ``batch``'s edges (endpoints as actor rows, -1 for elements): the
    predicted map-frame paths, and ``modes`` (``predicted_map_modes``, rows of every node) when given."""
    ei = np.asarray(batch.edge_index, np.int64)
    act = np.flatnonzero(batch.is_actor)
    row = np.full(batch.num_nodes, -1, np.int64)
    row[act] = np.arange(len(act))
    pos = predicted_map_positions(batch, out) if positions is None else positions
    return PathInputs(row[ei[0]], row[ei[1]], np.asarray(batch.node_poses, np.float64)[act], pos[act],
                      None if batch.actor_sizes is None else batch.actor_sizes[act], dt,
                      None if modes is None else modes[0][act], None if modes is None else modes[1][act])


def predicted_map_positions(batch, out: Dict[str, np.ndarray]) -> np.ndarray:
    """(N, T, 2) float64 map-frame predicted positions of the actor rows of ``batch`` (zeros on
    element rows), from ``to_predictions`` (the model-output-to-map step the node publishes)."""
    traj = np.asarray(out["traj"])
    pos = np.zeros((batch.num_nodes, traj.shape[1], 2), np.float64)
    scene = np.asarray(batch.node_scene, np.int64)
    is_actor = np.asarray(batch.is_actor, bool)
    for s, p in enumerate(to_predictions(batch, out)):
        pos[np.flatnonzero((scene == s) & is_actor)] = p.positions
    return pos


def predicted_map_modes(batch, out: Dict[str, np.ndarray]) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """(paths (N, K, T, 2) float64 map frame, confidences (N, K)) of the actor rows of ``batch``
    (zeros on element rows) from a K-mode model's sorted outputs (``mode_traj`` / ``mode_probs``)
    through ``to_predictions``; None for outputs without them."""
    if "mode_probs" not in out:
        return None
    probs = np.asarray(out["mode_probs"], np.float64)
    n, k = probs.shape
    paths = np.zeros((n, k, np.asarray(out["traj"]).shape[1], 2))
    conf = np.zeros((n, k))
    scene = np.asarray(batch.node_scene, np.int64)
    is_actor = np.asarray(batch.is_actor, bool)
    for s, p in enumerate(to_predictions(batch, out)):
        rows = np.flatnonzero((scene == s) & is_actor)
        if p.mode_positions is None:  # K = 1 modes: the one path
            paths[rows, 0], conf[rows, 0] = p.positions, 1.0
        else:
            paths[rows], conf[rows] = p.mode_positions, p.mode_probs
    return paths, conf


class Accumulator:
    """Running sums of one model's metrics over the test scenes.

    ``decision``: the model's calibrated interaction rule (None = argmax).  ``collect_margins``:
    also keep, per labelled actor -> actor edge, the pair margin and direction of
    ``tgn_ros.interactions.interaction_decision.pair_margins`` with its label (``margins``, ``directions``,
    ``margin_labels``), the argmax of its probabilities (``argmax_pred``), ``decision``'s labels
    (``margin_decided``), the ``predicted_modes`` rule's candidates and confidence (``mode_candidates``,
    ``mode_confidence``), whether both vehicles have an element neighbour (``element_pairs``) and the
    labelled pairs outside the graph (``missed`` (3,)), for fitting a rule.
    ``dt``: seconds between the predicted steps (the ``predicted_paths`` rule reads them).
    """

    def __init__(self, horizon: int, decision: Optional[InteractionDecision] = None,
                 collect_margins: bool = False, dt: float = 0.5):
        self.err = {"all": [], "target": []}
        self.along = {"all": [], "target": []}  # per sample, at the last step (speed_bands.sample_errors)
        self.cross = {"all": [], "target": []}
        self.final = {"all": [], "target": []}  # per sample, the error at the last step (best of paths: minFDE)
        self.speed = {"all": [], "target": []}  # |current input velocity| (m/s)
        self.collided = {"all": 0, "target": 0}
        self.counted = {"all": 0, "target": 0}
        self.inter_true: List[np.ndarray] = []
        self.inter_pred: List[np.ndarray] = []
        self.light_true: List[np.ndarray] = []
        self.light_pred: List[np.ndarray] = []
        self.horizon = horizon
        self.dt = dt
        self.decision = decision
        self.collect_margins = collect_margins
        self.margins: List[np.ndarray] = []
        self.directions: List[np.ndarray] = []
        self.margin_labels: List[np.ndarray] = []
        self.argmax_pred: List[np.ndarray] = []
        self.margin_decided: List[np.ndarray] = []  # ``decision``'s labels of the same edges as ``margins``
        self.mode_candidates: List[np.ndarray] = []  # the ungated ``predicted_modes`` labels of the same edges
        self.mode_confidence: List[np.ndarray] = []  # and their confidence
        self.element_pairs: List[np.ndarray] = []  # ``element_pair_mask`` of the same edges
        self.missed = np.zeros(3, np.int64)
        # per actor with a full future: paths (K, T, 2), confidences (K,), true future, speed at t
        self.mm: List[Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []

    def add(self, batch, out: Dict[str, np.ndarray], has_interactions: bool, has_lights: bool,
            dropped_edge_labels: Optional[np.ndarray] = None) -> None:
        """``dropped_edge_labels`` (3,): labelled actor pairs the model's edge limits left out of its
        graph; they count as predicted IGNORING, so models on different graphs compare fairly."""
        positions = predicted_map_positions(batch, out)  # (N, T, 2)
        modes = predicted_map_modes(batch, out)
        self.add_positions(batch, positions, confidences=None if modes is None else modes[1],
                           mode_paths=None if modes is None else modes[0])
        if has_interactions and batch.num_edges:
            keep = batch.edge_labels >= 0
            self.inter_true.append(batch.edge_labels[keep])
            decided = batch_edge_labels(batch, out, self.decision, self.dt, positions, modes)[keep]
            self.inter_pred.append(decided)
            if self.collect_margins:
                self.margin_decided.append(decided)
                ei = np.asarray(batch.edge_index, np.int64)
                scored = decide_scored(ei[0], ei[1], out["edge_probs"], _UNGATED_MODES,
                                       batch.is_actor[ei[0]] & batch.is_actor[ei[1]],
                                       batch_path_inputs(batch, out, self.dt, positions, modes))
                self.mode_candidates.append(scored.candidates[keep])
                self.mode_confidence.append(scored.confidence[keep])
                self.element_pairs.append(batch_element_pairs(batch)[keep])
                margin, direction = pair_margins(ei[0], ei[1], out["edge_probs"],
                                                 batch.is_actor[ei[0]] & batch.is_actor[ei[1]])
                self.margins.append(margin[keep])
                self.directions.append(direction[keep])
                self.margin_labels.append(batch.edge_labels[keep])
                self.argmax_pred.append(np.argmax(out["edge_probs"][keep], axis=1).astype(np.int64))
        if has_interactions and dropped_edge_labels is not None and np.sum(dropped_edge_labels):
            missed = np.repeat(np.arange(3), np.asarray(dropped_edge_labels, np.int64))
            self.inter_true.append(missed)
            self.inter_pred.append(np.zeros_like(missed))
            self.missed += np.bincount(missed, minlength=3)[:3]
        if has_lights:
            keep = batch.light_hidden & (batch.light_labels >= 0)
            self.light_true.append(batch.light_labels[keep])
            self.light_pred.append(np.argmax(out["light_logits"][keep], axis=1))

    def add_positions(self, batch, positions: np.ndarray, paths: Optional[np.ndarray] = None,
                      confidences: Optional[np.ndarray] = None, mode_paths: Optional[np.ndarray] = None) -> None:
        """The trajectory part of ``add``: ``positions`` (N, T, 2) map-frame predictions of the
        actor rows of ``batch``; with ``paths`` (N, K, T, 2) (NaN-padded) the best of those paths
        instead (minADE / minFDE, ``speed_bands.best_path_errors``; no collision rate).  The metrics
        of several futures read ``mode_paths`` (N, K, T, 2), else ``paths``, else ``positions``
        (K = 1), with ``confidences`` (N, K) (default 1 for K = 1, else equal)."""
        act = np.flatnonzero(batch.is_actor)
        if not len(act):
            return
        poses = batch.node_poses[act].astype(np.float64)
        gt = node_to_map_points(batch.future[act, :, :2].astype(np.float64), poses[:, :2], poses[:, 2])
        full = batch.future_mask[act].all(axis=1)
        pspeed, fspeed = speed_stats(batch, act)
        target = full & (np.abs(fspeed - pspeed) >= TARGET_SPEED_CHANGE)
        if paths is None:
            pred = positions[act]
            err, along, cross = sample_errors(pred, gt, poses[:, 2])  # (A, T), (A,), (A,)
            final = err[:, -1]
            sizes = batch.actor_sizes[act].astype(np.float64)
            collided = collision_flags(pred, sizes, batch.node_scene[act], yaw0=poses[:, 2]) if full.any() else None
        else:
            err, along, cross, final = best_path_errors(paths[act], gt, poses[:, 2])
            collided = None
        speed = np.linalg.norm(batch.past_states[act, -1, 2:4].astype(np.float64), axis=-1)
        several = mode_paths if mode_paths is not None else paths
        several = positions[:, None] if several is None else several
        conf = confidences if confidences is not None else np.full(several.shape[:2], 1.0 / several.shape[1])
        if full.any():
            self.mm.append((several[act][full], conf[act][full], gt[full], speed[full]))
        for key, sel in (("all", full), ("target", target)):
            if sel.any():
                self.err[key].append(err[sel])
                self.along[key].append(along[sel])
                self.cross[key].append(cross[sel])
                self.final[key].append(final[sel])
                self.speed[key].append(speed[sel])
                if collided is not None:
                    self.collided[key] += int(collided[sel].sum())
                    self.counted[key] += int(sel.sum())

    def result(self) -> Dict[str, object]:
        r: Dict[str, object] = {}
        for key in ("all", "target"):
            e = np.concatenate(self.err[key]) if self.err[key] else np.zeros((0, self.horizon))
            cat = lambda parts: np.concatenate(parts) if parts else np.zeros((0,))
            along, cross, speed = cat(self.along[key]), cat(self.cross[key]), cat(self.speed[key])
            final = cat(self.final[key])
            summary = error_summary(e, along, cross, final=final)
            r[key] = {"ade": float(e.mean()) if len(e) else math.nan,
                      "fde": float(final.mean()) if len(e) else math.nan,
                      "cr": self.collided[key] / self.counted[key] if self.counted[key] else math.nan,
                      "count": int(len(e)),
                      "ade_by_horizon": e.mean(0).tolist() if len(e) else [],
                      **{k: summary[k] for k in ("along", "along_abs", "cross", "cross_abs")},
                      "bands": {band: rows["model"] for band, rows in band_metrics({"model": (e, along, cross, final)},
                                                                                     speed).items()}}
        if self.mm:
            k = max(p.shape[1] for p, _, _, _ in self.mm)
            pad = lambda x, fill: np.concatenate([x, np.full((x.shape[0], k - x.shape[1]) + x.shape[2:], fill)], axis=1)
            r["all"]["multimodal"] = multimodal_summary(
                np.concatenate([pad(p, np.nan) for p, _, _, _ in self.mm]),
                np.concatenate([pad(c, 0.0) for _, c, _, _ in self.mm]),
                np.concatenate([g for _, _, g, _ in self.mm]), np.concatenate([v for _, _, _, v in self.mm]), self.dt)
        if self.inter_true:
            r["interactions"] = classification_report(np.concatenate(self.inter_true),
                                                      np.concatenate(self.inter_pred), INTERACTION_NAMES)
        if self.light_true:
            r["hidden_lights"] = classification_report(np.concatenate(self.light_true),
                                                       np.concatenate(self.light_pred), LIGHT_CLASS_NAMES)
        return r


def map_based_positions(batch, predictors: Sequence[Optional[MapBasedPredictor]], dt: float
                        ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The map-based baseline on the actor rows of ``batch``: (most likely (N, T, 2), paths
    (N, K, T, 2) NaN-padded, most likely first, their confidences (N, K), 0 on the padding), map frame; NaN on element rows and in scenes whose
    ``predictors`` entry (one per scene of the batch) is None.  Inputs: each actor's current pose
    (position, yaw), its current input velocity (the one constant velocity extrapolates) and its
    observed past positions (``past_states`` rows 0-3, t - 2 s ... t - dt, NaN where not observed);
    class ``vehicle`` (dataset batches carry no class: their actors are vehicles)."""
    n = batch.num_nodes
    steps = next((p.params.steps for p in predictors if p is not None), 0)
    parts = []
    for scene, pred in enumerate(predictors):
        rows = np.flatnonzero(np.asarray(batch.is_actor, bool) & (np.asarray(batch.node_scene) == scene))
        if pred is None or not len(rows):
            continue
        poses = np.asarray(batch.node_poses, np.float64)[rows]
        past = np.asarray(batch.past_states, np.float64)[rows]
        before = node_to_map_points(past[:, :-1, :2], poses[:, :2], poses[:, 2])  # (A, 4, 2)
        before = np.where(past[:, :-1, 4:5] > 0, before, np.nan)
        v = node_to_map_vectors(past[:, -1, 2:4], poses[:, 2])
        ml, paths, conf = map_based_paths(pred, poses[:, :2], poses[:, :2] - dt * v, before, poses[:, 2],
                                          ["vehicle"] * len(rows), dt)
        parts.append((rows, ml, paths, conf))
    k = max([1] + [p.shape[1] for _, _, p, _ in parts])
    most = np.full((n, steps, 2), np.nan)
    paths = np.full((n, k, steps, 2), np.nan)
    confidences = np.zeros((n, k))
    for rows, ml, p, c in parts:
        most[rows] = ml
        paths[rows, :p.shape[1]] = p
        confidences[rows, :c.shape[1]] = c
    return most, paths, confidences
