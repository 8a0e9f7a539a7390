"""TrafficGraphNet (paper section 3): encoder -> interaction GNN -> heads -> decoder.

Inputs are ``GraphBatch.to_tensors()`` (see ``tgn_ros.scene.graph_batch``):
node_types (N, 7) one-hot, node_poses (N, 3), past_states (N, T, 6) node frame, rasters
(N, C, H, W) uint8, edge_index (2, E) int64.  Outputs (``Dict[str, Tensor]``):

* ``traj``         (N, horizon, 4) future (position, velocity) in each node's own frame, metres
                   and m/s; step k is at t + (k + 1) * dt.  Elements are trained to stay still.
* ``edge_logits``  (E, 3) IGNORING / GOING / YIELDING logits (f_ip, eq. 4); zeros without
                   interaction types (rows 5, 7, 9 and 5b: ``ModelConfig.typed_interactions``)
* ``edge_probs``   (E, 3) the probabilities the decoder used: softmax(edge_logits) (detached
                   with ``cfg.detach_edge_probs``: no trajectory gradient into f_ip), or the
                   caller's override in ``decode``
* ``light_logits`` (N, 3) RED / YELLOW / GREEN logits (f_tl) for every node (the loss and the
                   postprocessing use light nodes only); zeros without light prediction
* with K = ``cfg.modes`` > 1 also ``mode_traj`` (N, K, horizon, 4), every mode's future (mode
                   order as the decoder made them, not sorted), and ``mode_logits`` (N, K); then
                   ``traj`` is the mode of the largest logit (``decoders.most_likely``), so every
                   reader of ``traj`` (the losses' interaction part, the path-based interaction
                   labels, the single-path outputs) sees the most likely future; with
                   ``cfg.mode_rollout`` "shared" also ``base_traj`` (N, horizon, 4), the shared
                   rollout's own path (trained as a single path; the outputs do not read it);
                   "anchored": the same, and that path is also mode 0 of ``mode_traj``.

Decoders (``cfg.decoder``: recgraph, rnn, mlp) are in ``tgn_ros.model.decoders``; the shared
input checks and node encoding step in ``tgn_ros.model.base``; ``tgn_ros.model.registry``
builds a model for a ``ModelConfig``.

``decode(..., edge_probs, node_type_override)`` runs the same model with the decoder's edge
probabilities replaced (E, 3) and/or node types replaced ((N,) int64 ``NodeType`` per node,
-1 = keep), for counterfactuals (paper 4.4: force "i yields to j", flip a red light to green).
``forward`` is ``decode(..., None, None)``; neither has side effects.  The override only
matters for the typed RecurrentGraphDecoder (the untyped one of rows 5 / 5b / 7 / 9 and the rnn /
mlp decoders do not read edge probabilities).  ``force_interaction`` builds such an override
for one actor pair (both directions, consistent labels).
"""
from __future__ import annotations

from typing import Dict, Optional, Tuple

import torch
from torch import Tensor, nn

from .base import NUM_INTERACTIONS, NUM_LIGHT_CLASSES, EncodedModel
from .blocks import GNNBlock, edge_features, mlp
from .config import ModelConfig
from .decoders import graph_decoder, mode_scorer, most_likely


# ------------------------------------------------------------------------------ interaction
class InteractionModule(nn.Module):
    """K untyped GNN blocks (eq. 2-3) over the initial edge features, then f_ip (eq. 4).

    ``head`` False (row 5b): the blocks only; edge_logits are zeros."""

    def __init__(self, edge_dim: int, hidden: int, edge_hidden: int, blocks: int, head: bool = True):
        super().__init__()
        dims = [edge_dim] + [edge_hidden] * blocks
        self.blocks = nn.ModuleList([GNNBlock(dims[k], hidden, edge_hidden) for k in range(blocks)])
        self.has_head = head
        self.edge_head = mlp(dims[-1], hidden, NUM_INTERACTIONS) if head else nn.Identity()

    def forward(self, h: Tensor, e: Tensor, src: Tensor, dst: Tensor) -> Tuple[Tensor, Tensor]:
        """h (N, hidden), e (E, edge_dim) -> (h^K (N, hidden), edge_logits (E, 3))."""
        dummy = e[:, 0:0]
        for block in self.blocks:
            e, h = block(e, h, src, dst, dummy)
        if not self.has_head:
            return h, torch.zeros((e.shape[0], 3), dtype=h.dtype, device=h.device)
        return h, self.edge_head(e)


class NoInteraction(nn.Module):
    """Interaction prediction removed (Table 3 rows 5, 7, 9): identity, zero edge logits."""

    def forward(self, h: Tensor, e: Tensor, src: Tensor, dst: Tensor) -> Tuple[Tensor, Tensor]:
        return h, torch.zeros((e.shape[0], 3), dtype=h.dtype, device=h.device)


class LightHead(nn.Module):
    """f_tl: 2-layer MLP on node embeddings -> (N, 3) RED / YELLOW / GREEN logits."""

    def __init__(self, hidden: int):
        super().__init__()
        self.net = mlp(hidden, hidden, NUM_LIGHT_CLASSES)

    def forward(self, h: Tensor) -> Tensor:
        return self.net(h)


class NoLightHead(nn.Module):
    def forward(self, h: Tensor) -> Tensor:
        return torch.zeros((h.shape[0], 3), dtype=h.dtype, device=h.device)


# ------------------------------------------------------------------------------ the model
class TrafficGraphNet(EncodedModel):
    """TrafficGraphNet and its Table 3 ablations (all selected by ``ModelConfig``)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg, "tgn")
        if cfg.interaction_prediction:
            self.interaction = InteractionModule(cfg.edge_dim, cfg.hidden, cfg.edge_hidden, cfg.gnn_blocks,
                                                 head=cfg.interaction_types)
        else:
            self.interaction = NoInteraction()
        self.light_head = LightHead(cfg.hidden) if cfg.light_prediction else NoLightHead()
        self.decoder = graph_decoder(cfg)
        self.mode_scorer = mode_scorer(cfg)
        self.modes = int(cfg.modes)
        self.shared_modes = self.modes > 1 and cfg.mode_rollout in ("shared", "anchored")
        self.anchored = self.modes > 1 and cfg.mode_rollout == "anchored"
        anchor = torch.zeros(self.modes)
        anchor[0] = float(cfg.anchor_logit) if self.anchored else 0.0
        self.register_buffer("anchor_logits", anchor, persistent=False)  # (K,) added to the mode logits
        self.detach_edge_probs = cfg.detach_edge_probs

    def predict(self, h: Tensor, s0: Tensor, is_element: Tensor, node_poses: Tensor, edge_index: Tensor,
                edge_probs: Optional[Tensor]) -> Dict[str, Tensor]:
        """Interaction GNN, heads and decoder on the encoded nodes (``EncodedModel.decode``)."""
        e0 = edge_features(node_poses, s0, edge_index, self.pos_scale, self.vel_scale, self.edge_velocity)
        h, edge_logits = self.interaction(h, e0, edge_index[0], edge_index[1])
        light_logits = self.light_head(h)
        probs = torch.softmax(edge_logits, dim=1)
        if self.detach_edge_probs:
            probs = probs.detach()
        if edge_probs is not None:
            if edge_probs.dim() != 2 or edge_probs.shape[0] != edge_index.shape[1] \
                    or edge_probs.shape[1] != 3:
                raise ValueError("edge_probs override must be (E, 3)")
            probs = edge_probs.to(h.dtype)
        traj = self.decoder(h, s0, node_poses, edge_index, probs, is_element)
        if self.modes > 1:
            base = traj[:, 0]
            if self.shared_modes and not self.anchored:  # (N, 1 + K, T, 4): the rollout's own path, then the modes
                traj = traj[:, 1:]
            mode_logits = self.mode_scorer(h, traj)
            if self.anchored:
                mode_logits = mode_logits + self.anchor_logits.to(mode_logits.dtype)
            out = {"traj": most_likely(traj, mode_logits), "edge_logits": edge_logits, "edge_probs": probs,
                   "light_logits": light_logits, "mode_traj": traj, "mode_logits": mode_logits}
            if self.shared_modes:
                out["base_traj"] = base
            return out
        return {"traj": traj, "edge_logits": edge_logits, "edge_probs": probs, "light_logits": light_logits}


_CONVERSE = {0: 0, 1: 2, 2: 1}  # IGNORING <-> IGNORING, GOING <-> YIELDING


def force_interaction(edge_index: Tensor, edge_probs: Tensor, i: int, j: int, interaction: int) -> Tensor:
    """Copy of ``edge_probs`` (E, 3) with edge i -> j set one-hot to ``interaction`` and edge
    j -> i to the converse (i YIELDING to j means j is GOING ahead of i).  Node indices i, j.

    Raises ValueError when the graph has neither edge.
    """
    if int(interaction) not in _CONVERSE:
        raise ValueError(f"interaction must be 0 (IGNORING), 1 (GOING) or 2 (YIELDING), got {interaction}")
    out = edge_probs.detach().clone()
    src, dst = edge_index[0], edge_index[1]
    fwd = (src == i) & (dst == j)
    back = (src == j) & (dst == i)
    if not bool(fwd.any()) and not bool(back.any()):
        raise ValueError(f"no edge between nodes {i} and {j}")
    eye = torch.eye(3, dtype=out.dtype)
    out[fwd] = eye[int(interaction)]
    out[back] = eye[_CONVERSE[int(interaction)]]
    return out
