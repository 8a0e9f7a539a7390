"""Node encoders (paper eq. 1): state encoder f_s, map encoder f_m, fuse layer f_l.

* ``prepare_states``: (N, T, 6) node-frame past states -> scaled model input (positions /
  pos_scale, velocities / vel_scale; velocity and its mask zeroed when ``use_velocity`` is off).
* ``StateEncoder`` f_s: single-layer GRU over the T=5 states -> (N, hidden).
* ``MapEncoder`` f_m: ``cnn_layers`` x [Conv k3 s2 p1 -> BatchNorm -> ReLU] with
  ``cnn_channels`` channels, flatten, Linear -> hidden, ReLU.  The flattened size is computed
  from the raster H, W (each layer maps n -> ceil(n / 2)), so any resolution works:
  200x200 -> 7x7x32 = 1568 inputs to the linear (the paper quotes a 4x4 map; we keep the
  exact conv output instead of pooling it away), 80x80 -> 3x3, 40x40 -> 2x2, 16x16 -> 1x1.
  Rasters arrive as uint8 (0/255) and are scaled by 1/255 inside; a float raster is taken
  as already in [0, 1].
* ``NodeEncoder``: f_l = 2-layer MLP over [one-hot type (7), h_s, h_m] -> hidden, LayerNorm.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from .blocks import mlp


EVAL_CHUNK_FLOATS = 1_300_000  # first conv output per eval chunk (floats); see MapEncoder


def prepare_states(past_states: Tensor, use_velocity: bool, pos_scale: float, vel_scale: float) -> Tensor:
    """past_states (N, T, 6) = pos (2), vel (2), mask (2) -> scaled copy (N, T, 6).

    With ``use_velocity`` False channels 2:4 (velocity) and 5 (the velocity's mask) are zero.
    """
    pos = past_states[:, :, 0:2] / pos_scale
    vel = past_states[:, :, 2:4] / vel_scale
    mask = past_states[:, :, 4:6]
    if not use_velocity:
        vel = torch.zeros_like(vel)
        mask = torch.cat((mask[:, :, 0:1], torch.zeros_like(mask[:, :, 1:2])), dim=2)
    return torch.cat((pos, vel, mask), dim=2)


def conv_output_size(n: int, layers: int) -> int:
    """Spatial size after ``layers`` convs with kernel 3, stride 2, padding 1."""
    for _ in range(layers):
        n = (n - 1) // 2 + 1
    return n


class StateEncoder(nn.Module):
    """f_s: GRU over (N, T, 6) scaled states -> last hidden (N, hidden)."""

    def __init__(self, hidden: int, in_dim: int = 6):
        super().__init__()
        self.gru = nn.GRU(in_dim, hidden, num_layers=1, batch_first=True)

    def forward(self, states: Tensor) -> Tensor:
        _, h_n = self.gru(states)
        return h_n[0]


class ConvBlock(nn.Module):
    """Conv (k3, s2, p1, no bias) -> BatchNorm -> ReLU.

    In eval mode the BatchNorm (then a fixed per-channel affine map) is folded into the conv
    weights on the fly, saving two full passes over the feature map; same function.
    """

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, kernel_size=3, stride=2, padding=1, bias=False)
        self.bn = nn.BatchNorm2d(c_out)

    def forward(self, x: Tensor) -> Tensor:
        if self.training:
            return torch.relu(self.bn(self.conv(x)))
        var = self.bn.running_var
        mean = self.bn.running_mean
        assert var is not None and mean is not None
        scale = self.bn.weight / torch.sqrt(var + self.bn.eps)
        weight = self.conv.weight * scale.reshape(-1, 1, 1, 1)
        bias = self.bn.bias - mean * scale
        return torch.relu_(torch.nn.functional.conv2d(x, weight.to(x.dtype), bias.to(x.dtype), 2, 1))


class MapEncoder(nn.Module):
    """f_m: (N, C, H, W) uint8 raster -> (N, hidden).

    In eval mode the nodes are processed in chunks of ``eval_chunk`` so each chunk's first
    feature map stays ~5 MB (it stays in cache and the allocator reuses it; the results are
    those of one big batch, since BatchNorm then uses its running statistics), in
    channels-last layout (oneDNN's faster convolutions; same results to float rounding).  In
    training mode the whole batch goes at once (BatchNorm batch statistics unchanged).

    ``bf16`` (eval mode only; set by ``tgn_ros.model.precision``, not saved in checkpoints): the
    convolutions run in bfloat16, the flattened features and the linear layer in float32 (for
    CPUs with AMX / AVX512-BF16, where bfloat16 convolutions are the faster ones); the features
    differ by ~0.3 % of their mean magnitude.
    """

    def __init__(self, channels: int, height: int, width: int, hidden: int, layers: int = 5,
                 cnn_channels: int = 32):
        super().__init__()
        blocks = []
        c_in = channels
        for _ in range(layers):
            blocks.append(ConvBlock(c_in, cnn_channels))
            c_in = cnn_channels
        self.cnn = nn.Sequential(*blocks)
        self.out_h = conv_output_size(height, layers)
        self.out_w = conv_output_size(width, layers)
        self.linear = nn.Linear(cnn_channels * self.out_h * self.out_w, hidden)
        first = cnn_channels * conv_output_size(height, 1) * conv_output_size(width, 1)
        self.eval_chunk = max(1, EVAL_CHUNK_FLOATS // first)
        self.bf16 = False

    def _encode(self, rasters: Tensor) -> Tensor:
        if not self.training:
            rasters = rasters.contiguous(memory_format=torch.channels_last)
        if rasters.dtype == torch.uint8:
            x = rasters.to(torch.float32).mul_(1.0 / 255.0)  # new tensor: in-place is safe
        else:
            x = rasters.to(torch.float32)
        if self.training:
            return torch.flatten(self.cnn(x), 1)
        if self.bf16:
            x = x.to(torch.bfloat16)
        return torch.flatten(self.cnn(x).to(torch.float32).contiguous(), 1)

    def forward(self, rasters: Tensor) -> Tensor:
        if self.training or rasters.shape[0] <= self.eval_chunk:
            feats = self._encode(rasters)
        else:
            feats = torch.cat([self._encode(chunk) for chunk in rasters.split(self.eval_chunk)], dim=0)
        return torch.relu(self.linear(feats))


class NodeEncoder(nn.Module):
    """h_i = f_l(v_i, f_s(s_i), f_m(m_i))  -> (N, hidden)."""

    def __init__(self, hidden: int, num_types: int, channels: int, height: int, width: int,
                 cnn_layers: int, cnn_channels: int):
        super().__init__()
        self.state = StateEncoder(hidden)
        self.map = MapEncoder(channels, height, width, hidden, cnn_layers, cnn_channels)
        self.fuse = mlp(num_types + 2 * hidden, hidden, hidden)
        self.norm = nn.LayerNorm(hidden)

    def forward(self, node_types: Tensor, states: Tensor, rasters: Tensor) -> Tensor:
        """node_types (N, 7), states (N, T, 6) scaled (``prepare_states``), rasters (N, C, H, W)."""
        h = torch.cat((node_types, self.state(states), self.map(rasters)), dim=1)
        return self.norm(self.fuse(h))
