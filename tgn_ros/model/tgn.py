"""TrafficGraphNet (paper section 3): encoder -> interaction GNN -> heads -> decoder.

Inputs are ``GraphBatch.to_tensors()`` (see ``tgn_ros.graph_batch``):
node_types (N, 7) one-hot, node_poses (N, 3), past_states (N, T, 6) node frame, rasters
(N, C, H, W) uint8, edge_index (2, E) int64.  Outputs (``Dict[str, Tensor]``):

* ``traj``         (N, horizon, 4) future (position, velocity) in each node's own frame, metres
                   and m/s; step k is at t + (k + 1) * dt.  Elements are trained to stay still.
* ``edge_logits``  (E, 3) IGNORING / GOING / YIELDING logits (f_ip, eq. 4); zeros without
                   interaction prediction
* ``edge_probs``   (E, 3) the probabilities the decoder used: softmax(edge_logits), or the
                   caller's override in ``decode``
* ``light_logits`` (N, 3) RED / YELLOW / GREEN logits (f_tl) for every node (the loss and the
                   postprocessing use light nodes only); zeros without light prediction

Decoders (``cfg.decoder``), all predicting *deltas* from the previous state, with a
kinematic prior so a zero head output means constant velocity (stable, sensible rollouts at
initialisation; the head learns accelerations and corrections):
``v_k = v_{k-1} + vel_scale * out_v``, ``p_k = p_{k-1} + dt (v_{k-1} + v_k) / 2 + pos_scale * out_p``.
Without ``use_velocity`` the head predicts positions only, ``p_k = p_{k-1} + pos_scale * out_p``
and ``v_k = (p_k - p_{k-1}) / dt`` (no velocity, hence no kinematic prior, in that ablation).

* ``recgraph`` RecurrentGraphDecoder (eq. 5-6): per step, edge features from the current
  states (elements keep their initial state), N typed GNN blocks (weighted by edge_probs;
  untyped single edge model without interaction prediction), then a GRU cell r(s_{k-1}, h)
  gives the next hidden and a 2-layer head the state delta.
* ``rnn`` GRU-cell rollout per node, no message passing.
* ``mlp`` one shot: 2-layer MLP -> (horizon, D) deltas, cumulated.

``decode(..., edge_probs, node_type_override)`` runs the same model with the decoder's edge
probabilities replaced (E, 3) and/or node types replaced ((N,) int64 ``NodeType`` per node,
-1 = keep), for counterfactuals (paper 4.4: force "i yields to j", flip a red light to green).
``forward`` is ``decode(..., None, None)``; neither has side effects.  The override only
matters for the typed RecurrentGraphDecoder (the untyped one of rows 5 / 7 / 9 and the rnn /
mlp decoders do not read edge probabilities).  ``force_interaction`` builds such an override
for one actor pair (both directions, consistent labels).
"""
from __future__ import annotations

from typing import Dict, List, Optional, Tuple

import torch
from torch import Tensor, nn

from .blocks import (GNNBlock, StepWeights, TypedGNNBlock, edge_features, edge_frames, frame_edge_features, mlp,
                     step_block, step_block_nodes)
from .config import ModelConfig
from .encoders import NodeEncoder, prepare_states

NUM_NODE_TYPES = 7
NUM_INTERACTIONS = 3
NUM_LIGHT_CLASSES = 3
# (TorchScript cannot read module-level ints inside scripted code: literals 7 / 3 there)


# ------------------------------------------------------------------------------ shared helpers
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


class ScriptedModel(nn.Module):
    """What every exported model shares (TrafficGraphNet, the baselines): the input-shape constants
    from ``ModelConfig``, ``check`` on them, and ``forward`` = ``decode(..., None, None)``.
    Subclasses implement ``decode`` (``@torch.jit.export``) with the signature below."""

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


def state_transition(use_velocity: bool, pos_scale: float, vel_scale: float, dt: float
                     ) -> Tuple[Tensor, Tensor, Tensor]:
    """The decoders' state update as matrices: ``(A (4, 4), B (D, 4), in_scale (4,))``.

    ``step_state``: next = prev A + out B for a node-frame state prev (M, 4) and a head output of
    deltas out (M, D), i.e. (module docstring) with velocity v' = v + vel_scale out_v,
    p' = p + dt v + (dt / 2) vel_scale out_v + pos_scale out_p; without it p' = p + pos_scale out_p,
    v' = pos_scale out_p / dt.  Recurrent-module input: s * in_scale (velocity zeroed
    without use_velocity).
    """
    eye = torch.eye(2)
    zero = torch.zeros(2, 2)
    if use_velocity:
        a = torch.cat((torch.cat((eye, zero), 1), torch.cat((dt * eye, eye), 1)), 0)
        b = torch.cat((torch.cat((pos_scale * eye, zero), 1),
                       torch.cat((0.5 * dt * vel_scale * eye, vel_scale * eye), 1)), 0)
        v_in = 1.0 / vel_scale
    else:
        a = torch.cat((torch.cat((eye, zero), 1), torch.cat((zero, zero), 1)), 0)
        b = torch.cat((pos_scale * eye, (pos_scale / dt) * eye), 1)
        v_in = 0.0
    return a, b, torch.tensor([1.0 / pos_scale, 1.0 / pos_scale, v_in, v_in])


def register_state_transition(module: nn.Module, cfg: ModelConfig) -> None:
    """``state_transition`` of ``cfg`` as non-persistent buffers step_a / step_b / state_scale
    (not in the state dict: derived from the config).  They are made in the default dtype: a
    float64 model should be built under ``torch.set_default_dtype(torch.float64)``, not
    converted with ``.double()`` (which keeps 1 / pos_scale rounded to float32)."""
    a, b, scale = state_transition(cfg.use_velocity, float(cfg.pos_scale), float(cfg.vel_scale), float(cfg.dt))
    module.register_buffer("step_a", a, persistent=False)
    module.register_buffer("step_b", b, persistent=False)
    module.register_buffer("state_scale", scale, persistent=False)


def step_state(prev: Tensor, out: Tensor, step_a: Tensor, step_b: Tensor) -> Tensor:
    """Next node-frame state (M, 4) from the previous (M, 4) and a head output (M, D) of deltas
    (``state_transition``: constant velocity when ``out`` is zero)."""
    return torch.addmm(prev.matmul(step_a), out, step_b)


def small_init_(layer: nn.Linear, gain: float = 0.1) -> None:
    """Shrink an output layer so initial deltas are small (stable rollouts at init)."""
    with torch.no_grad():
        layer.weight.mul_(gain)
        layer.bias.zero_()


# ------------------------------------------------------------------------------ interaction
class InteractionModule(nn.Module):
    """K untyped GNN blocks (eq. 2-3) over the initial edge features, then f_ip (eq. 4)."""

    def __init__(self, edge_dim: int, hidden: int, edge_hidden: int, blocks: int):
        super().__init__()
        dims = [edge_dim] + [edge_hidden] * blocks
        self.blocks = nn.ModuleList([GNNBlock(dims[k], hidden, edge_hidden) for k in range(blocks)])
        self.edge_head = mlp(dims[-1], hidden, NUM_INTERACTIONS)

    def forward(self, h: Tensor, e: Tensor, src: Tensor, dst: Tensor) -> Tuple[Tensor, Tensor]:
        """h (N, hidden), e (E, edge_dim) -> (h^K (N, hidden), edge_logits (E, 3))."""
        dummy = e[:, 0:0]
        for block in self.blocks:
            e, h = block(e, h, src, dst, dummy)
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


# ------------------------------------------------------------------------------ decoders
class RecurrentGraphDecoder(nn.Module):
    """Paper eq. 5-6.  forward(h, s0, node_poses, edge_index, probs, is_element) -> (N, T, 4).

    The last of the N blocks runs ``nodes_only`` (its edge embeddings are never read).  The
    rollout runs the blocks through ``step_block`` / ``step_block_nodes`` on ``StepWeights``
    prepared once per forward, the edge geometry once (``edge_frames``), and the head's output
    layer folded into the state update (``state_transition``): the same function as the
    blocks' own ``forward`` / ``nodes_only`` per step, in about a third of the operations.
    """

    def __init__(self, cfg: ModelConfig, typed: bool):
        super().__init__()
        dims = [cfg.edge_dim] + [cfg.edge_hidden] * cfg.decoder_blocks
        blocks: List[nn.Module] = []
        for n in range(cfg.decoder_blocks):
            if typed:
                blocks.append(TypedGNNBlock(dims[n], cfg.hidden, cfg.edge_hidden, NUM_INTERACTIONS))
            else:
                blocks.append(GNNBlock(dims[n], cfg.hidden, cfg.edge_hidden))
        self.blocks = nn.ModuleList(blocks[:-1])
        self.last = nn.ModuleList(blocks[-1:])
        self.gru = nn.GRUCell(4, cfg.hidden)
        self.head = mlp(cfg.hidden, cfg.hidden, cfg.state_dim)
        small_init_(self.head[2])
        register_state_transition(self, cfg)
        self.horizon = cfg.horizon
        self.edge_velocity = cfg.edge_velocity
        self.pos_scale = float(cfg.pos_scale)
        self.vel_scale = float(cfg.vel_scale)

    def forward(self, h: Tensor, s0: Tensor, node_poses: Tensor, edge_index: Tensor, probs: Tensor,
                is_element: Tensor) -> Tensor:
        src = edge_index[0]
        dst = edge_index[1]
        n = h.shape[0]
        frames = edge_frames(node_poses, edge_index, self.pos_scale, self.vel_scale)
        mid: List[StepWeights] = []
        for block in self.blocks:
            mid.append(block.prepare(probs, dst, n))
        last: List[StepWeights] = []
        for block in self.last:
            last.append(block.prepare(probs, dst, n))
        w1_t = self.head[0].weight.t()
        b1 = self.head[0].bias
        w2_b = self.head[2].weight.t().matmul(self.step_b)  # head output layer -> state update
        b2_b = self.head[2].bias.matmul(self.step_b)
        fixed = is_element.unsqueeze(1)
        s = s0
        out: List[Tensor] = []
        for _ in range(self.horizon):
            e = frame_edge_features(frames, torch.where(fixed, s0, s), src, dst, self.edge_velocity)
            for w in mid:
                e, h = step_block(w, e, h, src, dst)
            for w in last:
                h = step_block_nodes(w, e, h, src, dst)
            h = self.gru(s * self.state_scale, h)
            s = torch.addmm(torch.addmm(b2_b, s, self.step_a), torch.relu(torch.addmm(b1, h, w1_t)), w2_b)
            out.append(s)
        return torch.stack(out, dim=1)


class RNNDecoder(nn.Module):
    """GRU-cell rollout per node (Table 3 rows 6, 7), no message passing."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.gru = nn.GRUCell(4, cfg.hidden)
        self.head = mlp(cfg.hidden, cfg.hidden, cfg.state_dim)
        small_init_(self.head[2])
        register_state_transition(self, cfg)
        self.horizon = cfg.horizon

    def forward(self, h: Tensor, s0: Tensor, node_poses: Tensor, edge_index: Tensor, probs: Tensor,
                is_element: Tensor) -> Tensor:
        s = s0
        out: List[Tensor] = []
        for _ in range(self.horizon):
            h = self.gru(s * self.state_scale, h)
            s = step_state(s, self.head(h), self.step_a, self.step_b)
            out.append(s)
        return torch.stack(out, dim=1)


class MLPDecoder(nn.Module):
    """One-shot 2-layer MLP -> (N, T, D) deltas, cumulated (Table 3 rows 8, 9)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.head = mlp(cfg.hidden, cfg.hidden, cfg.horizon * cfg.state_dim)
        small_init_(self.head[2])
        self.horizon = cfg.horizon
        self.state_dim = cfg.state_dim
        self.dt = float(cfg.dt)
        self.use_velocity = cfg.use_velocity
        self.pos_scale = float(cfg.pos_scale)
        self.vel_scale = float(cfg.vel_scale)

    def forward(self, h: Tensor, s0: Tensor, node_poses: Tensor, edge_index: Tensor, probs: Tensor,
                is_element: Tensor) -> Tensor:
        d = self.head(h).reshape(h.shape[0], self.horizon, self.state_dim)
        dp = d[:, :, 0:2] * self.pos_scale
        if self.use_velocity:
            v0 = s0[:, 2:4].unsqueeze(1)
            vel = v0 + torch.cumsum(d[:, :, 2:4] * self.vel_scale, dim=1)
            prev_vel = torch.cat((v0, vel[:, :-1]), dim=1)
            dp = dp + (0.5 * self.dt) * (prev_vel + vel)
        else:
            vel = dp / self.dt
        pos = s0[:, 0:2].unsqueeze(1) + torch.cumsum(dp, dim=1)
        return torch.cat((pos, vel), dim=2)


def make_decoder(cfg: ModelConfig) -> nn.Module:
    if cfg.decoder == "recgraph":
        return RecurrentGraphDecoder(cfg, typed=cfg.interaction_prediction)
    if cfg.decoder == "rnn":
        return RNNDecoder(cfg)
    return MLPDecoder(cfg)


# ------------------------------------------------------------------------------ the model
class TrafficGraphNet(ScriptedModel):
    """TrafficGraphNet and its Table 3 ablations (all selected by ``ModelConfig``)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__(cfg)
        if cfg.model_kind != "tgn":
            raise ValueError(f"TrafficGraphNet needs model_kind 'tgn', got {cfg.model_kind!r}")
        self.encoder = NodeEncoder(cfg.hidden, NUM_NODE_TYPES, cfg.raster_channels, cfg.raster_height,
                                   cfg.raster_width, cfg.cnn_layers, cfg.cnn_channels)
        if cfg.interaction_prediction:
            self.interaction = InteractionModule(cfg.edge_dim, cfg.hidden, cfg.edge_hidden, cfg.gnn_blocks)
        else:
            self.interaction = NoInteraction()
        self.light_head = LightHead(cfg.hidden) if cfg.light_prediction else NoLightHead()
        self.decoder = make_decoder(cfg)

    @torch.jit.export
    def decode(self, node_types: Tensor, node_poses: Tensor, past_states: Tensor, rasters: Tensor,
               edge_index: Tensor, edge_probs: Optional[Tensor], node_type_override: Optional[Tensor]
               ) -> Dict[str, Tensor]:
        """Forward with optional overrides: edge_probs (E, 3) for the decoder, node types (N,)."""
        self.check(node_types, node_poses, past_states, rasters, edge_index)
        types = apply_type_override(node_types, node_type_override)
        is_element = types[:, 0] < 0.5
        s0 = past_states[:, -1, 0:4]
        h = self.encoder(types, prepare_states(past_states, self.use_velocity, self.pos_scale, self.vel_scale),
                         rasters)
        e0 = edge_features(node_poses, s0, edge_index, self.pos_scale, self.vel_scale, self.edge_velocity)
        h, edge_logits = self.interaction(h, e0, edge_index[0], edge_index[1])
        light_logits = self.light_head(h)
        probs = torch.softmax(edge_logits, dim=1)
        if edge_probs is not None:
            if edge_probs.dim() != 2 or edge_probs.shape[0] != edge_index.shape[1] \
                    or edge_probs.shape[1] != 3:
                raise ValueError("edge_probs override must be (E, 3)")
            probs = edge_probs.to(h.dtype)
        traj = self.decoder(h, s0, node_poses, edge_index, probs, is_element)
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


def build_model(cfg: ModelConfig) -> nn.Module:
    """The model for ``cfg.model_kind`` (tgn, rasternet, spagnn, constvel), randomly initialised."""
    if cfg.model_kind == "tgn":
        return TrafficGraphNet(cfg)
    from . import baselines

    if cfg.model_kind == "rasternet":
        return baselines.RasterNet(cfg)
    if cfg.model_kind == "spagnn":
        return baselines.SpAGNN(cfg)
    if cfg.model_kind == "constvel":
        return baselines.ConstantVelocity(cfg)
    raise ValueError(f"unknown model_kind {cfg.model_kind!r}")
