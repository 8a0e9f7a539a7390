"""The fine-tuning recipe of ``tgn adapt`` and its early-stopping rule.

The defaults are the shipped model's own fine-tuning stages (Makefile ``FINETUNE`` and
``AUGMENT2``: learning rate 3e-4, elements dropped from 70 % of the scenes, tracker noise of up to
0.3 m / 1.0 m/s, 10 % of the past states dropped, class weights ~ frequency^-0.5), so a site is
adapted the way the shipped model was tuned to real traffic.  Early stopping: the epoch is
chosen on the validation recordings, epoch 0 (the initial model itself) included, so a run
whose every epoch scores worse there keeps the initial weights and says so.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Dict, Sequence


@dataclass(frozen=True)
class AdaptRecipe:
    """Typed fine-tuning settings (module docstring); every field is a ``tgn adapt`` flag."""

    epochs: int = 6                 # at most this many epochs
    patience: int = 2               # stop after this many epochs without a better val ADE (0 = never)
    lr: float = 3e-4
    encoder_lr_scale: float = 0.1   # the encoder learns at lr x this (tgn train --encoder-lr-scale; chosen on validation)
    batch_scenes: int = 16
    stride: float = 0.5             # s between samples of a recording
    element_drop_prob: float = 0.7  # tgn_ros.training.augment (AUGMENT2)
    state_noise_pos: float = 0.3
    state_noise_vel: float = 1.0
    state_drop_prob: float = 0.1
    class_weight_power: float = 0.5
    mix_share: float = 0.3          # share of the training samples from --mix datasets (when given)
    max_val_samples: int = 2000

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        if self.patience < 0:
            raise ValueError(f"patience must be >= 0, got {self.patience}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"lr must be finite and > 0, got {self.lr}")
        if not (self.encoder_lr_scale > 0 and math.isfinite(self.encoder_lr_scale)):
            raise ValueError(f"encoder lr scale must be finite and > 0, got {self.encoder_lr_scale}")
        if not 0.0 <= self.mix_share < 1.0:
            raise ValueError(f"mix share must be in [0, 1), got {self.mix_share}")
        if not (self.stride > 0 and math.isfinite(self.stride)):
            raise ValueError(f"stride must be finite and > 0, got {self.stride}")

    def to_dict(self) -> Dict[str, object]:
        return asdict(self)


def best_epoch(val_ade: Sequence[float]) -> int:
    """Index of the lowest finite validation ADE in ``val_ade`` (entry 0: the initial model,
    entry k: after epoch k); the earliest on ties; 0 when none is finite."""
    best, arg = math.inf, 0
    for k, v in enumerate(val_ade):
        if math.isfinite(v) and v < best:
            best, arg = v, k
    return arg


def should_stop(val_ade: Sequence[float], patience: int) -> bool:
    """True once the last ``patience`` epochs of ``val_ade`` (entry 0: the initial model) all
    came after the best one (``patience`` 0: never)."""
    return patience > 0 and len(val_ade) - 1 - best_epoch(val_ade) >= patience
