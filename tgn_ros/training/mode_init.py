"""A K-mode model started from a single-path one (``tgn train --init SINGLE --modes K``).

``modes_from_single(model, state, noise, seed)`` loads the single-path state dict ``state`` into
the K-mode TrafficGraphNet ``model`` (``ModelConfig.modes`` K > 1, same config otherwise):

* every tensor both models have with the same name and shape (encoder, interaction GNN and
  head, light head, the decoder's GNN blocks, GRU and the head's first layer) is copied (a
  tensor whose shape differs, e.g. after ``--init-set``, is left as built);
* the head's output layer (D outputs) is tiled K times, so every mode's output layer is the
  single head's;
* "joint" rollouts (``ModelConfig.mode_rollout``): the mode start offsets ``mode_embed`` (K,
  hidden): mode 0 gets zeros (its rollout is the single-path model's rollout), modes 1..K-1 get
  Gaussian noise of std ``noise`` (drawn from ``seed``) -- the symmetry breaking: without it the
  K rollouts are equal, the winner of the winner-takes-all loss is always mode 0 and the other
  modes never learn.  0.05 moves a rollout's hidden state by a few per cent of its typical size
  (LayerNorm'ed node embeddings, O(1) entries), enough for the modes to win different samples
  from the first steps on;
* a "shared" rollout: the single head stays the rollout's head; the K modes' output layers
  (``mode_out_weight`` / ``mode_out_bias``) are K copies of the single head's output layer,
  modes 1..K-1 with Gaussian noise of std ``noise`` times the std of that layer's weights added
  to their weights (mode 0 exact);
* an "anchored" rollout: the rollout's own path is mode 0 (the single-path model's); the K - 1
  mode output layers are copies of the single head's output layer, each with that noise;
* the mode scorer is left as built: its output layer is zero, so every mode starts with the same
  logit and the most likely mode (the first on a tie) is mode 0, the single-path prediction.

Returns the names of the model's tensors left as built (the mode scorer's, and any whose shape
differs from ``state``'s), sorted.  ValueError for a model without modes.
"""
from __future__ import annotations

from typing import Dict, List

import torch
from torch import Tensor, nn

HEAD_OUT = ("decoder.head.2.weight", "decoder.head.2.bias")
MODE_EMBED = "decoder.mode_embed"
MODE_OUT = ("decoder.mode_out_weight", "decoder.mode_out_bias")


def _tiled(t: Tensor, k: int) -> Tensor:
    """(D, hidden) -> (K D, hidden); (D,) -> (K D,): K copies of an output layer."""
    return t.repeat(k, *([1] * (t.dim() - 1)))


def modes_from_single(model: nn.Module, state: Dict[str, Tensor], noise: float = 0.05, seed: int = 0) -> List[str]:
    """Load ``state`` (a single-path TrafficGraphNet's) into the K-mode ``model`` (module docstring)."""
    own = model.state_dict()
    shared = MODE_OUT[0] in own
    if MODE_EMBED not in own and not shared:
        raise ValueError("modes_from_single: the model has no modes (ModelConfig.modes must be > 1)")
    k = int(model.decoder.modes)
    if noise < 0:
        raise ValueError(f"modes_from_single: noise must be >= 0, got {noise}")
    use = {}
    for name, t in state.items():
        if name not in own:
            continue
        if name in HEAD_OUT and not shared:
            t = _tiled(t, k)
        if tuple(own[name].shape) == tuple(t.shape):  # else left as built (``--init-set`` changed it)
            use[name] = t
    g = torch.Generator().manual_seed(int(seed))
    if shared:  # the modes' output layers: copies of the single head's, noise on modes 1..K-1
        heads = int(model.decoder.mode_heads)  # K, or K - 1 when the rollout's own path is mode 0
        w, b = (_tiled(state[n], heads) for n in HEAD_OUT)
        if tuple(w.shape) == tuple(own[MODE_OUT[0]].shape):
            d = w.shape[0] // heads
            jitter = torch.randn(w.shape, generator=g, dtype=torch.float64) * float(noise) * float(w.std())
            if heads == k:  # "shared": mode 0 exact
                jitter[:d] = 0.0
            use[MODE_OUT[0]], use[MODE_OUT[1]] = (w.double() + jitter).to(w.dtype), b
    else:
        embed = torch.randn(own[MODE_EMBED].shape, generator=g, dtype=torch.float64) * float(noise)
        embed[0] = 0.0
        use[MODE_EMBED] = embed.to(own[MODE_EMBED].dtype)
    model.load_state_dict(use, strict=False)
    return sorted(n for n in own if n not in use)


SCORER = "mode_scorer."  # prefix of the mode scorer's parameters


def freeze_to_modes(model: nn.Module) -> List[str]:
    """Freeze every parameter of a shared-rollout K-mode model but the modes' output layers and
    the mode scorer (``tgn train --freeze-base``): the encoder, interaction GNN, light head and
    rollout keep the ``--init`` model's weights, so an "anchored" model's mode 0 stays that
    model's path.  Returns the names left trainable, sorted.  ValueError for a model without
    mode output layers."""
    names = [n for n, _ in model.named_parameters()]
    if MODE_OUT[0] not in names:
        raise ValueError("freeze_to_modes: the model has no mode output layers (mode_rollout shared or anchored, K > 1)")
    keep = []
    for n, p in model.named_parameters():
        p.requires_grad_(n in MODE_OUT or n.startswith(SCORER))
        if p.requires_grad:
            keep.append(n)
    return sorted(keep)


def frozen_norms_eval(model: nn.Module) -> int:
    """Put every normalisation layer without a trainable parameter in eval mode (after
    ``model.train()``), so its running statistics stay the frozen model's.  Returns how many."""
    count = 0
    for m in model.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm) and not any(p.requires_grad for p in m.parameters()):
            m.eval()
            count += 1
    return count
