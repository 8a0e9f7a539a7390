"""``build_model``: the model class for each ``ModelConfig.model_kind``."""
from __future__ import annotations

from typing import Callable, Dict

from torch import nn

from .baselines import ConstantVelocity, RasterNet, SpAGNN
from .config import ModelConfig
from .tgn import TrafficGraphNet

MODELS: Dict[str, Callable[[ModelConfig], nn.Module]] = {
    "tgn": TrafficGraphNet,
    "rasternet": RasterNet,
    "spagnn": SpAGNN,
    "constvel": ConstantVelocity,
}


def build_model(cfg: ModelConfig) -> nn.Module:
    """The model for ``cfg.model_kind`` (a key of ``MODELS``), randomly initialised."""
    if cfg.model_kind not in MODELS:
        raise ValueError(f"unknown model_kind {cfg.model_kind!r}")
    return MODELS[cfg.model_kind](cfg)
