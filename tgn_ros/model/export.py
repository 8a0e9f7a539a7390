"""TorchScript export / loading, and the training checkpoint format.

Exported model (``export_model``): ``torch.jit.script`` (never trace) of the eval-mode model,
saved with ``_extra_files={"meta.json": ...}``.  ``meta.json`` (format version 1)::

    {"format": "tgn_ros.model", "format_version": 1, "tgn_ros_version": "0.1.0",
     "torch_version": "...", "created_unix": 1.7e9,
     "model_config": ModelConfig.to_dict(), "pipeline_config": PipelineConfig.to_dict(),
     "history": 5, "horizon": 12, "dt": 0.5,
     "raster": {"channels": 7, "height": 200, "width": 200, "resolution": 0.2},
     "class_names": {"interaction": [...], "light": [...], "node_type": [...]},
     "manifest_hash": "<training data manifest hash or ''>", "extra": {...},
     "interaction_decision": {...}}   # optional: the calibrated rule (tgn_ros.interactions.interaction_decision)

``write_meta(src, dst, updates)`` saves a copy of an exported model with top-level metadata fields
added or replaced (the scripted module and its weights unchanged; ``tgn calibrate`` uses it).

The scripted module has ``forward(node_types, node_poses, past_states, rasters, edge_index)``
and ``decode(..., edge_probs: Optional[Tensor], node_type_override: Optional[Tensor])``
(see ``tgn_ros.model.base`` and ``tgn_ros.model.tgn``).  ``load_model`` validates the metadata against this code's
conventions and raises ``ModelLoadError`` (naming the file) for a missing file, a file that is
not a TorchScript zip (or is truncated / corrupt), a missing ``meta.json`` or bad metadata.

Checkpoint (``save_checkpoint`` / ``load_checkpoint``, for the training loop): a ``torch.save``
dict with ``"format": "tgn_ros.checkpoint"``, ``"format_version": 1``, ``"model_state"``
(state_dict), ``"model_config"`` (dict), ``"pipeline_config"`` (dict), ``"manifest_hash"``
(str) and optional ``"optimizer_state"``, ``"epoch"``, ``"step"``, ``"extra"`` (resumable
training); loaded with ``weights_only=True``.
"""
from __future__ import annotations

import io
import json
import os
import tempfile
import time
import warnings
import zipfile
import zlib
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Optional, Union

import torch
from torch import nn

from .. import __version__
from ..config import PipelineConfig
from ..interactions.interaction_decision import META_KEY as DECISION_META_KEY
from ..interactions.interaction_decision import InteractionDecision
from ..types import INTERACTION_NAMES, LIGHT_CLASS_NAMES, NODE_TYPE_NAMES
from .config import ModelConfig, check_pipeline
from .registry import build_model

MODEL_FORMAT = "tgn_ros.model"
MODEL_FORMAT_VERSION = 1
CHECKPOINT_FORMAT = "tgn_ros.checkpoint"
CHECKPOINT_FORMAT_VERSION = 1
META_NAME = "meta.json"
REQUIRED_META = ("format", "format_version", "tgn_ros_version", "model_config", "pipeline_config",
                 "history", "horizon", "dt", "class_names", "manifest_hash")

PathLike = Union[str, os.PathLike]


@contextmanager
def quiet_torchscript():
    """Silence torch's "torch.jit.* is deprecated" DeprecationWarnings (expected, docs/design.md)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"`torch\.jit\.\w+` is deprecated", category=DeprecationWarning)
        yield


class ModelLoadError(RuntimeError):
    """An exported model or checkpoint cannot be used; the message names the file and why."""


@dataclass
class LoadedModel:
    """A loaded exported model: the scripted module (eval mode) and its parsed metadata."""

    module: torch.jit.ScriptModule
    meta: Dict[str, Any]
    model_config: ModelConfig
    pipeline_config: PipelineConfig
    path: Path

    @property
    def manifest_hash(self) -> str:
        return str(self.meta.get("manifest_hash", ""))


def class_names() -> Dict[str, list]:
    return {"interaction": list(INTERACTION_NAMES), "light": list(LIGHT_CLASS_NAMES),
            "node_type": list(NODE_TYPE_NAMES)}


def _pipeline_dict(pipeline_cfg) -> Dict[str, Any]:
    if isinstance(pipeline_cfg, PipelineConfig):
        return pipeline_cfg.to_dict()
    return PipelineConfig.from_dict(pipeline_cfg).to_dict()  # validates and normalises


def build_meta(cfg: ModelConfig, pipeline_cfg, extra_meta: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    """The ``meta.json`` dict for ``cfg`` + pipeline config (validated to match each other)."""
    pipe = _pipeline_dict(pipeline_cfg)
    check_pipeline(cfg, pipe)
    p = PipelineConfig.from_dict(pipe)
    extra = dict(extra_meta or {})
    decision = extra.pop(DECISION_META_KEY, None)
    meta = {
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        "tgn_ros_version": __version__,
        "torch_version": torch.__version__,
        "created_unix": time.time(),
        "model_config": cfg.to_dict(),
        "pipeline_config": pipe,
        "history": cfg.history,
        "horizon": cfg.horizon,
        "dt": cfg.dt,
        "raster": {"channels": p.raster.channels, "height": p.raster.height, "width": p.raster.width,
                   "resolution": p.raster.resolution},
        "class_names": class_names(),
        "manifest_hash": str(extra.pop("manifest_hash", "")),
        "extra": extra,
    }
    if decision is not None:  # stored at the top level, validated
        meta[DECISION_META_KEY] = InteractionDecision.from_meta({DECISION_META_KEY: decision}).to_meta()
    return meta


def atomic_write(path: Path, write) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=str(path.parent))
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def export_model(model: nn.Module, cfg: ModelConfig, pipeline_cfg, path: PathLike,
                 extra_meta: Optional[Dict[str, Any]] = None) -> Path:
    """Script ``model`` (in eval mode) and save it with ``meta.json`` to ``path`` (atomic).

    ``pipeline_cfg``: ``PipelineConfig`` or its dict; must match ``cfg`` (raster size and
    channels, history, horizon, dt, element representation) else ValueError.
    ``extra_meta``: free JSON-serialisable dict; its ``"manifest_hash"`` key (training data
    manifest) is stored at the top level.  The model's train/eval mode is restored afterwards.
    """
    path = Path(path)
    meta = build_meta(cfg, pipeline_cfg, extra_meta)
    text = json.dumps(meta, indent=1, sort_keys=True)
    was_training = model.training
    model.eval()
    try:
        with quiet_torchscript():
            scripted = torch.jit.script(model)
    finally:
        model.train(was_training)
    buf = io.BytesIO()  # in memory: the archive's inner folder is then "archive", not the tmp name
    with quiet_torchscript():
        torch.jit.save(scripted, buf, _extra_files={META_NAME: text})
    atomic_write(path, lambda tmp: Path(tmp).write_bytes(buf.getvalue()))
    return path


def validate_meta(meta: Any, where: str = "meta.json") -> tuple:
    """Check a parsed meta.json; -> (ModelConfig, PipelineConfig).  Raises ValueError (why)."""
    if not isinstance(meta, dict):
        raise ValueError(f"{where} must be a JSON object")
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        raise ValueError(f"{where} lacks fields {missing}")
    if meta["format"] != MODEL_FORMAT:
        raise ValueError(f"{where}: format is {meta['format']!r}, expected {MODEL_FORMAT!r}")
    if meta["format_version"] != MODEL_FORMAT_VERSION:
        raise ValueError(f"{where}: unsupported format_version {meta['format_version']!r} "
                         f"(this tgn_ros {__version__} reads version {MODEL_FORMAT_VERSION})")
    try:
        cfg = ModelConfig.from_dict(meta["model_config"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: bad model_config: {exc}") from None
    try:
        pipe = PipelineConfig.from_dict(meta["pipeline_config"])
    except (TypeError, ValueError, AttributeError) as exc:
        raise ValueError(f"{where}: bad pipeline_config: {exc}") from None
    try:
        check_pipeline(cfg, pipe)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    for name in ("history", "horizon"):
        if meta[name] != getattr(cfg, name):
            raise ValueError(f"{where}: {name}={meta[name]!r} but model_config.{name}={getattr(cfg, name)}")
    if not isinstance(meta["dt"], (int, float)) or abs(float(meta["dt"]) - cfg.dt) > 1e-9:
        raise ValueError(f"{where}: dt={meta['dt']!r} but model_config.dt={cfg.dt}")
    names = meta["class_names"]
    if names != class_names():
        raise ValueError(f"{where}: class_names {names!r} differ from this code's {class_names()!r} "
                         "(the model was trained with another class order)")
    if not isinstance(meta["manifest_hash"], str):
        raise ValueError(f"{where}: manifest_hash must be a string")
    try:
        InteractionDecision.from_meta(meta)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    return cfg, pipe


def load_model(path: PathLike, map_location: str = "cpu", optimize: bool = False) -> LoadedModel:
    """Load an exported model; raises ``ModelLoadError`` naming ``path`` and the problem.

    ``optimize``: also ``torch.jit.freeze`` (keeping ``decode``) + ``optimize_for_inference``
    the module for this machine (~10-15 % faster on CPU; same outputs to ~1e-6).  An optimized
    module cannot be saved again, so this is for inference processes (the node), not tools.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelLoadError(f"model file {path}: not found")
    if not zipfile.is_zipfile(path):
        raise ModelLoadError(f"model file {path}: not a TorchScript archive (not a zip file, or truncated)")
    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
            if bad is not None:
                raise ModelLoadError(f"model file {path}: corrupt archive member {bad}")
    except (zipfile.BadZipFile, OSError, EOFError, zlib.error, ValueError) as exc:
        raise ModelLoadError(f"model file {path}: corrupt archive ({exc})") from None
    extra = {META_NAME: ""}
    try:
        with quiet_torchscript():
            module = torch.jit.load(str(path), map_location=map_location, _extra_files=extra)
    except Exception as exc:  # torch raises RuntimeError / ValueError variants for bad archives
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelLoadError(f"model file {path}: not a loadable TorchScript model ({first})") from None
    raw = extra[META_NAME]
    if not raw:
        raise ModelLoadError(f"model file {path}: no {META_NAME} inside (not exported by tgn export?)")
    try:
        meta = json.loads(raw.decode("utf-8") if isinstance(raw, (bytes, bytearray)) else raw)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelLoadError(f"model file {path}: {META_NAME} is not valid JSON ({exc})") from None
    try:
        cfg, pipe = validate_meta(meta)
    except ValueError as exc:
        raise ModelLoadError(f"model file {path}: {exc}") from None
    for method in ("forward", "decode"):
        if not hasattr(module, method):
            raise ModelLoadError(f"model file {path}: scripted module has no {method}() method")
    module.eval()
    if optimize:
        try:
            with quiet_torchscript():
                module = torch.jit.optimize_for_inference(torch.jit.freeze(module, preserved_attrs=["decode"]))
        except Exception as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ModelLoadError(f"model file {path}: loads, but cannot be optimized ({first}); "
                                 "load it with optimize=False") from None
    return LoadedModel(module=module, meta=meta, model_config=cfg, pipeline_config=pipe, path=path)


def write_meta(src: PathLike, dst: PathLike, updates: Dict[str, Any]) -> Path:
    """Copy the exported model ``src`` to ``dst`` (atomic) with top-level ``meta.json`` fields
    ``updates`` added or replaced; the scripted module (weights, code) is saved unchanged.
    Raises ``ModelLoadError`` for an unusable ``src`` and ValueError for metadata that would not
    validate."""
    lm = load_model(src)
    meta = dict(lm.meta)
    meta.update(updates)
    validate_meta(meta, "updated meta.json")
    text = json.dumps(meta, indent=1, sort_keys=True)
    buf = io.BytesIO()
    with quiet_torchscript():
        torch.jit.save(lm.module, buf, _extra_files={META_NAME: text})
    dst = Path(dst)
    atomic_write(dst, lambda tmp: Path(tmp).write_bytes(buf.getvalue()))
    return dst


# ------------------------------------------------------------------------------ checkpoints
def save_checkpoint(path: PathLike, model: nn.Module, cfg: ModelConfig, pipeline_cfg,
                    manifest_hash: str = "", optimizer: Optional[torch.optim.Optimizer] = None,
                    epoch: Optional[int] = None, step: Optional[int] = None,
                    extra: Optional[Dict[str, Any]] = None) -> Path:
    """Write a training checkpoint (atomic).  See the module docstring for the format."""
    path = Path(path)
    pipe = _pipeline_dict(pipeline_cfg)
    check_pipeline(cfg, pipe)
    ckpt: Dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_FORMAT_VERSION,
        "tgn_ros_version": __version__,
        "model_state": model.state_dict(),
        "model_config": cfg.to_dict(),
        "pipeline_config": pipe,
        "manifest_hash": str(manifest_hash),
        "extra": dict(extra or {}),
    }
    if optimizer is not None:
        ckpt["optimizer_state"] = optimizer.state_dict()
    if epoch is not None:
        ckpt["epoch"] = int(epoch)
    if step is not None:
        ckpt["step"] = int(step)
    atomic_write(path, lambda tmp: torch.save(ckpt, tmp))
    return path


def load_checkpoint(path: PathLike) -> Dict[str, Any]:
    """Read and validate a checkpoint; raises ``ModelLoadError`` naming the file.

    Returns the dict with ``"model_config"`` replaced by a ``ModelConfig`` and
    ``"pipeline_config"`` by a ``PipelineConfig``.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelLoadError(f"checkpoint {path}: not found")
    try:
        ckpt = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelLoadError(f"checkpoint {path}: cannot be read ({first})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ModelLoadError(f"checkpoint {path}: not a tgn_ros checkpoint (format field missing or wrong)")
    if ckpt.get("format_version") != CHECKPOINT_FORMAT_VERSION:
        raise ModelLoadError(f"checkpoint {path}: unsupported format_version {ckpt.get('format_version')!r}")
    for key in ("model_state", "model_config", "pipeline_config", "manifest_hash"):
        if key not in ckpt:
            raise ModelLoadError(f"checkpoint {path}: missing {key!r}")
    try:
        cfg = ModelConfig.from_dict(ckpt["model_config"])
        pipe = PipelineConfig.from_dict(ckpt["pipeline_config"])
        check_pipeline(cfg, pipe)
    except (TypeError, ValueError) as exc:
        raise ModelLoadError(f"checkpoint {path}: bad config: {exc}") from None
    out = dict(ckpt)
    out["model_config"] = cfg
    out["pipeline_config"] = pipe
    return out


def model_from_checkpoint(path: PathLike) -> tuple:
    """-> (model in eval mode with the checkpoint's weights, checkpoint dict)."""
    ckpt = load_checkpoint(path)
    model = build_model(ckpt["model_config"])
    try:
        model.load_state_dict(ckpt["model_state"])
    except RuntimeError as exc:
        raise ModelLoadError(f"checkpoint {path}: weights do not fit its model_config ({str(exc).splitlines()[0]})") from None
    return model.eval(), ckpt
