"""Graph building blocks on plain tensors (graph_nets / MetaLayer style), TorchScript-safe.

Graph: N nodes with embeddings ``h`` (N, H); E directed edges ``edge_index`` (2, E), row 0 =
source i, row 1 = destination j (information flows i -> j); edge embeddings ``e`` (E, F).

* Aggregation is a sum over incoming edges with ``index_add_`` (an empty edge set gives zeros,
  no branch needed).
* ``EdgeModel`` is the 2-layer MLP f(e_ij, h_i, h_j).  Its first layer is applied in the
  decomposed form ``W_e e + (W_s h)[src] + (W_d h)[dst] + b`` (exactly the same function as a
  Linear over the concatenation) so the H x H products run per node, not per edge; that is why
  it takes ``(e, h, src, dst)`` rather than gathered ``(e, h_src, h_dst)``.
* The node model normalises its output with LayerNorm: with sum aggregation over up to ~80
  neighbours this keeps node embeddings bounded whatever the degree.  Edge outputs are left
  linear, so a block whose edge embeddings are not read again (the last block of a decoder
  step) can sum the hidden activations first and apply the output layer per node
  (``EdgeModel.aggregated``, ``step_block_nodes``; same function, ~1/3 less work).
* The decoder runs every block on ``StepWeights`` (``prepare`` once per rollout, then
  ``step_block`` per step); the per-step definition they implement (edge model, aggregate,
  node model) is the reference of the model tests.
* ``TypedEdgeModel`` (paper eq. 5): P edge models, outputs weighted by the edge-type
  probabilities (E, P) and summed.

Edge features (paper 3.2): relative position and velocity of the SOURCE node expressed in the
DESTINATION node's frame, from node poses and node-frame states (see ``edge_features``),
divided by ``pos_scale`` (m) and ``vel_scale`` (m/s) so typical values are O(1).
"""

from typing import List, NamedTuple, Tuple

import torch
from torch import Tensor, nn


def mlp(in_dim: int, hidden: int, out_dim: int) -> nn.Sequential:
    """2-layer MLP: Linear -> ReLU -> Linear."""
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, out_dim))


# ------------------------------------------------------------------------------------ frames
class EdgeFrames(NamedTuple):
    """Loop-invariant geometry of one graph for ``frame_edge_features`` (``edge_frames``).

    States are handled as (N, 2, 2) row pairs [[px, py], [vx, vy]]; a node-frame row ``v`` is
    ``v @ rot_t`` in the map frame and a map-frame row ``m`` is ``m @ rot`` in the node frame.
    """
    rot_t: Tensor   # (N, 2, 2) node -> map rotation of every node, transposed (row form)
    rot_dst: Tensor  # (E, 2, 2) map -> node rotation of each edge's destination (row form)
    offset: Tensor   # (N, 2, 2) [[x, y], [0, 0]]: the node frame's map position
    scale: Tensor    # (1, 2, 2) [[pos_scale] * 2, [vel_scale] * 2] (divisors: exact in any dtype)


def edge_frames(node_poses: Tensor, edge_index: Tensor, pos_scale: float, vel_scale: float) -> EdgeFrames:
    """node_poses (N, 3) map-frame (x, y, heading), edge_index (2, E) -> ``EdgeFrames``.

    Node frame: y-axis along the heading, x to the right, so x_hat = (sin h, -cos h) and
    y_hat = (cos h, sin h) in map coordinates (``tgn_ros.geometry``): map = M v with
    M = [[sin h, cos h], [-cos h, sin h]], node = M^T m.
    """
    c = torch.cos(node_poses[:, 2])
    s = torch.sin(node_poses[:, 2])
    rot = torch.stack((torch.stack((s, c), dim=1), torch.stack((-c, s), dim=1)), dim=1)  # (N, 2, 2) M
    offset = torch.cat((node_poses[:, 0:2].unsqueeze(1), torch.zeros_like(node_poses[:, 0:2]).unsqueeze(1)), dim=1)
    ones = torch.ones((1, 1, 2), dtype=node_poses.dtype, device=node_poses.device)
    scale = torch.cat((ones * pos_scale, ones * vel_scale), dim=1)
    return EdgeFrames(rot.transpose(1, 2), rot.index_select(0, edge_index[1]), offset, scale)


def frame_edge_features(frames: EdgeFrames, states: Tensor, src: Tensor, dst: Tensor,
                        with_velocity: bool) -> Tensor:
    """Relative state of each edge's source in its destination's frame.

    states (N, 4) node-frame (position, velocity) of every node; src / dst (E,) the edge ends.
    Returns (E, 4) = [dx, dy] / pos_scale ++ [dvx, dvy] / vel_scale, or (E, 2) without velocity.
    """
    in_map = torch.baddbmm(frames.offset, states.reshape(-1, 2, 2), frames.rot_t)  # (N, 2, 2)
    diff = in_map.index_select(0, src) - in_map.index_select(0, dst)  # (E, 2, 2)
    rel = torch.bmm(diff, frames.rot_dst) / frames.scale
    if not with_velocity:
        return rel[:, 0, :]
    return rel.reshape(-1, 4)


def edge_features(node_poses: Tensor, states: Tensor, edge_index: Tensor, pos_scale: float,
                  vel_scale: float, with_velocity: bool) -> Tensor:
    """``frame_edge_features`` of node_poses (N, 3), states (N, 4), edge_index (2, E) -> (E, 4 | 2)."""
    return frame_edge_features(edge_frames(node_poses, edge_index, pos_scale, vel_scale), states,
                               edge_index[0], edge_index[1], with_velocity)


def aggregate(messages: Tensor, dst: Tensor, num_nodes: int) -> Tensor:
    """Sum of incoming messages (E, F) per destination node -> (N, F)."""
    out = torch.zeros((num_nodes, messages.shape[1]), dtype=messages.dtype, device=messages.device)
    return out.index_add_(0, dst, messages)


# ------------------------------------------------------------------------------------ models
class EdgeWeights(NamedTuple):
    """The weights of P edge models stacked along the hidden axis (P = 1 for ``EdgeModel``)."""
    w_src: Tensor  # (P * He, node_dim)
    w_dst: Tensor  # (P * He, node_dim)
    w_e: Tensor    # (P * He, edge_in)
    b_e: Tensor    # (P * He,)
    w_out: Tensor  # (He, P * He)  [W_out_1 .. W_out_P]
    b_out: Tensor  # (P, He)


class EdgeModel(nn.Module):
    """e'_ij = MLP([e_ij, h_i, h_j]) (2 layers), first layer decomposed per node (exact)."""

    def __init__(self, edge_in: int, node_dim: int, hidden: int):
        super().__init__()
        self.lin_e = nn.Linear(edge_in, hidden)
        self.lin_src = nn.Linear(node_dim, hidden, bias=False)
        self.lin_dst = nn.Linear(node_dim, hidden, bias=False)
        self.lin_out = nn.Linear(hidden, hidden)

    def hidden_act(self, e: Tensor, h: Tensor, src: Tensor, dst: Tensor) -> Tensor:
        """First layer + ReLU -> (E, hidden)."""
        f = torch.nn.functional
        gathered = f.linear(h, self.lin_src.weight, self.lin_e.bias).index_select(0, src) \
            + self.lin_dst(h).index_select(0, dst)  # bias added per node, not per edge
        return torch.relu(torch.addmm(gathered, e, self.lin_e.weight.t()))

    def forward(self, e: Tensor, h: Tensor, src: Tensor, dst: Tensor) -> Tensor:
        """e (E, edge_in), h (N, node_dim), src/dst (E,) -> (E, hidden)."""
        return self.lin_out(self.hidden_act(e, h, src, dst))

    def aggregated(self, e: Tensor, h: Tensor, src: Tensor, dst: Tensor) -> Tensor:
        """``aggregate(forward(e, h, src, dst), dst, N)`` -> (N, hidden), computed as
        W_out (sum_j a_j) + deg * b_out (the output layer is linear, so it commutes with the sum)."""
        a = aggregate(self.hidden_act(e, h, src, dst), dst, h.shape[0])
        deg = aggregate(torch.ones((dst.shape[0], 1), dtype=h.dtype, device=h.device), dst, h.shape[0])
        return torch.nn.functional.linear(a, self.lin_out.weight) + deg * self.lin_out.bias

    def stacked(self) -> EdgeWeights:
        """This model's weights as ``EdgeWeights`` with P = 1."""
        return EdgeWeights(self.lin_src.weight, self.lin_dst.weight, self.lin_e.weight, self.lin_e.bias,
                           self.lin_out.weight, self.lin_out.bias.unsqueeze(0))


class TypedEdgeModel(nn.Module):
    """Paper eq. 5: e'_ij = sum_p probs_ij[p] * EdgeModel_p(e_ij, h_i, h_j).

    The P edge models live in ``self.models`` (one ``EdgeModel`` each: the parameters); the
    decoder runs them through ``stacked`` weights (``StepWeights``, ``step_block``) so the P
    first layers are one (E, P * hidden) product / gather and the P probability-weighted output
    layers one matmul (``sum_p l_p (W_p a_p + b_p) = [W_1 .. W_P] [l_1 a_1; ..; l_P a_P] + sum_p l_p b_p``).
    """

    def __init__(self, edge_in: int, node_dim: int, hidden: int, num_types: int):
        super().__init__()
        self.models = nn.ModuleList([EdgeModel(edge_in, node_dim, hidden) for _ in range(num_types)])
        self.hidden = hidden
        self.num_types = num_types

    def stacked(self) -> EdgeWeights:
        """The P models' weights as ``EdgeWeights``."""
        w_s: List[Tensor] = []
        w_d: List[Tensor] = []
        w_e: List[Tensor] = []
        b_e: List[Tensor] = []
        w_o: List[Tensor] = []
        b_o: List[Tensor] = []
        for model in self.models:
            w_s.append(model.lin_src.weight)
            w_d.append(model.lin_dst.weight)
            w_e.append(model.lin_e.weight)
            b_e.append(model.lin_e.bias)
            w_o.append(model.lin_out.weight)
            b_o.append(model.lin_out.bias)
        return EdgeWeights(torch.cat(w_s, 0), torch.cat(w_d, 0), torch.cat(w_e, 0), torch.cat(b_e, 0),
                           torch.cat(w_o, 1), torch.stack(b_o, 0))


class StepWeights(NamedTuple):
    """Loop-invariant tensors of one GNN block for a whole decoder rollout (``NodeModel.prepare_step``).

    The block's function is unchanged; what does not depend on the step (stacked weights, the
    probability-weighted output biases, the node MLP's first layer split into its h and
    aggregate parts, and for the last block that layer folded into the edge output layer) is
    computed once per forward instead of once per step.  Shapes: N nodes, E edges, H node
    hidden, He edge hidden, P edge types (1 for an untyped block).
    """
    w_hd: Tensor     # (2 P He, H)  [W_src_1..P ; W_dst_1..P]
    b_hd: Tensor     # (2 P He,)    [b_e_1..P ; 0]
    w_e_t: Tensor    # (F, P He)    first-layer edge-feature weights, transposed
    gate: Tensor     # (E, P He)    probs_ij[p] repeated He times
    w_out_t: Tensor  # (P He, He)   [W_out_1 .. W_out_P], transposed
    e_bias: Tensor   # (E, He)      sum_p probs_ij[p] b_out_p
    w1h_t: Tensor    # (H, H)       node MLP first layer, h part, transposed
    w1a_t: Tensor    # (He, H)      node MLP first layer, aggregate part, transposed
    b1: Tensor       # (H,)
    w_na_t: Tensor   # (P He, H)    (W1_a W_out)^T: aggregate part folded into the edge output
    n_bias: Tensor   # (N, H)       b1 + W1_a sum_j e_bias_ij
    w2_t: Tensor     # (H, H)
    b2: Tensor       # (H,)
    ln_w: Tensor     # (H,)
    ln_b: Tensor     # (H,)
    eps: float


class NodeModel(nn.Module):
    """h'_i = LayerNorm(MLP([h_i, aggregated_i])) (2-layer MLP)."""

    def __init__(self, node_dim: int, agg_dim: int, hidden: int):
        super().__init__()
        self.net = mlp(node_dim + agg_dim, hidden, hidden)
        self.norm = nn.LayerNorm(hidden)

    def forward(self, h: Tensor, aggregated: Tensor) -> Tensor:
        return self.norm(self.net(torch.cat((h, aggregated), dim=1)))

    def prepare_step(self, w: EdgeWeights, probs: Tensor, dst: Tensor, num_nodes: int) -> StepWeights:
        """``StepWeights`` of a block with edge weights ``w`` and this node model; probs (E, P)."""
        he = w.b_out.shape[1]
        h = w.w_src.shape[1]
        w1 = self.net[0].weight  # (H, H + He)
        b1 = self.net[0].bias
        w1a = w1[:, h:]
        agg_probs = aggregate(probs, dst, num_nodes)  # (N, P)
        return StepWeights(
            torch.cat((w.w_src, w.w_dst), 0), torch.cat((w.b_e, torch.zeros_like(w.b_e)), 0), w.w_e.t(),
            probs.repeat_interleave(he, dim=1), w.w_out.t(), probs.matmul(w.b_out), w1[:, :h].t(), w1a.t(),
            b1, w1a.matmul(w.w_out).t(), torch.addmm(b1, agg_probs, w.b_out.matmul(w1a.t())),
            self.net[2].weight.t(), self.net[2].bias, self.norm.weight, self.norm.bias, self.norm.eps)


# ------------------------------------------------------------------------ decoder step path
def _gated_act(w: StepWeights, e: Tensor, h: Tensor, src: Tensor, dst: Tensor) -> Tensor:
    """probs-weighted first-layer activations of the P edge models -> (E, P He)."""
    k = w.w_e_t.shape[1]
    hh = torch.nn.functional.linear(h, w.w_hd, w.b_hd)  # (N, 2 P He), per node
    gathered = hh[:, :k].index_select(0, src) + hh[:, k:].index_select(0, dst)
    return torch.relu(torch.addmm(gathered, e, w.w_e_t)) * w.gate


def _node_out(w: StepWeights, pre: Tensor) -> Tensor:
    """Node MLP after its first layer's pre-activation (N, H): ReLU, Linear, LayerNorm."""
    x = torch.addmm(w.b2, torch.relu(pre), w.w2_t)
    return torch.nn.functional.layer_norm(x, [w.ln_w.shape[0]], w.ln_w, w.ln_b, w.eps)


def step_block(w: StepWeights, e: Tensor, h: Tensor, src: Tensor, dst: Tensor) -> Tuple[Tensor, Tensor]:
    """The block's ``forward`` on prepared weights: e (E, F), h (N, H) -> (e' (E, He), h' (N, H))."""
    e_new = torch.addmm(w.e_bias, _gated_act(w, e, h, src, dst), w.w_out_t)
    agg = aggregate(e_new, dst, h.shape[0])
    return e_new, _node_out(w, torch.addmm(torch.addmm(w.b1, h, w.w1h_t), agg, w.w1a_t))


def step_block_nodes(w: StepWeights, e: Tensor, h: Tensor, src: Tensor, dst: Tensor) -> Tensor:
    """The block's new node embeddings only, on prepared weights -> h' (N, H): the edge hidden
    activations are summed per node before the (linear) edge output layer, so no (E, He) edge
    output is formed (the last block of a decoder step)."""
    a = aggregate(_gated_act(w, e, h, src, dst), dst, h.shape[0])
    return _node_out(w, torch.addmm(torch.addmm(w.n_bias, h, w.w1h_t), a, w.w_na_t))


# ------------------------------------------------------------------------------------ blocks
class GNNBlock(nn.Module):
    """One untyped block (paper eq. 2-3): edge update, sum aggregation, node update.

    ``forward`` runs it once (the interaction module; ``probs`` is accepted and ignored);
    ``prepare`` gives the ``StepWeights`` with which the decoder runs it every step
    (``step_block``, or ``step_block_nodes`` for the last block of a step, whose edge
    embeddings nobody reads).
    """

    def __init__(self, edge_in: int, hidden: int, edge_hidden: int):
        super().__init__()
        self.edge = EdgeModel(edge_in, hidden, edge_hidden)
        self.node = NodeModel(hidden, edge_hidden, hidden)

    def forward(self, e: Tensor, h: Tensor, src: Tensor, dst: Tensor, probs: Tensor) -> Tuple[Tensor, Tensor]:
        """e (E, edge_in), h (N, hidden) -> (e' (E, edge_hidden), h' (N, hidden))."""
        e_new = self.edge(e, h, src, dst)
        return e_new, self.node(h, aggregate(e_new, dst, h.shape[0]))

    def prepare(self, probs: Tensor, dst: Tensor, num_nodes: int) -> StepWeights:
        ones = torch.ones((dst.shape[0], 1), dtype=probs.dtype, device=probs.device)
        return self.node.prepare_step(self.edge.stacked(), ones, dst, num_nodes)


class TypedGNNBlock(nn.Module):
    """One typed block of the RecurrentGraphDecoder (paper eq. 5-6): typed edge update
    (``TypedEdgeModel``), sum aggregation, node update.  The decoder runs it through
    ``prepare`` and ``step_block`` / ``step_block_nodes`` only."""

    def __init__(self, edge_in: int, hidden: int, edge_hidden: int, num_types: int):
        super().__init__()
        self.edge = TypedEdgeModel(edge_in, hidden, edge_hidden, num_types)
        self.node = NodeModel(hidden, edge_hidden, hidden)

    def prepare(self, probs: Tensor, dst: Tensor, num_nodes: int) -> StepWeights:
        return self.node.prepare_step(self.edge.stacked(), probs, dst, num_nodes)
