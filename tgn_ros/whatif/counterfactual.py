"""Counterfactual predictions (paper 4.4): force interactions, flip traffic lights, enumerate
joint interaction "scenarios" (ROS-free; used by ``tgn whatif``).

All functions work on a loaded exported model (``tgn_ros.model.export.LoadedModel``, or its
scripted ``module``) and a **one-scene** ``GraphBatch`` (what ``Predictor.build`` returns), and
re-run the model through its ``decode(..., edge_probs, node_type_override)`` method
(``tgn_ros.predictor.run_model``, the model call of the node and ``tgn evaluate``):

* ``edge_probs`` (E, 3) replaces the IGNORING / GOING / YIELDING probabilities the
  RecurrentGraphDecoder weights its typed edge models with (the interaction head itself still
  runs; its logits are returned unchanged);
* ``node_type_override`` (N,) int64 ``NodeType`` per node, -1 = keep, replaces node types before
  the encoder (a flipped light changes every embedding downstream, including the predicted
  interactions and the light head).

Spec strings (``"A:yield:B"``, ``"ID:green"``) and their parsing: ``tgn_ros.whatif.counterfactual_specs``.

Order of the perturbation in ``counterfactual``: light flips first (one ``decode`` with the type
override gives the model's own edge probabilities *for the flipped scene*), then the forced pairs
are written over those probabilities and the trajectories decoded again.  Every edge that is not
forced therefore keeps the model's prediction (for the base scene when no light is flipped).

``joint_assignments`` (beyond the paper, which only says each scenario "can be assigned a
probability mass"): every unordered actor pair {i, j} (node order i < j) whose interaction is
not confidently IGNORING becomes a variable with three values

* ``i goes, j yields``  ``q = (p_ij[GOING] + p_ji[YIELDING]) / 2``
* ``i yields, j goes``  ``q = (p_ij[YIELDING] + p_ji[GOING]) / 2``
* ``ignore``            ``q = (p_ij[IGNORING] + p_ji[IGNORING]) / 2``

i.e. the **mean** of the two directed edges' distributions read in the pair's frame (so the three
q sum to 1; with one directed edge only, that edge's distribution).  Pairs with
``q(ignore) >= ignore_threshold`` are left as predicted; of the rest the ``max_edges`` with the
highest entropy of q are enumerated exactly (3**n assignments, n <= max_edges), the others are
left as predicted too.  The probability mass of an assignment is the product of its pairs' q:
**this assumes the pairs are independent, which they are not** (the model predicts all edges
jointly from shared node embeddings, and real interactions are coupled: if A yields to B and B
to C, A usually also waits for C).  It is an approximation for ranking scenarios; the masses of
all 3**n assignments sum to 1, of the top-k to at most 1.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Dict, Iterable, List, NamedTuple, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from ..model.cv_blend import CVBlend
from ..model.kinematic_fallback import FallbackSpec
from ..model.path_checks import checked_paths
from ..model.postprocess import to_predictions
from ..model.tgn import force_interaction
from ..predictions import Predictions
from ..predictor import run_model, to_map_frame
from ..scene.graph_batch import GraphBatch
from ..types import Interaction, LightState, NodeType, element_node_type, ElementKind
from .counterfactual_specs import KIND_WORDS, ForceSpec, LightSpec, as_forces, as_lights

_CONVERSE = {Interaction.IGNORING: Interaction.IGNORING, Interaction.GOING: Interaction.YIELDING,
             Interaction.YIELDING: Interaction.GOING}
_LIGHT_TYPES = (NodeType.RED_LIGHT, NodeType.GREEN_LIGHT, NodeType.YELLOW_LIGHT, NodeType.UNKNOWN_LIGHT)
MAX_ENUMERATED_EDGES = 10  # 3**10 = 59049 assignments


# ------------------------------------------------------------------------------ helpers
def _check_decode(model) -> None:
    """LoadedModel or scripted module: ValueError unless its module has ``decode``."""
    if not hasattr(getattr(model, "module", model), "decode"):
        raise ValueError("model has no decode() method (export it with tgn export)")


def _dt(model) -> float:
    cfg = getattr(model, "model_config", None)
    return float(cfg.dt) if cfg is not None else 0.5


def _check_batch(batch: GraphBatch) -> None:
    if batch.num_scenes != 1:
        raise ValueError(f"counterfactuals need a one-scene GraphBatch, got {batch.num_scenes} scenes")
    if batch.num_nodes == 0:
        raise ValueError("the graph is empty (no actors at this time)")


def _node_types(batch: GraphBatch) -> np.ndarray:
    return np.argmax(np.asarray(batch.node_types), axis=1)


def actor_index(batch: GraphBatch) -> Dict[str, int]:
    """Actor track id -> node row."""
    return {batch.node_ids[k]: int(k) for k in np.flatnonzero(batch.is_actor)}


def light_index(batch: GraphBatch) -> Dict[int, int]:
    """Map traffic-light id -> node row (light nodes of the graph only)."""
    types = _node_types(batch)
    return {int(batch.element_ids[k]): int(k) for k in range(batch.num_nodes)
            if not batch.is_actor[k] and int(types[k]) in _LIGHT_TYPES}


def _edge_rows(batch: GraphBatch, i: int, j: int) -> Tuple[np.ndarray, np.ndarray]:
    src, dst = np.asarray(batch.edge_index)
    return np.flatnonzero((src == i) & (dst == j)), np.flatnonzero((src == j) & (dst == i))


# the counterfactuals show what the model makes of the changed inputs: no kinematic fallback
_NO_FALLBACK = FallbackSpec(max_accel=0.0, max_lateral_accel=0.0, off_map=False, standing_speed=0.0)


def _predictions(batch, outputs, model, frame_id: str, lights: Sequence[LightSpec]) -> Predictions:
    """The run's ``Predictions`` in the map frame, its paths through the model's constant-velocity
    blend (``tgn_ros.model.cv_blend``, from a ``LoadedModel``'s metadata) as in the node."""
    given = {lid: state for lid, state in lights} or None
    outputs, _ = checked_paths(outputs, batch.past_states, batch.rasters, batch.is_actor, batch.edge_index,
                               _dt(model), _NO_FALLBACK, CVBlend.from_meta(getattr(model, "meta", None)))
    pred = to_predictions(batch, outputs, frame_id=frame_id, dt=_dt(model), light_states_input=given)[0]
    return to_map_frame(pred, batch)  # a left-hand map's batch is of the mirrored scene


# ------------------------------------------------------------------------------ overrides
def apply_overrides(batch: GraphBatch, base_outputs, forces: Iterable[Union[str, ForceSpec]] = (),
                    lights: Iterable[Union[str, LightSpec]] = ()) -> Tuple[torch.Tensor, torch.Tensor]:
    """-> (edge_probs (E, 3) float32, node_type_override (N,) int64, -1 = keep).

    ``base_outputs``: the model's outputs for ``batch`` (its ``edge_probs`` (E, 3) are copied;
    forced pairs become one-hot in both directions, everything else stays).  ``forces``: spec
    strings or ``(src_id, Interaction, dst_id)``; ``lights``: spec strings or ``(light_id,
    LightState)``.  Raises ValueError naming unknown actor / light ids, elements used as actors,
    pairs without an edge and contradictory forces.
    """
    _check_batch(batch)
    forces_p, lights_p = as_forces(forces), as_lights(lights)
    probs = base_outputs["edge_probs"]
    probs = probs.detach().clone().to(torch.float32) if isinstance(probs, torch.Tensor) \
        else torch.as_tensor(np.asarray(probs), dtype=torch.float32).clone()
    if probs.shape != (batch.num_edges, 3):
        raise ValueError(f"base_outputs['edge_probs'] must be ({batch.num_edges}, 3), got {tuple(probs.shape)}")
    actors = actor_index(batch)
    elements = {batch.node_ids[k] for k in np.flatnonzero(~np.asarray(batch.is_actor))}
    edge_index = torch.from_numpy(np.ascontiguousarray(batch.edge_index, np.int64))
    seen: Dict[Tuple[str, str], Interaction] = {}  # (a, b) with a < b -> label of edge a -> b
    for src, kind, dst in forces_p:
        for a in (src, dst):
            if a not in actors:
                what = "is a traffic element, not an actor" if a in elements else "is not an actor in the graph"
                raise ValueError(f"--force {src}:{KIND_WORDS[kind]}:{dst}: {a!r} {what} at this time "
                                 f"(actors: {', '.join(sorted(actors, key=lambda s: (len(s), s))) or 'none'})")
        key, label = ((src, dst), kind) if src < dst else ((dst, src), _CONVERSE[kind])
        if seen.get(key, label) != label:
            raise ValueError(f"contradictory forces for actors {src!r} and {dst!r}")
        seen[key] = label
        i, j = actors[src], actors[dst]
        fwd, back = _edge_rows(batch, i, j)
        if len(fwd) == 0 or len(back) == 0:
            raise ValueError(f"--force {src}:{KIND_WORDS[kind]}:{dst}: the graph has no edge "
                             f"{src} -> {dst} and {dst} -> {src} to force")
        probs = force_interaction(edge_index, probs, i, j, int(kind))
    override = torch.full((batch.num_nodes,), -1, dtype=torch.int64)
    lmap = light_index(batch)
    done: Dict[int, LightState] = {}
    types = _node_types(batch)
    other = {int(batch.element_ids[k]): NodeType(int(types[k])).name.lower().replace("_", " ")
             for k in range(batch.num_nodes) if not batch.is_actor[k] and int(types[k]) not in _LIGHT_TYPES}
    for lid, state in lights_p:
        if lid in other:
            raise ValueError(f"--light {lid}:{state.name.lower()}: element {lid} is a {other[lid]}, not a traffic light")
        if lid not in lmap:
            raise ValueError(f"--light {lid}:{state.name.lower()}: traffic light {lid} is not in the graph "
                             f"at this time (lights in the graph: {', '.join(map(str, sorted(lmap))) or 'none'})")
        if lid in done and done[lid] != state:
            raise ValueError(f"contradictory --light specs for traffic light {lid}")
        done[lid] = state
        override[lmap[lid]] = int(element_node_type(ElementKind.TRAFFIC_LIGHT, state))
    return probs, override


@dataclass
class CounterfactualResult:
    """Both runs of ``counterfactual_outputs``: raw model outputs and ``Predictions``."""

    base_outputs: Dict[str, torch.Tensor]
    perturbed_outputs: Dict[str, torch.Tensor]
    edge_probs: torch.Tensor          # (E, 3) the decoder's probabilities in the perturbed run
    node_type_override: torch.Tensor  # (N,) int64
    base: Predictions
    perturbed: Predictions
    forces: List[ForceSpec] = field(default_factory=list)
    lights: List[LightSpec] = field(default_factory=list)


def counterfactual_outputs(model, batch: GraphBatch, forces: Iterable[Union[str, ForceSpec]] = (),
                           lights: Iterable[Union[str, LightSpec]] = (), frame_id: str = "map") -> CounterfactualResult:
    """Base run (``forward``) and perturbed run (``decode`` with the overrides; see the module
    docstring for the order: lights, then forces over the flipped scene's edge probabilities)."""
    _check_batch(batch)
    _check_decode(model)
    forces_p, lights_p = as_forces(forces), as_lights(lights)
    tensors = batch.to_tensors()
    base_out = run_model(model, tensors)
    # validate everything before the second run (clear errors first)
    probs, override = apply_overrides(batch, base_out, forces_p, lights_p)
    if lights_p:
        flipped = run_model(model, tensors, node_type_override=override)
        probs, override = apply_overrides(batch, flipped, forces_p, lights_p)
    pert_out = run_model(model, tensors, probs if forces_p else None, override if lights_p else None)
    return CounterfactualResult(
        base_outputs=base_out, perturbed_outputs=pert_out, edge_probs=pert_out["edge_probs"],
        node_type_override=override,
        base=_predictions(batch, base_out, model, frame_id, ()),
        perturbed=_predictions(batch, pert_out, model, frame_id, lights_p),
        forces=forces_p, lights=lights_p)


def counterfactual(model, batch: GraphBatch, forces: Iterable[Union[str, ForceSpec]] = (),
                   lights: Iterable[Union[str, LightSpec]] = (), frame_id: str = "map"
                   ) -> Tuple[Predictions, Predictions]:
    """-> (base ``Predictions`` (forward), perturbed ``Predictions`` (decode with overrides))."""
    res = counterfactual_outputs(model, batch, forces, lights, frame_id)
    return res.base, res.perturbed


def displacement(base: Predictions, perturbed: Predictions) -> Dict[str, Tuple[float, float]]:
    """Per actor id: (mean, final) distance in metres between base and perturbed positions."""
    idx = {a: k for k, a in enumerate(perturbed.actor_ids)}
    out = {}
    for k, a in enumerate(base.actor_ids):
        if a in idx:
            d = np.linalg.norm(base.positions[k] - perturbed.positions[idx[a]], axis=-1)
            out[a] = (float(d.mean()), float(d[-1]))
    return out


# ------------------------------------------------------------------------------ joint assignments
class JointAssignment(NamedTuple):
    """One joint interaction scenario: mass (independence approximation), labels, trajectories.

    ``assignment``: ``{(src_id, dst_id): Interaction}`` for both directions of every enumerated
    pair (consistent: A -> B YIELDING with B -> A GOING).
    """

    probability: float
    assignment: Dict[Tuple[str, str], Interaction]
    predictions: Predictions


@dataclass(frozen=True)
class PairVariable:
    """An enumerated actor pair: node rows i < j, ids, and q over (i goes, i yields, ignore)."""

    i: int
    j: int
    src_id: str
    dst_id: str
    q: Tuple[float, float, float]

    @property
    def entropy(self) -> float:
        return float(-sum(p * math.log(p) for p in self.q if p > 0))


# value v of a pair: label of edge i -> j
_PAIR_VALUES = (Interaction.GOING, Interaction.YIELDING, Interaction.IGNORING)


def pair_variables(batch: GraphBatch, edge_probs, ignore_threshold: float = 0.9,
                   max_edges: int = 6, exclude: Iterable[Tuple[int, int]] = ()) -> List[PairVariable]:
    """Unordered actor pairs to enumerate (see the module docstring), most uncertain first.

    edge_probs (E, 3); ``exclude``: node-row pairs (either order) to leave alone (forced ones).
    """
    p = edge_probs.detach().cpu().numpy() if isinstance(edge_probs, torch.Tensor) else np.asarray(edge_probs)
    p = p.astype(np.float64)
    src, dst = np.asarray(batch.edge_index)
    is_actor = np.asarray(batch.is_actor, bool)
    skip = {tuple(sorted((int(a), int(b)))) for a, b in exclude}
    rows: Dict[Tuple[int, int], List[Optional[int]]] = {}
    for e in range(batch.num_edges):
        a, b = int(src[e]), int(dst[e])
        if a == b or not (is_actor[a] and is_actor[b]):
            continue
        key = (min(a, b), max(a, b))
        slot = rows.setdefault(key, [None, None])
        slot[0 if a < b else 1] = e
    out = []
    for (i, j), (fwd, back) in sorted(rows.items()):
        if (i, j) in skip:
            continue
        qs = []
        if fwd is not None:  # edge i -> j read directly
            qs.append((p[fwd, Interaction.GOING], p[fwd, Interaction.YIELDING], p[fwd, Interaction.IGNORING]))
        if back is not None:  # edge j -> i: j yielding = i going
            qs.append((p[back, Interaction.YIELDING], p[back, Interaction.GOING], p[back, Interaction.IGNORING]))
        q = np.mean(np.asarray(qs), axis=0)
        q = q / q.sum() if q.sum() > 0 else np.full(3, 1 / 3)
        if q[2] >= ignore_threshold:
            continue
        out.append(PairVariable(i, j, batch.node_ids[i], batch.node_ids[j], tuple(float(x) for x in q)))
    out.sort(key=lambda v: (-v.entropy, v.i, v.j))
    return out[:max_edges]


def joint_assignments(model, batch: GraphBatch, top_k: int = 5, max_edges: int = 6,
                      ignore_threshold: float = 0.9, forces: Iterable[Union[str, ForceSpec]] = (),
                      lights: Iterable[Union[str, LightSpec]] = (), frame_id: str = "map"
                      ) -> List[JointAssignment]:
    """Top ``top_k`` joint interaction assignments by probability mass, each with the trajectories
    the model decodes for it (enumerated pairs one-hot, every other edge as predicted).

    Sorted by decreasing mass (ties: enumeration order).  ``forces`` / ``lights`` condition the
    scene as in ``counterfactual`` (forced pairs are fixed, not enumerated, and do not enter the
    mass).  Masses use the independence approximation of the module docstring.
    """
    if int(top_k) < 1:
        raise ValueError(f"top_k must be >= 1, got {top_k}")
    if not 0 <= int(max_edges) <= MAX_ENUMERATED_EDGES:
        raise ValueError(f"max_edges must be 0..{MAX_ENUMERATED_EDGES} (3**max_edges assignments), got {max_edges}")
    _check_batch(batch)
    _check_decode(model)
    forces_p, lights_p = as_forces(forces), as_lights(lights)
    tensors = batch.to_tensors()
    _, override = apply_overrides(batch, {"edge_probs": torch.zeros((batch.num_edges, 3))}, forces_p, lights_p)
    base_out = run_model(model, tensors, None, override if lights_p else None)
    probs, _ = apply_overrides(batch, base_out, forces_p, lights_p)
    actors = actor_index(batch)
    forced_rows = [(actors[s], actors[d]) for s, _, d in forces_p]
    variables = pair_variables(batch, probs, ignore_threshold, int(max_edges), forced_rows)

    scored = []
    for values in itertools.product(range(3), repeat=len(variables)):
        mass = 1.0
        for v, k in zip(variables, values):
            mass *= v.q[k]
        scored.append((mass, values))
    scored.sort(key=lambda t: -t[0])  # stable: ties keep enumeration order

    edge_index = torch.from_numpy(np.ascontiguousarray(batch.edge_index, np.int64))
    out: List[JointAssignment] = []
    for mass, values in scored[:int(top_k)]:
        p = probs.clone()
        assignment: Dict[Tuple[str, str], Interaction] = {}
        for v, k in zip(variables, values):
            label = _PAIR_VALUES[k]
            p = force_interaction(edge_index, p, v.i, v.j, int(label))
            assignment[(v.src_id, v.dst_id)] = label
            assignment[(v.dst_id, v.src_id)] = _CONVERSE[label]
        outputs = run_model(model, tensors, p, override if lights_p else None)
        out.append(JointAssignment(float(mass), assignment, _predictions(batch, outputs, model, frame_id, lights_p)))
    return out
