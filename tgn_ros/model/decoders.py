"""Trajectory decoders: node embeddings h (N, hidden) and current node-frame states s0 (N, 4)
-> ``traj`` (N, horizon, 4) future (position, velocity) in each node's own frame.

All predict *deltas* from the previous state, with a kinematic prior so a zero head output
means constant velocity (stable, sensible rollouts at initialisation; the head learns
accelerations and corrections):
``v_k = v_{k-1} + vel_scale * out_v``, ``p_k = p_{k-1} + dt (v_{k-1} + v_k) / 2 + pos_scale * out_p``.
Without ``use_velocity`` the head predicts positions only, ``p_k = p_{k-1} + pos_scale * out_p``
and ``v_k = (p_k - p_{k-1}) / dt`` (no velocity, hence no kinematic prior, in that ablation).

* ``RecurrentGraphDecoder`` (``cfg.decoder`` "recgraph", eq. 5-6): per step, edge features from
  the current states (elements keep their initial state), N typed GNN blocks (weighted by
  edge_probs; untyped blocks without interaction prediction), then a GRU cell r(s_{k-1}, h)
  gives the next hidden and a 2-layer head the state delta.
* ``RNNDecoder`` ("rnn"): GRU-cell rollout per node, no message passing.
* ``MLPDecoder`` ("mlp"): one shot, 2-layer MLP -> (horizon, D) deltas, cumulated.

Every decoder has ``forward(h, s0, node_poses (N, 3), edge_index (2, E), probs (E, 3),
is_element (N,)) -> (N, horizon, 4)``; the graph-free ones ignore the graph arguments.
``graph_decoder`` picks TrafficGraphNet's decoder, ``plain_decoder`` a baseline's (no graph).

K modes (``cfg.modes`` > 1, RecurrentGraphDecoder only), ``cfg.mode_rollout``:

* "joint": ``forward`` returns (N, K, horizon, 4).  The graph is rolled out K times at once, as K
  copies of it side by side (node i of mode m is row m N + i; mode m's edges join mode m's
  nodes, so an actor's mode m interacts with the mode m of its neighbours); the GRU, the GNN
  blocks and the head's first layer are shared, each mode has its own learned start offset
  ``mode_embed`` (K, hidden) added to h and its own output layer (the head's last Linear has
  K * D outputs, mode m reads rows m D .. m D + D).  K times the single-path cost.
* "shared": ``forward`` returns (N, 1 + K, horizon, 4): row 0 the single-path rollout (head,
  message passing and state feedback exactly as with K = 1), rows 1.. the K modes, each
  integrated from the same state update with its own output layer (``mode_out_weight``
  (K D, hidden), ``mode_out_bias`` (K D,)) on the rollout's hidden activations of every step:
  the modes do not feed back into the rollout, so the cost is about the single path's.
* "anchored": as "shared" with K - 1 mode output layers: ``forward`` returns (N, K, horizon, 4),
  row 0 the rollout's own path (mode 0), rows 1.. the K - 1 modes.

``ModeScorer`` gives one logit per mode from h and the mode's positions.  With K = 1 the module,
its parameters and its arithmetic are those of the single-path decoder.
"""
from __future__ import annotations

from typing import List, Tuple

import torch
from torch import Tensor, nn

from .base import NUM_INTERACTIONS
from .blocks import GNNBlock, StepWeights, TypedGNNBlock, edge_frames, frame_edge_features, mlp, step_block, \
    step_block_nodes
from .config import ModelConfig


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


class RecurrentGraphDecoder(nn.Module):
    """Paper eq. 5-6.  forward(h, s0, node_poses, edge_index, probs, is_element) -> (N, T, 4).

    The rollout runs the blocks through ``step_block`` on ``StepWeights`` prepared once per
    forward (the last of the N blocks through ``step_block_nodes``: its edge embeddings are
    never read), the edge geometry once (``edge_frames``), and the head's output layer folded
    into the state update (``state_transition``): per step, the function of each block's
    definition (edge model, sum aggregation, node model), in about a third of the operations.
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
        self.modes = int(cfg.modes)
        self.shared = self.modes > 1 and cfg.mode_rollout in ("shared", "anchored")
        # output layers of modes beside the rollout's own path: K, or K - 1 when that path is mode 0
        self.mode_heads = self.modes - 1 if self.modes > 1 and cfg.mode_rollout == "anchored" else self.modes
        self.copies = 1 if self.shared else self.modes  # copies of the graph rolled out
        self.head = mlp(cfg.hidden, cfg.hidden, self.copies * cfg.state_dim)
        small_init_(self.head[2])
        # what the other rollouts read, else never read and not in the state dict (TorchScript
        # compiles every branch)
        if self.copies > 1:  # each mode's start offset of the hidden state (K, hidden)
            self.mode_embed = nn.Parameter(0.1 * torch.randn(self.modes, cfg.hidden))
        else:
            self.register_buffer("mode_embed", torch.zeros(1, cfg.hidden), persistent=False)
        if self.shared:  # the K modes' output layers, initialised like the head's
            out = nn.Linear(cfg.hidden, self.mode_heads * cfg.state_dim)
            small_init_(out)
            self.mode_out_weight = nn.Parameter(out.weight.detach().clone())
            self.mode_out_bias = nn.Parameter(out.bias.detach().clone())
        else:
            self.register_buffer("mode_out_weight", torch.zeros(0, cfg.hidden), persistent=False)
            self.register_buffer("mode_out_bias", torch.zeros(0), persistent=False)
        register_state_transition(self, cfg)
        self.horizon = cfg.horizon
        self.edge_velocity = cfg.edge_velocity
        self.pos_scale = float(cfg.pos_scale)
        self.vel_scale = float(cfg.vel_scale)

    def forward(self, h: Tensor, s0: Tensor, node_poses: Tensor, edge_index: Tensor, probs: Tensor,
                is_element: Tensor) -> Tensor:
        """(N, T, 4) futures; with K modes (N, K, T, 4) ("joint", "anchored") or (N, 1 + K, T, 4)
        ("shared"), module docstring."""
        k = self.copies
        n = h.shape[0]
        if k > 1:  # the graph K times side by side: node i of mode m is row m N + i
            shift = torch.arange(k, dtype=edge_index.dtype, device=edge_index.device) * n
            edge_index = edge_index.repeat(1, k) + shift.repeat_interleave(edge_index.shape[1]).unsqueeze(0)
            h = (h.unsqueeze(0) + self.mode_embed.to(h.dtype).unsqueeze(1)).reshape(k * n, h.shape[1])
            s0, node_poses, probs, is_element = s0.repeat(k, 1), node_poses.repeat(k, 1), probs.repeat(k, 1), \
                is_element.repeat(k)
        src = edge_index[0]
        dst = edge_index[1]
        frames = edge_frames(node_poses, edge_index, self.pos_scale, self.vel_scale)
        mid: List[StepWeights] = []
        for block in self.blocks:
            mid.append(block.prepare(probs, dst, k * n))
        last: List[StepWeights] = []
        for block in self.last:
            last.append(block.prepare(probs, dst, k * n))
        w1_t = self.head[0].weight.t()
        b1 = self.head[0].bias
        if k > 1:  # per mode its output layer folded into the state update: (K, hidden, 4), (K, 1, 4)
            d = self.head[2].weight.shape[0] // k
            w2_b = self.head[2].weight.reshape(k, d, w1_t.shape[1]).transpose(1, 2).matmul(self.step_b)
            b2_b = self.head[2].bias.reshape(k, 1, d).matmul(self.step_b)
        else:
            w2_b = self.head[2].weight.t().matmul(self.step_b)  # head output layer -> state update
            b2_b = self.head[2].bias.matmul(self.step_b)
        km = self.mode_heads
        if self.shared:  # the modes' output layers folded into the state update, (K, hidden, 4), (K, 1, 4)
            dm = self.mode_out_weight.shape[0] // km
            wm_b = self.mode_out_weight.reshape(km, dm, w1_t.shape[1]).transpose(1, 2).matmul(self.step_b)
            bm_b = self.mode_out_bias.reshape(km, 1, dm).matmul(self.step_b)
            sm = s0.unsqueeze(0).repeat(km, 1, 1)  # (K, N, 4)
        else:
            wm_b = bm_b = sm = s0.new_zeros((0,))
        modes: List[Tensor] = []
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
            if k > 1:
                hidden = torch.relu(torch.addmm(b1, h, w1_t)).reshape(k, n, w1_t.shape[1])
                s = torch.baddbmm(b2_b + s.matmul(self.step_a).reshape(k, n, 4), hidden, w2_b).reshape(k * n, 4)
            else:
                hidden = torch.relu(torch.addmm(b1, h, w1_t))
                if self.shared:  # every mode from the previous state of its own, the rollout's activations
                    sm = torch.baddbmm(bm_b + sm.matmul(self.step_a), hidden.unsqueeze(0).expand(km, n, hidden.shape[1]),
                                       wm_b)
                    modes.append(sm)
                s = torch.addmm(torch.addmm(b2_b, s, self.step_a), hidden, w2_b)
            out.append(s)
        if k > 1:
            return torch.stack(out, dim=1).reshape(k, n, self.horizon, 4).transpose(0, 1)
        if self.shared:
            return torch.cat((torch.stack(out, dim=1).unsqueeze(1), torch.stack(modes, dim=2).transpose(0, 1)), dim=1)
        return torch.stack(out, dim=1)


class ModeScorer(nn.Module):
    """One logit per mode: a 2-layer MLP on [h, the mode's positions / pos_scale].

    forward(h (N, hidden), mode_traj (N, K, T, 4)) -> (N, K).  The positions are read detached:
    the mode loss trains the scorer (and through h the encoder), it does not move the paths.  The
    output layer starts at zero, so a new scorer gives every mode the same logit."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.net = mlp(cfg.hidden + 2 * cfg.horizon, cfg.hidden, 1)
        with torch.no_grad():
            self.net[2].weight.zero_()
            self.net[2].bias.zero_()
        self.pos_scale = float(cfg.pos_scale)

    def forward(self, h: Tensor, mode_traj: Tensor) -> Tensor:
        n, k = mode_traj.shape[0], mode_traj.shape[1]
        pos = mode_traj[:, :, :, 0:2].detach().reshape(n, k, 2 * mode_traj.shape[2]) / self.pos_scale
        x = torch.cat((h.unsqueeze(1).expand(n, k, h.shape[1]), pos), dim=2)
        return self.net(x).squeeze(2)


class NoModeScorer(nn.Module):
    """A single-path model's scorer: logit 0 for its one mode, (N, 1)."""

    def forward(self, h: Tensor, mode_traj: Tensor) -> Tensor:
        return torch.zeros((h.shape[0], 1), dtype=h.dtype, device=h.device)


def mode_scorer(cfg: ModelConfig) -> nn.Module:
    """``ModeScorer`` with K > 1 modes, else ``NoModeScorer`` (no parameters)."""
    return ModeScorer(cfg) if cfg.modes > 1 else NoModeScorer()


def most_likely(mode_traj: Tensor, mode_logits: Tensor) -> Tensor:
    """(N, T, 4): each node's mode of the largest logit (the first on a tie) of mode_traj
    (N, K, T, 4), mode_logits (N, K)."""
    best = torch.argmax(mode_logits, dim=1)
    return mode_traj[torch.arange(mode_traj.shape[0], device=mode_traj.device), best]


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


def graph_decoder(cfg: ModelConfig) -> nn.Module:
    """TrafficGraphNet's decoder for ``cfg.decoder``: typed RecurrentGraphDecoder with interaction
    types (``cfg.typed_interactions``), untyped without, or one of the graph-free decoders."""
    if cfg.decoder == "recgraph":
        return RecurrentGraphDecoder(cfg, typed=cfg.typed_interactions)
    return plain_decoder(cfg)


def plain_decoder(cfg: ModelConfig) -> nn.Module:
    """A decoder without message passing ("rnn" or "mlp"; ValueError otherwise)."""
    if cfg.decoder == "rnn":
        return RNNDecoder(cfg)
    if cfg.decoder == "mlp":
        return MLPDecoder(cfg)
    raise ValueError(f"ModelConfig.decoder: {cfg.model_kind} supports 'rnn' or 'mlp', got {cfg.decoder!r}")
