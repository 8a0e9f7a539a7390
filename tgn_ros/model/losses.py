"""Training losses (paper eq. 7): Huber(trajectory) + CE(interactions) + CE(light states).

Typical training step::

    outputs = model(**batch.to_tensors())
    loss, parts = total_loss(outputs, **batch_labels(batch), cfg=cfg)

* Trajectory: Huber (``cfg.huber_delta``, metres / m/s) between ``outputs["traj"]`` (N, T, 4)
  and ``future`` (N, T, 4), averaged over the observed (node, step) entries
  (``future_mask`` (N, T)).  Traffic elements (``is_element`` (N,)) are forced to stand still:
  their target is zeros at every step whatever ``future`` holds.  Without ``use_velocity``
  only positions are compared.  Unobserved entries never reach the loss (NaN-safe).
* Interactions: weighted CE over ``edge_labels`` (E,) (``Interaction`` or -1 = ignore, the
  autolabeler labels actor->actor edges only), weights ``cfg.interaction_weights``; skipped
  (0) without interaction types (``cfg.typed_interactions``: rows 5, 7, 9 and 5b).
* Lights: weighted CE over ``light_labels`` (N,) (``LightState`` 0..2 or -1 = ignore), weights
  ``cfg.light_weights``; skipped (0) without light prediction.  ``batch_labels`` can drop the
  labels of lights whose input state was hidden (the paper's semi-supervised setting) or keep
  them (simulation knows their truth).

* Modes (``cfg.modes`` K > 1, outputs ``mode_traj`` (N, K, T, 4) and ``mode_logits`` (N, K)):
  winner-takes-all.  Per node the winner is the mode with the smallest ADE (mean position error
  over the observed steps; elements: to standing still; the first mode on a tie) and the
  trajectory part is the Huber above on the winner's future alone; the ``mode`` part is the CE of
  ``mode_logits`` towards the winner over the actors with an observed future step, times
  ``cfg.mode_loss_weight``.  ``winning_modes`` gives the winners.  A shared rollout's own path
  (``base_traj``, ``cfg.mode_rollout`` "shared") gets the Huber of a single path too (part
  ``base``, times ``cfg.traj_loss_weight``), so the rollout the modes read stays the single-path one.

The weighted CE is normalised like ``torch.nn.functional.cross_entropy(weight=...)``: sum of
w[label] * CE / sum of w[label]; a batch without valid labels gives exactly 0 (never NaN).
Each part is multiplied by its ``cfg.*_loss_weight``.
"""
from __future__ import annotations

from typing import Dict, Sequence, Tuple

import numpy as np
import torch
from torch import Tensor

from .config import ModelConfig


def class_weights_from_counts(counts: Sequence[float], power: float = 1.0) -> Tuple[float, ...]:
    """Inverse-frequency class weights normalised so the largest weight is 1 (paper A).

    ``counts`` per class; w_c = (min_nonzero_count / count_c) ** power.  Classes with a zero count
    get 1.0 (they contribute nothing anyway).  E.g. (91, 4.5, 4.5) -> (0.0495, 1.0, 1.0);
    ``power`` 0.5 (square-root inverse frequency) -> (0.222, 1.0, 1.0); 0 -> all 1.
    """
    if not (0.0 <= power <= 1.0):
        raise ValueError(f"class weight power must be in [0, 1], got {power}")
    counts = [float(c) for c in counts]
    if any(c < 0 for c in counts):
        raise ValueError(f"class counts must be >= 0, got {counts}")
    nonzero = [c for c in counts if c > 0]
    if not nonzero:
        return tuple(1.0 for _ in counts)
    lo = min(nonzero)
    return tuple((lo / c) ** power if c > 0 else 1.0 for c in counts)


def weighted_ce(logits: Tensor, labels: Tensor, weights: Tensor) -> Tensor:
    """Weighted mean CE over entries with label >= 0; exactly 0 (with grad path) when none."""
    valid = labels >= 0
    if not bool(valid.any()):
        return logits.sum() * 0.0
    lg = logits[valid]
    lb = labels[valid].long()
    ce = torch.nn.functional.cross_entropy(lg, lb, reduction="none")
    w = weights.to(lg.dtype)[lb]
    denom = w.sum()
    if not float(denom) > 0:
        return logits.sum() * 0.0
    return (w * ce).sum() / denom


def trajectory_loss(traj: Tensor, future: Tensor, future_mask: Tensor, is_element: Tensor,
                    state_dim: int, delta: float) -> Tensor:
    """Masked Huber over (N, T, state_dim); elements' target = zeros, all steps counted."""
    mask = future_mask.bool() | is_element.bool().unsqueeze(1)                  # (N, T)
    keep = (future_mask.bool() & ~is_element.bool().unsqueeze(1)).unsqueeze(2)  # real targets
    target = torch.where(keep, future[:, :, :state_dim].to(traj.dtype), torch.zeros_like(traj[:, :, :state_dim]))
    per = torch.nn.functional.huber_loss(traj[:, :, :state_dim], target, reduction="none", delta=delta)
    per = per * mask.unsqueeze(2).to(per.dtype)
    count = mask.sum() * state_dim
    if int(count) == 0:
        return traj.sum() * 0.0
    return per.sum() / count


def winning_modes(mode_traj: Tensor, future: Tensor, future_mask: Tensor, is_element: Tensor) -> Tensor:
    """(N,) int64: per node the mode of ``mode_traj`` (N, K, T, 4) with the smallest ADE (mean
    position error over the steps of ``future_mask`` (N, T); elements: all steps, to zeros) to
    ``future`` (N, T, 4); 0 for a node without a step to compare (the first mode on a tie)."""
    with torch.no_grad():
        element = is_element.bool().unsqueeze(1)
        mask = future_mask.bool() | element                                                   # (N, T)
        target = torch.where((future_mask.bool() & ~element).unsqueeze(2), future[:, :, 0:2].to(mode_traj.dtype),
                             torch.zeros_like(mode_traj[:, 0, :, 0:2]))                       # (N, T, 2)
        dist = torch.linalg.vector_norm(mode_traj[:, :, :, 0:2] - target.unsqueeze(1), dim=3)  # (N, K, T)
        dist = torch.where(mask.unsqueeze(1), dist, torch.zeros_like(dist))
        ade = dist.sum(dim=2) / mask.sum(dim=1, keepdim=True).clamp(min=1).to(dist.dtype)    # (N, K)
        return torch.argmin(torch.nan_to_num(ade, nan=float("inf")), dim=1)


def total_loss(outputs: Dict[str, Tensor], future: Tensor, future_mask: Tensor, is_element: Tensor,
               edge_labels: Tensor, light_labels: Tensor, cfg: ModelConfig) -> Tuple[Tensor, Dict[str, Tensor]]:
    """-> (scalar loss, {"traj", "interaction", "light", "total"} detached parts, and "mode" with
    K > 1 modes).

    outputs: the model's dict; future (N, T, 4); future_mask (N, T) bool; is_element (N,) bool;
    edge_labels (E,) int64 (-1 ignore); light_labels (N,) int64 (-1 ignore).
    """
    traj = outputs["traj"]
    if future.shape != traj.shape:
        raise ValueError(f"future must be {tuple(traj.shape)}, got {tuple(future.shape)}")
    if future_mask.shape != traj.shape[:2]:
        raise ValueError(f"future_mask must be {tuple(traj.shape[:2])}, got {tuple(future_mask.shape)}")
    if edge_labels.shape != outputs["edge_logits"].shape[:1]:
        raise ValueError(f"edge_labels must be ({outputs['edge_logits'].shape[0]},), got {tuple(edge_labels.shape)}")
    if light_labels.shape != outputs["light_logits"].shape[:1]:
        raise ValueError(f"light_labels must be ({outputs['light_logits'].shape[0]},), got {tuple(light_labels.shape)}")
    l_mode = None
    if cfg.modes > 1:
        mode_traj, mode_logits = outputs["mode_traj"], outputs["mode_logits"]
        if mode_traj.shape[1] != cfg.modes or mode_logits.shape != mode_traj.shape[:2]:
            raise ValueError(f"mode_traj / mode_logits must be (N, {cfg.modes}, T, 4) / (N, {cfg.modes}), got "
                             f"{tuple(mode_traj.shape)} / {tuple(mode_logits.shape)}")
        win = winning_modes(mode_traj, future, future_mask, is_element)
        traj = mode_traj[torch.arange(mode_traj.shape[0], device=win.device), win]
        scored = torch.where(future_mask.bool().any(dim=1) & ~is_element.bool(), win, torch.full_like(win, -1))
        l_mode = weighted_ce(mode_logits, scored, torch.ones(cfg.modes))
    l_traj = trajectory_loss(traj, future, future_mask, is_element, cfg.state_dim, float(cfg.huber_delta))
    zero = traj.sum() * 0.0
    if cfg.typed_interactions and cfg.model_kind == "tgn":
        l_int = weighted_ce(outputs["edge_logits"], edge_labels, torch.tensor(cfg.interaction_weights))
    else:
        l_int = zero
    if cfg.light_prediction and cfg.model_kind == "tgn":
        l_light = weighted_ce(outputs["light_logits"], light_labels, torch.tensor(cfg.light_weights))
    else:
        l_light = zero
    loss = (cfg.traj_loss_weight * l_traj + cfg.interaction_loss_weight * l_int
            + cfg.light_loss_weight * l_light)
    l_base = None
    if "base_traj" in outputs:
        l_base = trajectory_loss(outputs["base_traj"], future, future_mask, is_element, cfg.state_dim,
                                 float(cfg.huber_delta))
        loss = loss + cfg.traj_loss_weight * l_base
    if l_mode is not None:
        loss = loss + cfg.mode_loss_weight * l_mode
    parts = {"traj": l_traj.detach(), "interaction": l_int.detach(), "light": l_light.detach(),
             "total": loss.detach()}
    if l_mode is not None:
        parts["mode"] = l_mode.detach()
    if l_base is not None:
        parts["base"] = l_base.detach()
    return loss, parts


def batch_labels(batch, hidden_light_labels: bool = True) -> Dict[str, Tensor]:
    """Label tensors of a ``GraphBatch`` as keyword arguments for ``total_loss``.

    ``hidden_light_labels`` False drops (-1) the light labels of lights whose input state was
    UNKNOWN (paper: loss on known lights only).  Raises ValueError naming a missing label.
    """
    for name in ("future", "future_mask", "edge_labels", "light_labels"):
        if getattr(batch, name) is None:
            raise ValueError(f"GraphBatch.{name} is None: this batch has no labels for training")
    light = np.asarray(batch.light_labels, np.int64).copy()
    if not hidden_light_labels and batch.light_hidden is not None:
        light[np.asarray(batch.light_hidden, bool)] = -1
    return {
        "future": torch.from_numpy(np.ascontiguousarray(batch.future, np.float32)),
        "future_mask": torch.from_numpy(np.ascontiguousarray(batch.future_mask, bool)),
        "is_element": torch.from_numpy(~np.ascontiguousarray(batch.is_actor, bool)),
        "edge_labels": torch.from_numpy(np.ascontiguousarray(batch.edge_labels, np.int64)),
        "light_labels": torch.from_numpy(light),
    }


def loss_from_batch(outputs: Dict[str, Tensor], batch, cfg: ModelConfig,
                    hidden_light_labels: bool = True) -> Tuple[Tensor, Dict[str, Tensor]]:
    """``total_loss(outputs, **batch_labels(batch), cfg=cfg)``."""
    return total_loss(outputs, cfg=cfg, **batch_labels(batch, hidden_light_labels))
