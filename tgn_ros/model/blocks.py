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
  (``nodes_only``; same function, ~1/3 less work per decoder step).
* ``TypedEdgeModel`` (paper eq. 5): P edge models, outputs weighted by the edge-type
  probabilities (E, P) and summed.

Edge features (paper 3.2): relative position and velocity of the SOURCE node expressed in the
DESTINATION node's frame, from node poses and node-frame states (see ``edge_features``),
divided by ``pos_scale`` (m) and ``vel_scale`` (m/s) so typical values are O(1).
"""
from __future__ import annotations

from typing import List, Tuple

import torch
from torch import Tensor, nn


def mlp(in_dim: int, hidden: int, out_dim: int) -> nn.Sequential:
    """2-layer MLP: Linear -> ReLU -> Linear."""
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, out_dim))


# ------------------------------------------------------------------------------------ frames
def node_to_map_vec(v: Tensor, cos_h: Tensor, sin_h: Tensor) -> Tensor:
    """Rotate node-frame vectors (M, 2) to the map frame; cos_h/sin_h (M,) of the node heading.

    Node frame: y-axis along the heading, x to the right, so x_hat = (sin h, -cos h) and
    y_hat = (cos h, sin h) in map coordinates (``tgn_ros.geometry``).
    """
    vx = v[:, 0]
    vy = v[:, 1]
    return torch.stack((vx * sin_h + vy * cos_h, vy * sin_h - vx * cos_h), dim=1)


def map_to_node_vec(v: Tensor, cos_h: Tensor, sin_h: Tensor) -> Tensor:
    """Rotate map-frame vectors (M, 2) into node frames (inverse of ``node_to_map_vec``)."""
    mx = v[:, 0]
    my = v[:, 1]
    return torch.stack((mx * sin_h - my * cos_h, mx * cos_h + my * sin_h), dim=1)


def edge_features(node_poses: Tensor, states: Tensor, edge_index: Tensor, pos_scale: float,
                  vel_scale: float, with_velocity: bool) -> Tensor:
    """Relative state of each edge's source in its destination's frame.

    node_poses (N, 3) map-frame (x, y, heading) of the node frames; states (N, 4) node-frame
    (position, velocity) of every node; edge_index (2, E).  Returns (E, 4) =
    [dx, dy] / pos_scale ++ [dvx, dvy] / vel_scale, or (E, 2) without velocity.
    """
    cos_h = torch.cos(node_poses[:, 2])
    sin_h = torch.sin(node_poses[:, 2])
    pos_map = node_poses[:, :2] + node_to_map_vec(states[:, 0:2], cos_h, sin_h)
    src = edge_index[0]
    dst = edge_index[1]
    cd = cos_h.index_select(0, dst)
    sd = sin_h.index_select(0, dst)
    rel_p = map_to_node_vec(pos_map.index_select(0, src) - pos_map.index_select(0, dst), cd, sd) / pos_scale
    if not with_velocity:
        return rel_p
    vel_map = node_to_map_vec(states[:, 2:4], cos_h, sin_h)
    rel_v = map_to_node_vec(vel_map.index_select(0, src) - vel_map.index_select(0, dst), cd, sd) / vel_scale
    return torch.cat((rel_p, rel_v), dim=1)


def aggregate(messages: Tensor, dst: Tensor, num_nodes: int) -> Tensor:
    """Sum of incoming messages (E, F) per destination node -> (N, F)."""
    out = torch.zeros((num_nodes, messages.shape[1]), dtype=messages.dtype, device=messages.device)
    return out.index_add_(0, dst, messages)


# ------------------------------------------------------------------------------------ models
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


class TypedEdgeModel(nn.Module):
    """Paper eq. 5: e'_ij = sum_p probs_ij[p] * EdgeModel_p(e_ij, h_i, h_j).

    The P edge models live in ``self.models`` (one ``EdgeModel`` each: parameters, and the
    reference definition); the forward stacks their weights so the P first layers are one
    (E, P * hidden) product / gather and the P probability-weighted output layers one matmul
    (``sum_p l_p (W_p a_p + b_p) = [W_1 .. W_P] [l_1 a_1; ..; l_P a_P] + sum_p l_p b_p``).
    """

    def __init__(self, edge_in: int, node_dim: int, hidden: int, num_types: int):
        super().__init__()
        self.models = nn.ModuleList([EdgeModel(edge_in, node_dim, hidden) for _ in range(num_types)])
        self.hidden = hidden
        self.num_types = num_types

    def _weighted_act(self, e: Tensor, h: Tensor, src: Tensor, dst: Tensor, probs: Tensor) -> Tensor:
        """[l_p * relu(first layer_p)]_p -> (E, P * hidden)."""
        w_e: List[Tensor] = []
        b_e: List[Tensor] = []
        w_s: List[Tensor] = []
        w_d: List[Tensor] = []
        for p, model in enumerate(self.models):
            w_e.append(model.lin_e.weight)
            b_e.append(model.lin_e.bias)
            w_s.append(model.lin_src.weight)
            w_d.append(model.lin_dst.weight)
        f = torch.nn.functional
        gathered = f.linear(h, torch.cat(w_s, 0), torch.cat(b_e, 0)).index_select(0, src) \
            + f.linear(h, torch.cat(w_d, 0)).index_select(0, dst)  # biases added per node
        z = torch.addmm(gathered, e, torch.cat(w_e, 0).t())
        a = torch.relu(z).reshape(e.shape[0], self.num_types, self.hidden) * probs.unsqueeze(2)
        return a.reshape(e.shape[0], self.num_types * self.hidden)

    def _out_weights(self) -> Tuple[Tensor, Tensor]:
        """([W_out_1 .. W_out_P] (hidden, P * hidden), stacked biases (P, hidden))."""
        ws: List[Tensor] = []
        bs: List[Tensor] = []
        for p, model in enumerate(self.models):
            ws.append(model.lin_out.weight)
            bs.append(model.lin_out.bias)
        return torch.cat(ws, 1), torch.stack(bs, 0)

    def forward(self, e: Tensor, h: Tensor, src: Tensor, dst: Tensor, probs: Tensor) -> Tensor:
        """probs (E, P) edge-type weights -> (E, hidden)."""
        w, b = self._out_weights()
        return torch.nn.functional.linear(self._weighted_act(e, h, src, dst, probs), w) + probs.matmul(b)

    def aggregated(self, e: Tensor, h: Tensor, src: Tensor, dst: Tensor, probs: Tensor) -> Tensor:
        """``aggregate(forward(...), dst, N)`` -> (N, hidden) without the per-edge output layer."""
        w, b = self._out_weights()
        n = h.shape[0]
        a = aggregate(self._weighted_act(e, h, src, dst, probs), dst, n)
        return torch.nn.functional.linear(a, w) + aggregate(probs, dst, n).matmul(b)


class NodeModel(nn.Module):
    """h'_i = LayerNorm(MLP([h_i, aggregated_i])) (2-layer MLP)."""

    def __init__(self, node_dim: int, agg_dim: int, hidden: int):
        super().__init__()
        self.net = mlp(node_dim + agg_dim, hidden, hidden)
        self.norm = nn.LayerNorm(hidden)

    def forward(self, h: Tensor, aggregated: Tensor) -> Tensor:
        return self.norm(self.net(torch.cat((h, aggregated), dim=1)))


class GNNBlock(nn.Module):
    """One untyped block (paper eq. 2-3): edge update, sum aggregation, node update.

    ``probs`` is accepted and ignored so typed and untyped blocks share one signature.
    ``forward`` returns the new edge embeddings too; ``nodes_only`` (last block of a decoder
    step, whose edge embeddings nobody reads) skips materialising them.
    """

    def __init__(self, edge_in: int, hidden: int, edge_hidden: int):
        super().__init__()
        self.edge = EdgeModel(edge_in, hidden, edge_hidden)
        self.node = NodeModel(hidden, edge_hidden, hidden)

    def forward(self, e: Tensor, h: Tensor, src: Tensor, dst: Tensor, probs: Tensor) -> Tuple[Tensor, Tensor]:
        """e (E, edge_in), h (N, hidden) -> (e' (E, edge_hidden), h' (N, hidden))."""
        e_new = self.edge(e, h, src, dst)
        return e_new, self.node(h, aggregate(e_new, dst, h.shape[0]))

    def nodes_only(self, e: Tensor, h: Tensor, src: Tensor, dst: Tensor, probs: Tensor) -> Tensor:
        return self.node(h, self.edge.aggregated(e, h, src, dst))


class TypedGNNBlock(nn.Module):
    """One typed block of the RecurrentGraphDecoder (paper eq. 5-6)."""

    def __init__(self, edge_in: int, hidden: int, edge_hidden: int, num_types: int):
        super().__init__()
        self.edge = TypedEdgeModel(edge_in, hidden, edge_hidden, num_types)
        self.node = NodeModel(hidden, edge_hidden, hidden)

    def forward(self, e: Tensor, h: Tensor, src: Tensor, dst: Tensor, probs: Tensor) -> Tuple[Tensor, Tensor]:
        """probs (E, P) -> (e' (E, edge_hidden), h' (N, hidden))."""
        e_new = self.edge(e, h, src, dst, probs)
        return e_new, self.node(h, aggregate(e_new, dst, h.shape[0]))

    def nodes_only(self, e: Tensor, h: Tensor, src: Tensor, dst: Tensor, probs: Tensor) -> Tensor:
        return self.node(h, self.edge.aggregated(e, h, src, dst, probs))
