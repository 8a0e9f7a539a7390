"""Baselines (paper 4.2, Appendix B) with TrafficGraphNet's forward signature and output dict.

All take ``forward(node_types, node_poses, past_states, rasters, edge_index)`` and return
``{"traj" (N, T, 4), "edge_logits" (E, 3), "edge_probs" (E, 3), "light_logits" (N, 3)}`` (edge
and light logits are zeros: no interaction / light heads; edge_probs are uniform), and export
``decode(..., edge_probs, node_type_override)`` (``edge_probs`` is ignored: no interaction
types to override; ``node_type_override`` changes the type one-hot the encoder sees and which
nodes count as traffic elements).  Traffic elements are not graph nodes for these models (the
pipeline rasterizes them into extra channels): element nodes that are present anyway are
dropped inside forward (their edges removed, their ``traj`` zeros = standing still).

* ``RasterNet``: per-node encoders (same f_s, f_m, fuse as TGN) -> decoder without any graph
  (``cfg.decoder``: "rnn", the recurrent decoder of Appendix B, or "mlp").
* ``SpAGNN``: prediction-only SpAGNN-style model: same encoders, ``cfg.gnn_blocks`` rounds of
  message passing over actor-actor edges only (edge MLP over [relative state, h_i, h_j], sum
  aggregation, GRU-cell node update as in SpAGNN), no interaction types, then the decoder
  (``cfg.decoder`` "mlp" one-shot or "rnn").
* ``ConstantVelocity``: no parameters; p_k = p_0 + (k + 1) dt v_0, v_k = v_0 from the current
  node-frame state.
"""
from __future__ import annotations

from typing import Dict, Optional

import torch
from torch import Tensor, nn

from .base import EncodedModel, ScriptedModel
from .blocks import EdgeModel, edge_features
from .config import ModelConfig
from .decoders import plain_decoder


def _outputs(traj: Tensor, num_edges: int) -> Dict[str, Tensor]:
    n = traj.shape[0]
    zeros_e = torch.zeros((num_edges, 3), dtype=traj.dtype, device=traj.device)
    return {"traj": traj, "edge_logits": zeros_e, "edge_probs": torch.softmax(zeros_e, dim=1),
            "light_logits": torch.zeros((n, 3), dtype=traj.dtype, device=traj.device)}


class RasterNet(EncodedModel):
    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg, "rasternet")
        self.decoder = plain_decoder(cfg)

    def predict(self, h: Tensor, s0: Tensor, is_element: Tensor, node_poses: Tensor, edge_index: Tensor,
                edge_probs: Optional[Tensor]) -> Dict[str, Tensor]:
        """The graph-free decoder on the encoded nodes (``EncodedModel.decode``)."""
        probs = torch.zeros((0, 3), dtype=h.dtype, device=h.device)
        traj = self.decoder(h, s0, node_poses, edge_index[:, 0:0], probs, is_element)
        traj = traj * (~is_element).to(traj.dtype).reshape(-1, 1, 1)
        return _outputs(traj, edge_index.shape[1])


class MessageRound(nn.Module):
    """One SpAGNN-style round: h_i <- GRU(sum_j EdgeModel(e_ji, h_j, h_i), h_i)."""

    def __init__(self, edge_in: int, hidden: int, edge_hidden: int):
        super().__init__()
        self.edge = EdgeModel(edge_in, hidden, edge_hidden)
        self.update = nn.GRUCell(edge_hidden, hidden)

    def forward(self, e: Tensor, h: Tensor, src: Tensor, dst: Tensor) -> Tensor:
        return self.update(self.edge.aggregated(e, h, src, dst), h)


class SpAGNN(EncodedModel):
    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg, "spagnn")
        self.rounds = nn.ModuleList([MessageRound(cfg.edge_dim, cfg.hidden, cfg.edge_hidden)
                                     for _ in range(cfg.gnn_blocks)])
        self.decoder = plain_decoder(cfg)

    def predict(self, h: Tensor, s0: Tensor, is_element: Tensor, node_poses: Tensor, edge_index: Tensor,
                edge_probs: Optional[Tensor]) -> Dict[str, Tensor]:
        """Message passing over actor-actor edges, then the decoder (``EncodedModel.decode``)."""
        is_actor = ~is_element
        keep = is_actor[edge_index[0]] & is_actor[edge_index[1]]
        ei = edge_index[:, keep]
        src = ei[0]
        dst = ei[1]
        e = edge_features(node_poses, s0, ei, self.pos_scale, self.vel_scale, self.edge_velocity)
        for message_round in self.rounds:
            h = message_round(e, h, src, dst)
        probs = torch.zeros((0, 3), dtype=h.dtype, device=h.device)
        traj = self.decoder(h, s0, node_poses, ei, probs, is_element)
        traj = traj * is_actor.to(traj.dtype).reshape(-1, 1, 1)
        return _outputs(traj, edge_index.shape[1])


class ConstantVelocity(ScriptedModel):
    """No parameters: each node keeps its current node-frame velocity."""

    @torch.jit.export
    def decode(self, node_types: Tensor, node_poses: Tensor, past_states: Tensor, rasters: Tensor,
               edge_index: Tensor, edge_probs: Optional[Tensor], node_type_override: Optional[Tensor]
               ) -> Dict[str, Tensor]:
        self.check(node_types, node_poses, past_states, rasters, edge_index)
        s0 = past_states[:, -1, 0:4]
        steps = torch.arange(1, self.horizon + 1, dtype=s0.dtype, device=s0.device).reshape(1, -1, 1) * self.dt
        vel = s0[:, 2:4].unsqueeze(1).expand(-1, self.horizon, -1)
        pos = s0[:, 0:2].unsqueeze(1) + steps * vel
        return _outputs(torch.cat((pos, vel), dim=2), edge_index.shape[1])
