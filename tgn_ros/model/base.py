"""What every exported model shares: input checks, the override of node types, the shape
constants of ``ModelConfig`` and, for the learned models, the node encoding step.

Inputs are ``GraphBatch.to_tensors()`` (see ``tgn_ros.scene.graph_batch``): node_types (N, 7) one-hot,
node_poses (N, 3), past_states (N, T, 6) node frame, rasters (N, C, H, W) uint8, edge_index
(2, E) int64.  Every model returns ``{"traj" (N, horizon, 4), "edge_logits" (E, 3),
"edge_probs" (E, 3), "light_logits" (N, 3)}`` from ``forward`` and from the exported
``decode(..., edge_probs, node_type_override)`` (``tgn_ros.model.tgn`` describes the outputs).
"""
from __future__ import annotations

from typing import Dict, Optional, Tuple

import torch
from torch import Tensor, nn

from .config import ModelConfig
from .encoders import NodeEncoder, prepare_states

NUM_NODE_TYPES = 7
NUM_INTERACTIONS = 3
NUM_LIGHT_CLASSES = 3
# (TorchScript cannot read module-level ints inside scripted code: literals 7 / 3 there)


def check_inputs(node_types: Tensor, node_poses: Tensor, past_states: Tensor, rasters: Tensor,
                 edge_index: Tensor, history: int, channels: int, height: int, width: int) -> None:
    """Raise ValueError with the offending input's name when shapes do not fit the model."""
    n = node_types.shape[0]
    if node_types.dim() != 2 or node_types.shape[1] != 7:
        raise ValueError("node_types must be (N, 7)")
    if node_poses.dim() != 2 or node_poses.shape[0] != n or node_poses.shape[1] != 3:
        raise ValueError("node_poses must be (N, 3)")
    if past_states.dim() != 3 or past_states.shape[0] != n or past_states.shape[1] != history \
            or past_states.shape[2] != 6:
        raise ValueError("past_states must be (N, history, 6) with the model's history length")
    if rasters.dim() != 4 or rasters.shape[0] != n or rasters.shape[1] != channels \
            or rasters.shape[2] != height or rasters.shape[3] != width:
        raise ValueError("rasters must be (N, C, H, W) with the model's raster channels and size")
    if edge_index.dim() != 2 or edge_index.shape[0] != 2:
        raise ValueError("edge_index must be (2, E)")


def apply_type_override(node_types: Tensor, override: Optional[Tensor]) -> Tensor:
    """node_types (N, 7) one-hot; override (N,) int64 type index, -1 = keep -> (N, 7)."""
    if override is None:
        return node_types
    if override.dim() != 1 or override.shape[0] != node_types.shape[0]:
        raise ValueError("node_type_override must be (N,) int64, -1 = keep")
    if bool((override > 6).any()):
        raise ValueError("node_type_override values must be NodeType indices 0..6 or -1 (keep)")
    keep = override < 0
    onehot = torch.nn.functional.one_hot(override.clamp(0, 6).to(torch.int64),
                                         7).to(node_types.dtype)
    return torch.where(keep.unsqueeze(1), node_types, onehot)


class ScriptedModel(nn.Module):
    """The input-shape constants from ``ModelConfig``, ``check`` on them, and ``forward`` =
    ``decode(..., None, None)``.  Subclasses implement ``decode`` (``@torch.jit.export``) with
    the signature below."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.history = cfg.history
        self.horizon = cfg.horizon
        self.dt = float(cfg.dt)
        self.channels = cfg.raster_channels
        self.height = cfg.raster_height
        self.width = cfg.raster_width
        self.use_velocity = cfg.use_velocity
        self.edge_velocity = cfg.edge_velocity
        self.pos_scale = float(cfg.pos_scale)
        self.vel_scale = float(cfg.vel_scale)

    def check(self, node_types: Tensor, node_poses: Tensor, past_states: Tensor, rasters: Tensor,
              edge_index: Tensor) -> None:
        """``check_inputs`` against this model's history length and raster shape."""
        check_inputs(node_types, node_poses, past_states, rasters, edge_index, self.history,
                     self.channels, self.height, self.width)

    def forward(self, node_types: Tensor, node_poses: Tensor, past_states: Tensor, rasters: Tensor,
                edge_index: Tensor) -> Dict[str, Tensor]:
        return self.decode(node_types, node_poses, past_states, rasters, edge_index, None, None)

    def decode(self, node_types: Tensor, node_poses: Tensor, past_states: Tensor, rasters: Tensor,
               edge_index: Tensor, edge_probs: Optional[Tensor], node_type_override: Optional[Tensor]
               ) -> Dict[str, Tensor]:
        raise NotImplementedError("ScriptedModel subclasses implement decode")


class EncodedModel(ScriptedModel):
    """A ``ScriptedModel`` whose ``decode`` starts with the node encoder (paper eq. 1):
    TrafficGraphNet, RasterNet and SpAGNN.  ``decode`` = ``encode``, then the subclass's
    ``predict`` on the node embeddings.  ``kind`` is the ``ModelConfig.model_kind`` the
    subclass implements (checked)."""

    def __init__(self, cfg: ModelConfig, kind: str):
        super().__init__(cfg)
        if cfg.model_kind != kind:
            raise ValueError(f"{type(self).__name__} needs model_kind {kind!r}, got {cfg.model_kind!r}")
        self.encoder = NodeEncoder(cfg.hidden, NUM_NODE_TYPES, cfg.raster_channels, cfg.raster_height,
                                   cfg.raster_width, cfg.cnn_layers, cfg.cnn_channels)

    def encode(self, node_types: Tensor, node_poses: Tensor, past_states: Tensor, rasters: Tensor,
               edge_index: Tensor, node_type_override: Optional[Tensor]) -> Tuple[Tensor, Tensor, Tensor]:
        """The shared first step of ``decode``: check the inputs, apply the type override and
        encode every node -> (h (N, hidden), s0 (N, 4) current node-frame state, is_element (N,)
        bool: traffic-element nodes after the override)."""
        self.check(node_types, node_poses, past_states, rasters, edge_index)
        types = apply_type_override(node_types, node_type_override)
        is_element = types[:, 0] < 0.5
        s0 = past_states[:, -1, 0:4]
        h = self.encoder(types, prepare_states(past_states, self.use_velocity, self.pos_scale, self.vel_scale),
                         rasters)
        return h, s0, is_element

    @torch.jit.export
    def decode(self, node_types: Tensor, node_poses: Tensor, past_states: Tensor, rasters: Tensor,
               edge_index: Tensor, edge_probs: Optional[Tensor], node_type_override: Optional[Tensor]
               ) -> Dict[str, Tensor]:
        """Forward with optional overrides: edge_probs (E, 3) for the decoder, node types (N,)."""
        h, s0, is_element = self.encode(node_types, node_poses, past_states, rasters, edge_index,
                                        node_type_override)
        return self.predict(h, s0, is_element, node_poses, edge_index, edge_probs)

    def predict(self, h: Tensor, s0: Tensor, is_element: Tensor, node_poses: Tensor, edge_index: Tensor,
                edge_probs: Optional[Tensor]) -> Dict[str, Tensor]:
        """The model after the encoder: h (N, hidden), s0 (N, 4), is_element (N,), node_poses
        (N, 3), edge_index (2, E), edge_probs (E, 3) override or None -> the output dict."""
        raise NotImplementedError("EncodedModel subclasses implement predict")
