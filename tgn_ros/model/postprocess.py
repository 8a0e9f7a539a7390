"""Model outputs -> ``Predictions`` (map frame, ids): the single place that does this.

``to_predictions(batch, outputs, frame_id, dt, light_states_input)`` gives one ``Predictions``
per scene of the ``GraphBatch``:

* actors (``batch.is_actor``): ``traj`` (N, T, 4) node-frame (position, velocity) ->
  map-frame positions / velocities with ``tgn_ros.geometry`` and ``batch.node_poses``;
* every edge of the scene: source / destination node ids and ``edge_probs`` (E, 3);
* every traffic-light node (node type RED / GREEN / YELLOW / UNKNOWN light): its map id, the
  light head's softmax (L, 3) and the input state — from ``light_states_input[scene][id]`` when
  given, else read back from the node type the model saw;
* a K-mode model (K > 1): when ``outputs`` holds ``mode_traj`` (N, K, T, 4) and ``mode_probs``
  (N, K) (``sorted_modes``: most likely first), every mode in the map frame
  (``Predictions.mode_positions`` / ``mode_probs``); ``traj`` is then the first mode.

``sorted_modes(outputs)``: the model's modes as probabilities (softmax of ``mode_logits``) sorted
most likely first (the order of the logits, the model's mode order on a tie, so the first is the
model's ``traj``); a single-path model gives its one path with probability 1.
"""
from __future__ import annotations

from typing import List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from ..geometry import node_to_map_points, node_to_map_vectors
from ..predictions import Predictions
from ..scene.graph_batch import GraphBatch
from ..types import LightState, NodeType

_TYPE_TO_LIGHT = {
    int(NodeType.RED_LIGHT): LightState.RED,
    int(NodeType.GREEN_LIGHT): LightState.GREEN,
    int(NodeType.YELLOW_LIGHT): LightState.YELLOW,
    int(NodeType.UNKNOWN_LIGHT): LightState.UNKNOWN,
}


def _np(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def _softmax(x: np.ndarray) -> np.ndarray:
    if x.size == 0:
        return x.astype(np.float64)
    z = x.astype(np.float64) - x.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


def sorted_modes(outputs: Mapping[str, object]) -> Tuple[np.ndarray, np.ndarray]:
    """(mode_traj (N, K, T, 4) in ``traj``'s dtype, mode_probs (N, K) float64): the model's modes
    most likely first, probabilities summing to 1 (module docstring); (N, 1, T, 4) and ones for
    outputs without ``mode_traj`` (a single-path model)."""
    traj = _np(outputs["traj"])
    if "mode_traj" not in outputs:
        return traj[:, None], np.ones((traj.shape[0], 1))
    modes = _np(outputs["mode_traj"])
    logits = _np(outputs["mode_logits"])
    if modes.ndim != 4 or logits.shape != modes.shape[:2] or modes.shape[0] != traj.shape[0]:
        raise ValueError(f"outputs['mode_traj'] / ['mode_logits'] must be (N, K, T, 4) / (N, K), got "
                         f"{modes.shape} / {logits.shape}")
    order = np.argsort(-logits, axis=1, kind="stable")
    rows = np.arange(modes.shape[0])[:, None]
    return modes[rows, order], _softmax(logits)[rows, order]


def to_predictions(batch: GraphBatch, outputs: Mapping[str, object], frame_id: str = "map", dt: float = 0.5,
                   light_states_input: Optional[Union[Mapping[int, LightState],
                                                      Sequence[Optional[Mapping[int, LightState]]]]] = None
                   ) -> List[Predictions]:
    """One ``Predictions`` per scene of ``batch`` (see the module docstring).

    outputs: the model's dict (torch tensors or arrays): ``traj`` (N, T, 4), ``edge_probs``
    (E, 3), ``light_logits`` (N, 3), and optionally ``mode_traj`` (N, K, T, 4) with ``mode_probs``
    (N, K) (``sorted_modes``; used when K > 1).  ``light_states_input``: per scene a dict map light id ->
    input ``LightState`` (a single dict is accepted for a one-scene batch); ids missing from
    it, or None, fall back to the node type.
    """
    traj = _np(outputs["traj"]).astype(np.float64)
    edge_probs = _np(outputs["edge_probs"]).astype(np.float64)
    light_probs = _softmax(_np(outputs["light_logits"]))
    n, e = batch.num_nodes, batch.num_edges
    if traj.ndim != 3 or traj.shape[0] != n or traj.shape[2] != 4:
        raise ValueError(f"outputs['traj'] must be ({n}, T, 4), got {traj.shape}")
    if edge_probs.shape != (e, 3):
        raise ValueError(f"outputs['edge_probs'] must be ({e}, 3), got {edge_probs.shape}")
    if light_probs.shape != (n, 3):
        raise ValueError(f"outputs['light_logits'] must be ({n}, 3), got {light_probs.shape}")
    s_count = batch.num_scenes
    if light_states_input is None:
        per_scene: List[Optional[Mapping[int, LightState]]] = [None] * s_count
    elif isinstance(light_states_input, Mapping):
        if s_count != 1:
            raise ValueError("light_states_input: give one dict per scene for a multi-scene batch")
        per_scene = [light_states_input]
    else:
        per_scene = list(light_states_input)
        if len(per_scene) != s_count:
            raise ValueError(f"light_states_input: {len(per_scene)} dicts for {s_count} scenes")

    horizon = traj.shape[1]
    poses = np.asarray(batch.node_poses, np.float64)
    pos_map = node_to_map_points(traj[:, :, 0:2], poses[:, 0:2], poses[:, 2]) if n else np.zeros((0, horizon, 2))
    modes_map = mode_probs = None
    if "mode_probs" in outputs and _np(outputs["mode_probs"]).shape[1:] != (1,):
        modes = _np(outputs["mode_traj"]).astype(np.float64)
        mode_probs = _np(outputs["mode_probs"]).astype(np.float64)
        k = mode_probs.shape[1] if mode_probs.ndim == 2 else -1
        if modes.shape != (n, k, horizon, 4) or mode_probs.shape != (n, k):
            raise ValueError(f"outputs['mode_traj'] / ['mode_probs'] must be ({n}, K, {horizon}, 4) / ({n}, K), got "
                             f"{modes.shape} / {mode_probs.shape}")
        rep = np.repeat(poses, k, axis=0)
        modes_map = node_to_map_points(modes[:, :, :, 0:2].reshape(n * k, horizon, 2), rep[:, 0:2],
                                       rep[:, 2]).reshape(n, k, horizon, 2) if n else np.zeros((0, k, horizon, 2))
    vel_map = node_to_map_vectors(traj[:, :, 2:4], poses[:, 2]) if n else np.zeros((0, horizon, 2))
    node_type = np.argmax(np.asarray(batch.node_types), axis=1) if n else np.zeros((0,), np.int64)
    is_light = np.isin(node_type, list(_TYPE_TO_LIGHT))
    is_actor = np.asarray(batch.is_actor, bool)
    node_scene = np.asarray(batch.node_scene, np.int64)
    edge_index = np.asarray(batch.edge_index, np.int64)
    edge_scene = node_scene[edge_index[0]] if e else np.zeros((0,), np.int64)
    ids = batch.node_ids

    out: List[Predictions] = []
    for s in range(s_count):
        in_scene = node_scene == s
        actors = np.flatnonzero(in_scene & is_actor)
        lights = np.flatnonzero(in_scene & is_light)
        edges = np.flatnonzero(edge_scene == s)
        given = per_scene[s] or {}
        light_ids = [int(batch.element_ids[k]) for k in lights]
        light_input = [LightState(given[i]) if i in given else _TYPE_TO_LIGHT[int(node_type[k])]
                       for i, k in zip(light_ids, lights)]
        out.append(Predictions(
            stamp=float(batch.scene_stamps[s]), frame_id=frame_id, dt=float(dt),
            actor_ids=[ids[k] for k in actors],
            positions=pos_map[actors], velocities=vel_map[actors],
            edge_src=[ids[k] for k in edge_index[0, edges]], edge_dst=[ids[k] for k in edge_index[1, edges]],
            edge_probs=edge_probs[edges],
            light_ids=light_ids, light_probs=light_probs[lights], light_input=light_input,
            mode_positions=None if modes_map is None else modes_map[actors],
            mode_probs=None if mode_probs is None else mode_probs[actors],
        ))
    return out
