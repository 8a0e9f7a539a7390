"""GraphBatch: the one contract between the graph builder and the model.

One GraphBatch holds one or more scenes concatenated (N nodes, E edges in total).  Arrays are
numpy; ``to_tensors`` gives the torch tensors the scripted model takes.

Inputs (always present):

* ``node_types``   (N, 7) float32 one-hot, ``tgn_ros.types.NodeType`` order
* ``node_poses``   (N, 3) float64 map-frame (x, y, heading) of each node frame's origin; the
                   heading of an actor is its current yaw, of an element its control-region heading.
                   The model gets them as float32 relative to a per-scene origin
                   (``to_tensors``, ``scene_origins``), so large map coordinates keep their precision
* ``past_states``  (N, 5, 6) float32 in the node's own frame: position (2), velocity (2),
                   observed mask (2, both equal); index 4 is the current state.  Elements: zeros
                   with mask 1 (fixed position, zero velocity).
* ``rasters``      (N, C, H, W) uint8 (0 or 255) map raster in the node's frame (float in [0,1]
                   is obtained by ``/255`` in the model); C = ``RasterSpec.channels``
* ``edge_index``   (2, E) int64; row 0 = source i, row 1 = destination j (information flows i->j)
* ``node_scene``   (N,) int64 scene index of each node within the batch
* ``is_actor``     (N,) bool
* ``node_ids``     list of N str: actor track id, or ``"element:<map id>"`` for elements
* ``element_ids``  (N,) int64 map element id, -1 for actors
* ``scene_stamps`` (S,) float64
* ``scene_sizes``  (S,) int64 nodes per scene (cumulative sums give the offsets)

Labels (training / evaluation; None when unknown, e.g. in the live node):

* ``future``        (N, 12, 4) float32 future (position, velocity) in the node's frame
* ``future_mask``   (N, 12) bool; elements: True with zeros (trained to stay still)
* ``edge_labels``   (E,) int64 ``Interaction`` for actor->actor edges, -1 where unlabelled
* ``light_labels``  (N,) int64 true ``LightState`` (0..2) for light nodes, -1 otherwise
* ``light_hidden``  (N,) bool light whose input state was UNKNOWN (its label is still the truth)
* ``actor_sizes``   (N, 2) float32 (length, width); zeros for elements
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

import numpy as np

from .. import geometry

LABEL_FIELDS = ("future", "future_mask", "edge_labels", "light_labels", "light_hidden")


@dataclass
class GraphBatch:
    node_types: np.ndarray
    node_poses: np.ndarray
    past_states: np.ndarray
    rasters: np.ndarray
    edge_index: np.ndarray
    node_scene: np.ndarray
    is_actor: np.ndarray
    node_ids: List[str]
    element_ids: np.ndarray
    scene_stamps: np.ndarray
    scene_sizes: np.ndarray
    actor_sizes: Optional[np.ndarray] = None
    future: Optional[np.ndarray] = None
    future_mask: Optional[np.ndarray] = None
    edge_labels: Optional[np.ndarray] = None
    light_labels: Optional[np.ndarray] = None
    light_hidden: Optional[np.ndarray] = None
    meta: Dict[str, object] = field(default_factory=dict)

    @property
    def num_nodes(self) -> int:
        return int(self.node_types.shape[0])

    @property
    def num_edges(self) -> int:
        return int(self.edge_index.shape[1])

    @property
    def num_scenes(self) -> int:
        return int(self.scene_sizes.shape[0])

    def validate(self) -> None:
        """Raise ValueError when shapes or indices are inconsistent."""
        n = self.num_nodes
        checks = [
            (self.node_types.ndim == 2 and self.node_types.shape[1] == 7, "node_types must be (N, 7)"),
            (self.node_poses.shape == (n, 3), "node_poses must be (N, 3)"),
            (self.past_states.ndim == 3 and self.past_states.shape[0] == n and self.past_states.shape[2] == 6,
             "past_states must be (N, T, 6)"),
            (self.rasters.ndim == 4 and self.rasters.shape[0] == n, "rasters must be (N, C, H, W)"),
            (self.edge_index.ndim == 2 and self.edge_index.shape[0] == 2, "edge_index must be (2, E)"),
            (self.node_scene.shape == (n,), "node_scene must be (N,)"),
            (len(self.node_ids) == n, "node_ids must have N entries"),
            (int(self.scene_sizes.sum()) == n, "scene_sizes must sum to N"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(f"GraphBatch: {msg}")
        if self.num_edges and (self.edge_index.min() < 0 or self.edge_index.max() >= n):
            raise ValueError("GraphBatch: edge_index out of range")

    def scene_origins(self) -> np.ndarray:
        """(S, 2) float64 map-frame origin of each scene's model coordinates
        (``tgn_ros.geometry.scene_origins`` of the actor rows; (0, 0) for scenes near zero)."""
        return geometry.scene_origins(np.asarray(self.node_poses)[:, :2], self.node_scene, self.num_scenes,
                              anchor=self.is_actor)

    def model_poses(self) -> np.ndarray:
        """(N, 3) float32 node poses as the model takes them: (x, y) minus the scene's origin
        (``scene_origins``), heading unchanged."""
        poses = np.array(self.node_poses, np.float64).reshape(-1, 3)
        if len(poses):
            poses[:, :2] -= self.scene_origins()[np.asarray(self.node_scene, np.int64)]
        return poses.astype(np.float32)

    def to_tensors(self):
        """Model inputs as torch tensors (rasters stay uint8; the model scales them); ``node_poses``
        are ``model_poses()`` (relative to each scene's origin)."""
        import torch  # heavy: only callers that run a model pay for it (graph building needs no torch)

        return {
            "node_types": torch.from_numpy(np.ascontiguousarray(self.node_types, np.float32)),
            "node_poses": torch.from_numpy(np.ascontiguousarray(self.model_poses())),
            "past_states": torch.from_numpy(np.ascontiguousarray(self.past_states, np.float32)),
            "rasters": torch.from_numpy(np.ascontiguousarray(self.rasters)),
            "edge_index": torch.from_numpy(np.ascontiguousarray(self.edge_index, np.int64)),
        }


def collate(batches: Sequence[GraphBatch]) -> GraphBatch:
    """Concatenate graphs; edge indices are offset by the cumulative node counts.

    Labels are kept only when every input has them.
    """
    if not batches:
        raise ValueError("collate: no graphs")
    if len(batches) == 1:
        return batches[0]
    offsets = np.cumsum([0] + [b.num_nodes for b in batches[:-1]])
    scene_offsets = np.cumsum([0] + [b.num_scenes for b in batches[:-1]])
    cat = lambda name: np.concatenate([getattr(b, name) for b in batches], axis=0)
    out = GraphBatch(
        node_types=cat("node_types"),
        node_poses=cat("node_poses"),
        past_states=cat("past_states"),
        rasters=cat("rasters"),
        edge_index=np.concatenate([b.edge_index + o for b, o in zip(batches, offsets)], axis=1).astype(np.int64),
        node_scene=np.concatenate([b.node_scene + so for b, so in zip(batches, scene_offsets)]).astype(np.int64),
        is_actor=cat("is_actor"),
        node_ids=[i for b in batches for i in b.node_ids],
        element_ids=cat("element_ids"),
        scene_stamps=cat("scene_stamps"),
        scene_sizes=cat("scene_sizes"),
        actor_sizes=cat("actor_sizes") if all(b.actor_sizes is not None for b in batches) else None,
    )
    for name in LABEL_FIELDS:
        if all(getattr(b, name) is not None for b in batches):
            setattr(out, name, cat(name))
    return out
