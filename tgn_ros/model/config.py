"""ModelConfig: every hyper-parameter of TrafficGraphNet, its ablations and the baselines.

Plain dataclass (no torch import) so jobs can read / write configs cheaply.  Defaults are the
paper's (Appendix A); ``PRESETS`` holds one config per row of the paper's Table 3 and one per
baseline.  Raster size, history, horizon and dt must match the ``PipelineConfig`` the data is
built with: use ``cfg.with_pipeline(pipeline_cfg)`` and ``check_pipeline(cfg, pipeline_cfg)``.

Flag semantics (Table 3 columns):

* ``interaction_prediction`` False (rows 5, 7, 9): the interaction module (K GNN blocks + f_ip)
  is removed; the decoder starts from the encoder embeddings, the RecurrentGraphDecoder uses a
  single untyped edge model, ``edge_logits`` are zeros (``edge_probs`` uniform 1/3).
* ``interaction_types`` False with ``interaction_prediction`` True (row 5b, not in the paper):
  the interaction GNN (K blocks) is kept, so the decoder and the light head get its messages,
  but f_ip is removed and the RecurrentGraphDecoder is the untyped one of row 5; ``edge_logits``
  are zeros and the interaction loss is 0.  It separates "message passing" from "interaction
  types" (``typed_interactions`` is True only with both flags).
* ``detach_edge_probs`` True: the decoder gets ``softmax(edge_logits)`` detached, so the
  trajectory loss does not back-propagate into f_ip (stop-gradient; the interaction head then
  learns from its cross-entropy only).  Outputs are the same as with False.
* ``light_prediction`` False (rows 1, 2): no f_tl head; ``light_logits`` are zeros (uniform
  probabilities) and the light loss is 0.
* ``elements_as_nodes`` False (row 2): the model is unchanged; the *pipeline* rasterizes traffic
  elements into 6 extra raster channels (``RasterSpec.elements_in_raster``) instead of adding
  element nodes, so ``raster_channels`` = 13.
* ``use_velocity`` False (rows 3, 4), "velocity in/out": the node-state inputs lose velocity
  (past-state channels 2:4, the velocity, and channel 5, read as the velocity's mask, are
  zeroed; channel 4 stays the observed mask), and the decoder head predicts positions only.
  The output ``traj`` keeps its (N, T, 4) shape: its velocity part is the finite difference of
  the predicted positions ``(p_k - p_{k-1}) / dt`` (p_0 = current position) and the trajectory
  loss covers positions only.  Edge features still use the true current velocity at t=0 and
  the finite-difference velocities in the decoder when ``edge_velocity`` is True (row 3).
* ``edge_velocity`` False (row 4): edge features are the 2-d relative position only.
* ``modes`` K > 1 (TrafficGraphNet with the "recgraph" decoder only): the decoder rolls out K
  futures per actor and scores them (``tgn_ros.model.decoders``); the outputs add ``mode_traj``
  (N, K, T, 4) and ``mode_logits`` (N, K), ``traj`` is the most likely mode's.  Trained with a
  winner-takes-all trajectory loss plus a mode cross-entropy weighted by ``mode_loss_weight``
  (``tgn_ros.model.losses``).  ``mode_rollout`` "joint": the graph rolled out once per mode (each
  mode's states feed its own message passing; K times the decoder's cost); "shared": one rollout
  (the single-path decoder's, its path trained as a single path too) whose hidden states K mode
  heads read (about the single-path cost); "anchored": the shared rollout whose own path is mode
  0 and K - 1 mode heads the others (a model started from a single-path one keeps that path as
  one of its K futures), ``anchor_logit`` added to that mode's logit (chosen after training, on
  validation: how much more the rollout's own path is trusted than the scorer says).  ``to_dict`` leaves the mode fields out when K = 1 (the
  metadata of a single-path model stays as it was; a missing field reads as the default, K = 1).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any, Dict, Sequence, Tuple

from ..config import PipelineConfig, RasterSpec

MODEL_KINDS = ("tgn", "rasternet", "spagnn", "constvel")
DECODERS = ("recgraph", "rnn", "mlp")
MODE_ROLLOUTS = ("joint", "shared", "anchored")  # how a K-mode RecurrentGraphDecoder rolls out (module docstring)


@dataclass(frozen=True)
class ModelConfig:
    model_kind: str = "tgn"
    hidden: int = 128
    # edge-embedding width inside edge models (paper: = hidden); the decoder's cost is
    # ~ E * P * edge_hidden * (edge_hidden + ...) per step, the main lever on CPU latency
    edge_hidden: int = 128
    history: int = 5
    horizon: int = 12
    dt: float = 0.5
    raster_channels: int = 7
    raster_height: int = 200
    raster_width: int = 200
    cnn_layers: int = 5
    cnn_channels: int = 32
    interaction_prediction: bool = True
    interaction_types: bool = True     # f_ip + typed decoder (False: row 5b, see module docstring)
    detach_edge_probs: bool = False    # stop the trajectory gradient into f_ip
    light_prediction: bool = True
    use_velocity: bool = True
    edge_velocity: bool = True
    decoder: str = "recgraph"
    gnn_blocks: int = 2       # K, interaction-prediction GNN blocks
    decoder_blocks: int = 2   # N, typed GNN blocks per RecurrentGraphDecoder step
    elements_as_nodes: bool = True
    # input / output scaling for conditioning: positions / pos_scale (m), velocities / vel_scale
    # (m/s) in the state encoder, the edge features and the decoder (outputs scaled back)
    pos_scale: float = 10.0
    vel_scale: float = 10.0
    # loss
    interaction_weights: Tuple[float, float, float] = (0.042, 1.0, 1.0)  # IGNORING, GOING, YIELDING
    light_weights: Tuple[float, float, float] = (0.058, 1.0, 0.068)      # RED, YELLOW, GREEN
    huber_delta: float = 1.0
    traj_loss_weight: float = 1.0
    interaction_loss_weight: float = 1.0
    light_loss_weight: float = 1.0
    # K futures per actor (1 = the single-path decoder; module docstring)
    modes: int = 1
    mode_loss_weight: float = 1.0      # weight of the mode cross-entropy (K > 1)
    mode_rollout: str = "joint"        # MODE_ROLLOUTS: K rollouts side by side, one shared, or shared with its path as mode 0
    anchor_logit: float = 0.0          # "anchored": added to mode 0's logit (a prior for the rollout's own path)

    def __post_init__(self) -> None:
        self.validate()

    # ---------------------------------------------------------------- validation / (de)serialise
    def validate(self) -> None:
        """Raise ValueError naming the offending field."""
        def bad(name: str, why: str) -> None:
            raise ValueError(f"ModelConfig.{name}: {why} (got {getattr(self, name)!r})")

        if self.model_kind not in MODEL_KINDS:
            bad("model_kind", f"must be one of {MODEL_KINDS}")
        if self.decoder not in DECODERS:
            bad("decoder", f"must be one of {DECODERS}")
        for name in ("hidden", "edge_hidden", "history", "horizon", "raster_channels",
                     "raster_height", "raster_width", "cnn_layers", "cnn_channels", "modes"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                bad(name, "must be a positive int")
        for name in ("gnn_blocks", "decoder_blocks"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                bad(name, "must be an int >= 0")
        for name in ("dt", "pos_scale", "vel_scale", "huber_delta"):
            if not float(getattr(self, name)) > 0:
                bad(name, "must be > 0")
        if self.mode_rollout not in MODE_ROLLOUTS:
            bad("mode_rollout", f"must be one of {MODE_ROLLOUTS}")
        if not math.isfinite(float(self.anchor_logit)):
            bad("anchor_logit", "must be finite")
        if self.modes > 1 and (self.model_kind != "tgn" or self.decoder != "recgraph"):
            bad("modes", "K > 1 needs model_kind 'tgn' with decoder 'recgraph'")
        for name in ("traj_loss_weight", "interaction_loss_weight", "light_loss_weight", "mode_loss_weight"):
            if not float(getattr(self, name)) >= 0:
                bad(name, "must be >= 0")
        for name in ("interaction_weights", "light_weights"):
            v = getattr(self, name)
            if len(v) != 3 or any(not float(w) >= 0 for w in v):
                bad(name, "must be 3 non-negative weights")
        for name in ("interaction_prediction", "interaction_types", "detach_edge_probs", "light_prediction",
                     "use_velocity", "edge_velocity", "elements_as_nodes"):
            if not isinstance(getattr(self, name), bool):
                bad(name, "must be a bool")

    def to_dict(self) -> Dict[str, Any]:
        d = dataclasses.asdict(self)
        d["interaction_weights"] = list(self.interaction_weights)
        d["light_weights"] = list(self.light_weights)
        if self.modes == 1:  # a single-path model's metadata as before the field existed
            del d["modes"], d["mode_loss_weight"], d["mode_rollout"], d["anchor_logit"]
        return d

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "ModelConfig":
        """Inverse of ``to_dict``; unknown fields raise ValueError (missing ones take defaults)."""
        if not isinstance(d, dict):
            raise ValueError(f"ModelConfig: expected a dict, got {type(d).__name__}")
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"ModelConfig: unknown fields {sorted(unknown)}")
        d = dict(d)
        for name in ("interaction_weights", "light_weights"):
            if name in d:
                d[name] = tuple(float(w) for w in d[name])
        return cls(**d)

    def replace(self, **changes: Any) -> "ModelConfig":
        return dataclasses.replace(self, **changes)

    # ---------------------------------------------------------------- pipeline coupling
    def with_pipeline(self, pipeline_cfg) -> "ModelConfig":
        """Copy with raster size / channels, history, horizon and dt taken from a PipelineConfig.

        ``elements_as_nodes`` is left alone (it is the model's choice; ``check_pipeline`` flags
        a pipeline that disagrees, ``pipeline_for`` builds a matching one).

        ``pipeline_cfg``: ``tgn_ros.config.PipelineConfig`` or its ``to_dict()``.
        """
        p = _as_pipeline(pipeline_cfg)
        return self.replace(raster_channels=p.raster.channels, raster_height=p.raster.height,
                            raster_width=p.raster.width, history=p.history.history,
                            horizon=p.history.horizon, dt=float(p.history.dt))

    @property
    def typed_interactions(self) -> bool:
        """Whether the model predicts interaction types (f_ip) and its decoder is typed."""
        return self.interaction_prediction and self.interaction_types

    @property
    def decoder_reads_edge_probs(self) -> bool:
        """Whether the decoder reads edge probabilities (the typed RecurrentGraphDecoder of
        TrafficGraphNet): only then do ``decode``'s edge_probs override and teacher forcing matter."""
        return self.model_kind == "tgn" and self.typed_interactions and self.decoder == "recgraph"

    @property
    def state_dim(self) -> int:
        """Output state size the decoder head predicts: 4 (pos, vel) or 2 (pos only)."""
        return 4 if self.use_velocity else 2

    @property
    def edge_dim(self) -> int:
        """Edge feature size: relative position (2) + relative velocity (2) when enabled."""
        return 4 if self.edge_velocity else 2


def _as_pipeline(pipeline_cfg):
    if isinstance(pipeline_cfg, PipelineConfig):
        return pipeline_cfg
    return PipelineConfig.from_dict(pipeline_cfg)


def check_pipeline(cfg: ModelConfig, pipeline_cfg) -> None:
    """Raise ValueError listing every field where ``cfg`` disagrees with the pipeline config."""
    p = _as_pipeline(pipeline_cfg)
    problems = []
    pairs = [
        ("raster_channels", p.raster.channels, "raster.channels"),
        ("raster_height", p.raster.height, "raster.height"),
        ("raster_width", p.raster.width, "raster.width"),
        ("history", p.history.history, "history.history"),
        ("horizon", p.history.horizon, "history.horizon"),
    ]
    for name, want, where in pairs:
        if getattr(cfg, name) != want:
            problems.append(f"model {name}={getattr(cfg, name)} but pipeline {where}={want}")
    if abs(float(cfg.dt) - float(p.history.dt)) > 1e-9:
        problems.append(f"model dt={cfg.dt} but pipeline history.dt={p.history.dt}")
    if cfg.model_kind == "tgn" and cfg.elements_as_nodes == bool(p.raster.elements_in_raster):
        problems.append(f"model elements_as_nodes={cfg.elements_as_nodes} but pipeline "
                        f"raster.elements_in_raster={p.raster.elements_in_raster}")
    if problems:
        raise ValueError("model config does not match pipeline config: " + "; ".join(problems))


def pipeline_for(cfg: ModelConfig, resolution: float = 0.2):
    """A default PipelineConfig fitting a preset: elements rasterized when the model needs it.

    ``resolution`` m/px (0.2 = paper, 200x200).  Returns a ``PipelineConfig``.
    """
    elements_in_raster = (not cfg.elements_as_nodes) if cfg.model_kind == "tgn" else True
    return PipelineConfig(raster=RasterSpec(resolution=resolution, elements_in_raster=elements_in_raster))


_BASE = ModelConfig()
_RASTER13 = dict(elements_as_nodes=False, raster_channels=13)

# Table 3 of the paper, rows 0-9, and the baselines (section 4.2 / Appendix B).
PRESETS: Dict[str, ModelConfig] = {
    "tgn": _BASE,
    "table3_row0": _BASE,
    "table3_row1": _BASE.replace(light_prediction=False),
    "table3_row2": _BASE.replace(light_prediction=False, **_RASTER13),
    "table3_row3": _BASE.replace(use_velocity=False),
    "table3_row4": _BASE.replace(use_velocity=False, edge_velocity=False),
    "table3_row5": _BASE.replace(interaction_prediction=False),
    # not in the paper: row 5 with the interaction GNN kept ("no interaction types")
    "table3_row5b": _BASE.replace(interaction_types=False),
    "table3_row6": _BASE.replace(decoder="rnn"),
    "table3_row7": _BASE.replace(decoder="rnn", interaction_prediction=False),
    "table3_row8": _BASE.replace(decoder="mlp"),
    "table3_row9": _BASE.replace(decoder="mlp", interaction_prediction=False),
    # CPU-latency variant (not in the paper): 32-wide edge embeddings cut the decoder ~6x at
    # E ~ 4200; pair it with a coarser raster (pipeline_for(cfg, resolution=0.5) -> 80x80)
    "tgn_fast": _BASE.replace(edge_hidden=32),
    # baselines see traffic elements only through raster channels (Appendix B)
    "rasternet": _BASE.replace(model_kind="rasternet", decoder="rnn", interaction_prediction=False,
                               light_prediction=False, **_RASTER13),
    "spagnn": _BASE.replace(model_kind="spagnn", decoder="mlp", interaction_prediction=False,
                            light_prediction=False, **_RASTER13),
    "constvel": _BASE.replace(model_kind="constvel", interaction_prediction=False,
                              light_prediction=False, **_RASTER13),
}


def parse_overrides(items: Sequence[str]) -> Dict[str, Any]:
    """``FIELD=VALUE`` strings -> ModelConfig field overrides, each value parsed as the field's
    type (bool: true / false / 1 / 0; tuple: comma-separated floats).  ValueError for an item
    without ``=``, an unknown field or a bad value (``tgn export --set``, ``tgn train --init-set``)."""
    defaults = ModelConfig()
    out: Dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"expected FIELD=VALUE, got {item!r}")
        key, text = item.split("=", 1)
        if not hasattr(defaults, key):
            raise ValueError(f"unknown ModelConfig field {key!r}")
        kind = type(getattr(defaults, key))
        if kind is bool:
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"{key}: expected true/false, got {text!r}")
            out[key] = text.lower() in ("true", "1")
        elif kind is tuple:
            out[key] = tuple(float(v) for v in text.split(","))
        else:
            out[key] = kind(text)
    return out


def preset(name: str, pipeline_cfg=None, **overrides: Any) -> ModelConfig:
    """Named preset, optionally fitted to a pipeline config, with field overrides."""
    if name not in PRESETS:
        raise ValueError(f"unknown model preset {name!r}; known: {sorted(PRESETS)}")
    cfg = PRESETS[name]
    if pipeline_cfg is not None:
        cfg = cfg.with_pipeline(pipeline_cfg)
    return cfg.replace(**overrides) if overrides else cfg
