"""Predictions: the model's outputs for one scene, in the map frame, keyed by ids (no ROS types).

Produced by ``tgn_ros.model.postprocess.to_predictions`` (model outputs -> Predictions) and
consumed by ``msg_adapters`` encoders (node outputs, replay bags) and by metrics.

Shapes (A actors, T horizon steps = 12, E edges, L light nodes):

* ``actor_ids``        list of A track ids
* ``positions``        (A, T, 2) float64 predicted map-frame positions at stamp + (k+1) * dt
* ``velocities``       (A, T, 2) float64 predicted map-frame velocities
* ``edge_src`` / ``edge_dst``  lists of E node ids (track id, or ``"element:<id>"``)
* ``edge_probs``       (E, 3) float64 IGNORING / GOING / YIELDING probabilities
* ``light_ids``        list of L map light ids present in the graph
* ``light_probs``      (L, 3) float64 RED / YELLOW / GREEN probabilities
* ``light_input``      list of L ``LightState`` seen in the input (UNKNOWN when hidden/stale)
* ``timings``          stage -> seconds, filled by whoever runs the pipeline
* ``fallback``         per actor "" (the model's prediction), or why the path is the kinematic
                       fallback instead ("implausible", "off_map"; ``tgn_ros.model.kinematic_fallback``);
                       empty when no fallback was applied
* ``current_poses``    (A, 3) float64 map-frame x, y, yaw of every actor at ``stamp`` (the graph's
                       node poses; set by the ``Predictor``), or None
* ``actor_sizes``      (A, 2) float64 (length, width) of every actor (set by the ``Predictor``), or None
* ``interaction_decision``  the model's calibrated ``InteractionDecision`` (``tgn_ros.interactions.interaction_decision``)
                       or None; ``edge_labels`` uses it (the ``Predictor`` sets it from the model's metadata)
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .interactions.interaction_decision import InteractionDecision, decide
from .interactions.path_interactions import PathInputs
from .types import LightState

ELEMENT_PREFIX = "element:"  # node id prefix of traffic elements (``GraphBatch.node_ids``)


def _codes(edge_src: Sequence, edge_dst: Sequence) -> Tuple[np.ndarray, np.ndarray, List[str]]:
    """(src (E,) int64, dst (E,) int64, keys): code k = the rank of ``str(id)`` among the sorted
    distinct ids ``keys``."""
    src = list(map(str, edge_src))
    dst = list(map(str, edge_dst))
    keys = sorted(set(src).union(dst))
    code = {k: i for i, k in enumerate(keys)}
    s = np.fromiter(map(code.__getitem__, src), np.int64, len(src))
    d = np.fromiter(map(code.__getitem__, dst), np.int64, len(dst))
    return s, d, keys


def endpoint_codes(edge_src: Sequence, edge_dst: Sequence) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edge endpoints as integer codes: ``(src (E,) int64, dst (E,) int64, is_element (K,) bool)``,
    code k = the rank of the node id ``str(id)`` among the K distinct ids in sorted order (the
    codes of ``np.unique`` over the ids as strings, so the pair rule's order is that of the ids),
    ``is_element[k]``: id k is a traffic element (``ELEMENT_PREFIX``)."""
    s, d, keys = _codes(edge_src, edge_dst)
    is_element = np.fromiter((k.startswith(ELEMENT_PREFIX) for k in keys), bool, len(keys))
    return s, d, is_element


@dataclass
class Predictions:
    stamp: float
    frame_id: str
    dt: float
    actor_ids: List[str]
    positions: np.ndarray
    velocities: np.ndarray
    edge_src: List[str]
    edge_dst: List[str]
    edge_probs: np.ndarray
    light_ids: List[int]
    light_probs: np.ndarray
    light_input: List[LightState]
    timings: Dict[str, float] = field(default_factory=dict)
    fallback: List[str] = field(default_factory=list)
    interaction_decision: Optional[InteractionDecision] = None
    current_poses: Optional[np.ndarray] = None
    actor_sizes: Optional[np.ndarray] = None
    # (edge_src, edge_dst, edge_probs, interaction_decision, positions, current_poses, actor_sizes,
    # labels) of the last edge_labels
    _labels: Optional[tuple] = field(default=None, init=False, repr=False, compare=False)

    @property
    def edge_labels(self) -> np.ndarray:
        """(E,) int64 ``Interaction`` per edge (read-only): the argmax of ``edge_probs`` without a
        calibrated rule; with one, its labels (``tgn_ros.interactions.interaction_decision``: one decision per
        actor pair, the two directions each other's converse, edges with a traffic element
        IGNORING).  The ``predicted_paths`` rule reads ``positions``, ``current_poses`` and
        ``actor_sizes``; ValueError when ``current_poses`` is None.

        Computed once for the objects ``edge_src``, ``edge_dst``, ``edge_probs``,
        ``interaction_decision``, ``positions``, ``current_poses`` and ``actor_sizes`` hold (the
        outputs read it several times a cycle): assigning any of them a new object computes it
        again; changing an array in place does not."""
        inputs = (self.edge_src, self.edge_dst, self.edge_probs, self.interaction_decision, self.positions,
                  self.current_poses, self.actor_sizes)
        cached = self._labels
        if cached is not None and all(a is b for a, b in zip(cached[:-1], inputs)):
            return cached[-1]
        decision = self.interaction_decision
        if decision is None:
            labels = np.argmax(self.edge_probs, axis=1) if len(self.edge_probs) else np.zeros((0,), np.int64)
        elif decision.needs_paths:
            labels = decide(None, None, self.edge_probs, decision, paths=self._path_inputs())
        else:
            src, dst, is_element = endpoint_codes(self.edge_src, self.edge_dst)
            labels = decide(src, dst, self.edge_probs, decision, ~(is_element[src] | is_element[dst]))
        labels = np.asarray(labels, np.int64)
        labels.setflags(write=False)
        self._labels = inputs + (labels,)
        return labels

    def _path_inputs(self) -> PathInputs:
        """The ``predicted_paths`` rule's inputs: edge endpoints as rows of ``actor_ids`` (-1 for
        traffic elements and ids that are not actors)."""
        if self.current_poses is None:
            raise ValueError("Predictions: the predicted_paths interaction rule needs current_poses")
        src, dst, keys = _codes(self.edge_src, self.edge_dst)
        row = {str(a): k for k, a in enumerate(self.actor_ids)}
        key_row = np.array([row.get(k, -1) for k in keys], np.int64)
        return PathInputs(key_row[src], key_row[dst], self.current_poses, self.positions, self.actor_sizes, self.dt)

    @property
    def light_states(self) -> List[LightState]:
        """Inferred state per light: the input state when known, else the head's argmax."""
        out = []
        for inp, p in zip(self.light_input, self.light_probs):
            out.append(inp if inp != LightState.UNKNOWN else LightState(int(np.argmax(p))))
        return out

    @property
    def light_inferred(self) -> List[bool]:
        """True for lights whose state was unknown in the input (their state is the model's)."""
        return [s == LightState.UNKNOWN for s in self.light_input]

    @classmethod
    def empty(cls, stamp: float, frame_id: str = "map", dt: float = 0.5, horizon: int = 12) -> "Predictions":
        return cls(stamp, frame_id, dt, [], np.zeros((0, horizon, 2)), np.zeros((0, horizon, 2)),
                   [], [], np.zeros((0, 3)), [], np.zeros((0, 3)), [])


def drop_non_finite(pred: Predictions):
    """``pred`` without what holds NaN/inf: actors whose positions or velocities (A, T, 2) are not
    all finite (and their edges), edges whose probabilities (E, 3) are not, lights whose
    probabilities (L, 3) are not.  Returns ``(predictions, {"output.non_finite_<what>": n})``."""
    ok_a = (np.isfinite(pred.positions).all(axis=(1, 2)) & np.isfinite(pred.velocities).all(axis=(1, 2))
            if len(pred.actor_ids) else np.ones((0,), bool))
    ok_e = np.isfinite(pred.edge_probs).all(axis=1) if len(pred.edge_src) else np.ones((0,), bool)
    ok_l = np.isfinite(pred.light_probs).all(axis=1) if len(pred.light_ids) else np.ones((0,), bool)
    if ok_a.all() and ok_e.all() and ok_l.all():
        return pred, {}
    gone = {a for a, ok in zip(pred.actor_ids, ok_a) if not ok}
    ok_e = ok_e & np.array([s not in gone and d not in gone for s, d in zip(pred.edge_src, pred.edge_dst)], bool)
    drops = {"output.non_finite_actor": int((~ok_a).sum()), "output.non_finite_edge": int((~ok_e).sum()),
             "output.non_finite_light": int((~ok_l).sum())}
    ia, ie, il = np.flatnonzero(ok_a), np.flatnonzero(ok_e), np.flatnonzero(ok_l)
    pred = dataclasses.replace(
        pred, actor_ids=[pred.actor_ids[i] for i in ia], positions=pred.positions[ia],
        velocities=pred.velocities[ia], edge_src=[pred.edge_src[i] for i in ie],
        edge_dst=[pred.edge_dst[i] for i in ie], edge_probs=pred.edge_probs[ie],
        light_ids=[pred.light_ids[i] for i in il], light_probs=pred.light_probs[il],
        light_input=[pred.light_input[i] for i in il],
        fallback=[pred.fallback[i] for i in ia] if pred.fallback else [],
        current_poses=pred.current_poses[ia] if pred.current_poses is not None else None,
        actor_sizes=pred.actor_sizes[ia] if pred.actor_sizes is not None else None)
    return pred, {k: v for k, v in drops.items() if v}
