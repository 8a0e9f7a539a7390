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
* ``classes``          per actor its object class (empty: not known)
* ``sources``          per actor who made its paths: ``MODEL`` or ``MAP_BASED`` (empty: every actor ``MODEL``)
* ``path_sets``        actor id -> (paths (K, T, 2), confidences (K,)): the actors with several paths
                       (or a confidence of their own), most likely first, confidences summing to 1;
                       ``positions`` holds the first; an actor not in it has the one path ``positions[a]``
* ``mode_positions``   (A, K, T, 2) float64 map-frame positions of every mode of a K-mode model's
                       actors (K > 1), most likely first, ``positions`` = mode 0; None for a
                       single-path model (its one path is ``positions``)
* ``mode_probs``       (A, K) float64 the modes' probabilities, descending, each row summing to 1;
                       a mode of probability 0 is no path (an actor the kinematic fallback
                       replaced has one: ``tgn_ros.model.kinematic_fallback``); None with ``mode_positions``
* ``map_based``        ``ObjectPaths``: the live tracked objects the model does not predict (other
                       classes, parked, beyond ``max_actors``, dropped by the graph filters or for a
                       non-finite output), with the map-based predictor's paths (``Predictor.predict``)

The actors (``actor_ids``, ``positions``, ...) are the model's; the metrics read them (``paths_of``:
an actor's paths and confidences, whichever holds them).  The outputs read ``every_object()``:
the actors followed by the ``map_based`` objects as actors of source ``MAP_BASED`` (their most
likely path in ``positions``, all of them in ``path_sets``), the modes of a K-mode model's actors
in ``path_sets`` too.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .interactions.interaction_decision import InteractionDecision, ScoredLabels, decide_scored, element_pair_mask
from .interactions.path_interactions import PathInputs
from .types import LightState

ELEMENT_PREFIX = "element:"  # node id prefix of traffic elements (``GraphBatch.node_ids``)
MODEL, MAP_BASED = "model", "map_based"  # the sources of an object's paths
SOURCES = (MODEL, MAP_BASED)


@dataclass
class ObjectPaths:
    """Paths of B tracked objects from the map-based predictor (``tgn_ros.model.map_based``).

    * ``ids``, ``classes``: B track ids and object classes
    * ``current_poses``: (B, 3) float64 map-frame x, y, yaw at the prediction stamp
    * ``sizes``: (B, 2) float64 (length, width)
    * ``paths``: B arrays (K_b, T, 2) float64, map-frame positions at stamp + (k+1) * dt, K_b >= 1,
      finite, most likely first
    * ``confidences``: B arrays (K_b,) float64 summing to 1, in descending order
    * ``rules``: B names of the map-based rule that made them (``tgn_ros.model.map_based.RULES``)
    """

    ids: List[str]
    classes: List[str]
    current_poses: np.ndarray
    sizes: np.ndarray
    paths: List[np.ndarray]
    confidences: List[np.ndarray]
    rules: List[str]

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def empty(cls) -> "ObjectPaths":
        return cls([], [], np.zeros((0, 3)), np.zeros((0, 2)), [], [], [])

    def most_likely(self, horizon: int) -> np.ndarray:
        """(B, T, 2): each object's first (most likely) path."""
        if not self.ids:
            return np.zeros((0, horizon, 2))
        return np.stack([np.asarray(p, np.float64)[0] for p in self.paths])

    def select(self, keep: Sequence[int]) -> "ObjectPaths":
        """The objects at rows ``keep``, in that order."""
        k = [int(i) for i in keep]
        return ObjectPaths([self.ids[i] for i in k], [self.classes[i] for i in k], self.current_poses[k],
                           self.sizes[k], [self.paths[i] for i in k], [self.confidences[i] for i in k],
                           [self.rules[i] for i in k])


def path_alpha(confidence):
    """The opacity a path of ``confidence`` (scalar or array, in [0, 1]) is drawn with in the RViz
    markers and the Foxglove scene: 0.2 + 0.7 c, so a certain path (a single-path model's) is 0.9
    and an unlikely one stays visible."""
    return 0.2 + 0.7 * np.clip(np.asarray(confidence, np.float64), 0.0, 1.0)


def path_velocities(current_xy: np.ndarray, positions: np.ndarray, dt: float) -> np.ndarray:
    """(A, T, 2) velocities of paths ``positions`` (A, T, 2) that start at ``current_xy`` (A, 2):
    the displacement over each step / ``dt`` (the first step from the current position)."""
    pos = np.asarray(positions, np.float64)
    if pos.shape[0] == 0:
        return np.zeros_like(pos)
    prev = np.concatenate([np.asarray(current_xy, np.float64)[:, None, :2], pos[:, :-1]], axis=1)
    return (pos - prev) / float(dt)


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
    return s, d, _element_keys(keys)


def _element_keys(keys: List[str]) -> np.ndarray:
    """(K,) bool: node id ``keys[k]`` is a traffic element (``ELEMENT_PREFIX``)."""
    return np.fromiter((k.startswith(ELEMENT_PREFIX) for k in keys), bool, len(keys))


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
    classes: List[str] = field(default_factory=list)
    sources: List[str] = field(default_factory=list)
    path_sets: Dict[str, Tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    map_based: ObjectPaths = field(default_factory=ObjectPaths.empty)
    mode_positions: Optional[np.ndarray] = None
    mode_probs: Optional[np.ndarray] = None
    # (edge_src, edge_dst, edge_probs, interaction_decision, positions, current_poses, actor_sizes,
    # mode_positions, mode_probs, ScoredLabels) of the last edge_scores
    _labels: Optional[tuple] = field(default=None, init=False, repr=False, compare=False)
    # the Predictions whose edges these are (``every_object``): its labels are these edges' labels
    _labels_of: Optional["Predictions"] = field(default=None, init=False, repr=False, compare=False)

    @property
    def edge_labels(self) -> np.ndarray:
        """(E,) int64 ``Interaction`` per edge (read-only): the argmax of ``edge_probs`` without a
        calibrated rule; with one, its published labels (``tgn_ros.interactions.interaction_decision``:
        one decision per actor pair, the two directions each other's converse, edges with a traffic
        element IGNORING).  The ``predicted_paths`` rule reads ``positions``, ``current_poses`` and
        ``actor_sizes`` (``predicted_modes`` the modes too); ValueError when ``current_poses`` is None.  ``edge_scores`` holds the same
        labels with their confidence and the rule's candidates."""
        return self.edge_scores.labels

    @property
    def edge_scores(self) -> ScoredLabels:
        """``ScoredLabels`` of the edges (read-only arrays; ``interaction_decision.decide_scored``):
        without a rule the argmax labels, confidence -inf, candidates = labels.

        Computed once for the objects ``edge_src``, ``edge_dst``, ``edge_probs``,
        ``interaction_decision``, ``positions``, ``current_poses``, ``actor_sizes``, ``mode_positions``
        and ``mode_probs`` hold (the
        outputs read it several times a cycle): assigning any of them a new object computes it
        again; changing an array in place does not."""
        parent = self._labels_of
        if parent is not None and all(getattr(self, n) is getattr(parent, n)
                                      for n in ("edge_src", "edge_dst", "edge_probs", "interaction_decision")):
            return parent.edge_scores  # computed when first read (the outputs read the paths first)
        inputs = (self.edge_src, self.edge_dst, self.edge_probs, self.interaction_decision, self.positions,
                  self.current_poses, self.actor_sizes, self.mode_positions, self.mode_probs)
        cached = self._labels
        if cached is not None and all(a is b for a, b in zip(cached[:-1], inputs)):
            return cached[-1]
        decision = self.interaction_decision
        if decision is None:
            labels = np.argmax(self.edge_probs, axis=1) if len(self.edge_probs) else np.zeros((0,), np.int64)
            labels = np.asarray(labels, np.int64)
            scored = ScoredLabels(labels, np.full(labels.shape, -np.inf), labels)
        elif decision.needs_paths:
            paths, pairs = self._path_inputs(decision.element_pairs)
            scored = decide_scored(None, None, self.edge_probs, decision, paths=paths, element_pair=pairs)
        else:
            src, dst, is_element = endpoint_codes(self.edge_src, self.edge_dst)
            pairs = element_pair_mask(src, dst, is_element) if decision.element_pairs else None
            scored = decide_scored(src, dst, self.edge_probs, decision, ~(is_element[src] | is_element[dst]),
                                   element_pair=pairs)
        scored = ScoredLabels(*(np.asarray(x) for x in scored))
        for x in scored:
            x.setflags(write=False)
        self._labels = inputs + (scored,)
        return scored

    def _path_inputs(self, element_pairs: bool = False) -> Tuple[PathInputs, Optional[np.ndarray]]:
        """The inputs of the rules that read the paths (``predicted_paths``, ``predicted_modes``):
        edge endpoints as rows of ``actor_ids`` (-1 for traffic elements and ids that are not
        actors), the modes of a K-mode model (a mode of probability 0 is no path); with
        ``element_pairs`` the edges' ``element_pair_mask`` too (else None)."""
        if self.current_poses is None:
            raise ValueError("Predictions: the interaction rules that read the paths need current_poses")
        src, dst, keys = _codes(self.edge_src, self.edge_dst)
        row = {str(a): k for k, a in enumerate(self.actor_ids)}
        key_row = np.array([row.get(k, -1) for k in keys], np.int64)
        pairs = element_pair_mask(src, dst, _element_keys(keys)) if element_pairs else None
        return PathInputs(key_row[src], key_row[dst], self.current_poses, self.positions, self.actor_sizes, self.dt,
                          self.mode_positions, self.mode_probs), pairs

    def source_of(self, a: int) -> str:
        """Who made the paths of actor row ``a`` (``MODEL`` when ``sources`` is empty)."""
        return self.sources[a] if self.sources else MODEL

    def paths_of(self, a: int) -> Tuple[np.ndarray, np.ndarray]:
        """Actor row ``a``'s paths (K, T, 2) and confidences (K,), most likely first: its
        ``path_sets`` entry, else its modes of probability > 0, else its one path ``positions[a]``."""
        got = self.path_sets.get(self.actor_ids[a])
        if got is not None:
            return got
        if self.mode_positions is not None:
            keep = np.flatnonzero(self.mode_probs[a] > 0)
            return self.mode_positions[a, keep], self.mode_probs[a, keep]
        return np.asarray(self.positions, np.float64)[a:a + 1], np.ones(1)

    def mode_arrays(self) -> Tuple[np.ndarray, np.ndarray]:
        """Every actor's paths as arrays: ``(paths (A, K, T, 2), confidences (A, K))``, most
        likely first; K = 1 (``positions``, confidence 1) for a single-path model, and a mode of
        probability 0 is NaN (no path, as ``tgn_ros.metrics.min_ade_fde`` reads it)."""
        pos = np.asarray(self.positions, np.float64)
        if self.mode_positions is None:
            return pos[:, None], np.ones((pos.shape[0], 1))
        paths = np.where((self.mode_probs > 0)[:, :, None, None], self.mode_positions, np.nan)
        return paths, np.asarray(self.mode_probs, np.float64)

    def every_object(self) -> "Predictions":
        """The actors followed by the ``map_based`` objects as actors of source ``MAP_BASED``:
        their most likely path in ``positions``, its velocities from the displacements, their
        current poses, sizes, classes and every path in ``path_sets``; ``map_based`` empty; the
        modes of the model's actors (``paths_of``) in ``path_sets`` too, ``mode_positions`` None.
        The edges are the model's and keep its labels (``self``'s ``edge_scores``, computed when
        first read from either, so an output of the paths alone does not wait for them).  ``self``
        when ``map_based`` is empty and there are no modes."""
        mb = self.map_based
        if not len(mb) and self.mode_positions is None:
            return self
        a = len(self.actor_ids)
        modes = {self.actor_ids[k]: self.paths_of(k) for k in range(a)} if self.mode_positions is not None else {}
        horizon = self.positions.shape[1] if self.positions.ndim == 3 else mb.paths[0].shape[1]
        pos_mb = mb.most_likely(horizon)
        cur = self.current_poses if self.current_poses is not None else np.full((a, 3), np.nan)
        sizes = self.actor_sizes if self.actor_sizes is not None else np.full((a, 2), np.nan)
        out = dataclasses.replace(
            self, actor_ids=list(self.actor_ids) + list(mb.ids),
            positions=np.concatenate([np.asarray(self.positions, np.float64).reshape(a, horizon, 2), pos_mb]),
            velocities=np.concatenate([np.asarray(self.velocities, np.float64).reshape(a, horizon, 2),
                                       path_velocities(mb.current_poses[:, :2], pos_mb, self.dt)]),
            fallback=list(self.fallback) + [""] * len(mb) if self.fallback else [],
            current_poses=np.concatenate([cur, mb.current_poses]), actor_sizes=np.concatenate([sizes, mb.sizes]),
            classes=(list(self.classes) if self.classes else [""] * a) + list(mb.classes),
            sources=[self.source_of(k) for k in range(a)] + [MAP_BASED] * len(mb),
            path_sets={**modes, **self.path_sets, **{i: (p, c) for i, p, c in zip(mb.ids, mb.paths, mb.confidences)}},
            map_based=ObjectPaths.empty(), mode_positions=None, mode_probs=None)
        # the labels of the model's edges (their endpoints are the first ``a`` rows, unchanged): self's,
        # computed when an output first reads them
        out._labels_of = self
        return out

    def path_counts(self) -> Dict[str, int]:
        """Objects with paths per source and class: ``"<source>.<class>"`` -> count (the actors and
        the ``map_based`` objects; class ``unknown`` where not known)."""
        out: Dict[str, int] = {}
        for a in range(len(self.actor_ids)):
            key = f"{self.source_of(a)}.{(self.classes[a] if self.classes else '') or 'unknown'}"
            out[key] = out.get(key, 0) + 1
        for c in self.map_based.classes:
            key = f"{MAP_BASED}.{c or 'unknown'}"
            out[key] = out.get(key, 0) + 1
        return out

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
    """``pred`` without what holds NaN/inf: actors whose positions or velocities (A, T, 2), or
    modes (``mode_positions`` / ``mode_probs``), are not all finite (and their edges), edges whose probabilities (E, 3) are not, lights whose
    probabilities (L, 3) are not.  Returns ``(predictions, {"output.non_finite_<what>": n})``."""
    ok_a = (np.isfinite(pred.positions).all(axis=(1, 2)) & np.isfinite(pred.velocities).all(axis=(1, 2))
            if len(pred.actor_ids) else np.ones((0,), bool))
    if pred.mode_positions is not None and len(pred.actor_ids):  # and every mode (A, K, T, 2), (A, K)
        ok_a = ok_a & np.isfinite(pred.mode_positions).all(axis=(1, 2, 3)) & np.isfinite(pred.mode_probs).all(axis=1)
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
        select_actors(pred, ia), edge_src=[pred.edge_src[i] for i in ie],
        edge_dst=[pred.edge_dst[i] for i in ie], edge_probs=pred.edge_probs[ie],
        light_ids=[pred.light_ids[i] for i in il], light_probs=pred.light_probs[il],
        light_input=[pred.light_input[i] for i in il])
    return pred, {k: v for k, v in drops.items() if v}


def select_actors(pred: Predictions, keep: Sequence[int]) -> Predictions:
    """``pred`` with the actors at rows ``keep`` only (every per-actor field); edges, lights and
    ``map_based`` as they are."""
    k = np.asarray(keep, np.int64)
    ids = [pred.actor_ids[i] for i in k]
    return dataclasses.replace(
        pred, actor_ids=ids, positions=pred.positions[k], velocities=pred.velocities[k],
        fallback=[pred.fallback[i] for i in k] if pred.fallback else [],
        current_poses=pred.current_poses[k] if pred.current_poses is not None else None,
        actor_sizes=pred.actor_sizes[k] if pred.actor_sizes is not None else None,
        classes=[pred.classes[i] for i in k] if pred.classes else [],
        sources=[pred.sources[i] for i in k] if pred.sources else [],
        path_sets={i: pred.path_sets[i] for i in ids if i in pred.path_sets},
        mode_positions=None if pred.mode_positions is None else pred.mode_positions[k],
        mode_probs=None if pred.mode_probs is None else pred.mode_probs[k])
