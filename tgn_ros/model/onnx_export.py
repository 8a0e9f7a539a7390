"""ONNX export of a model (``tgn export --format onnx``), run by ``tgn_ros.model.onnx_runtime``.

File format: an ONNX model (opset ``ONNX_OPSET``) with

* inputs ``node_types`` (N, 7) float32, ``node_poses`` (N, 3) float32, ``past_states``
  (N, history, 6) float32, ``rasters`` (N, C, H, W) uint8, ``edge_index`` (2, E) int64 — the
  tensors of ``GraphBatch.to_tensors()``; N and E are dynamic axes (any graph size, including a
  single node and no edges);
* outputs ``traj`` (N, horizon, 4), ``edge_logits`` (E, 3), ``edge_probs`` (E, 3),
  ``light_logits`` (N, 3), and for a K-mode model (``ModelConfig.modes`` > 1) ``mode_traj``
  (N, K, horizon, 4) and ``mode_logits`` (N, K) — the dict the scripted module's ``forward``
  returns, by name (``output_names``);
* ``metadata_props[META_KEY]``: the same ``meta.json`` text the TorchScript export stores
  (``tgn_ros.model.export.build_meta``: model config, pipeline config, class names, ...), so
  the node rasterizes what the model expects, and ``onnx_opset``.

Only ``forward`` is exported (no ``decode`` overrides: counterfactuals need TorchScript).

The eager model is traced by torch's TorchScript-based ONNX exporter (``dynamo=False``; torch
warns that it is deprecated, like TorchScript itself: its successor, the ``torch.export``-based
exporter, needs ``onnxscript`` and protobuf >= 4, which commonroad-io's protobuf 3.20 pin rules
out here) in eval mode, with the map encoder's per-chunk evaluation off
(``MapEncoder.eval_chunk`` raised for the trace, so the convolutions see all N rasters at once;
same function) and float32 convolutions.  The trace records no data-dependent branch of the
model (the input checks only raise), and the tests check the exported graph against the
scripted model on other node and edge counts than the traced ones.  Message passing sums with
``index_add_``; torch's own ONNX translation of it is wrong for repeated indices (it warns so),
and every node with two incoming edges repeats one, so ``_index_add_symbolic`` translates it to
``ScatterND(reduction="add")`` over rows (opset >= 16; ``ScatterElements`` would be the
element-wise form, ~30x slower in ONNX Runtime).

A model file exported by ``tgn export`` (TorchScript) is converted by building the eager model
from its ``meta.json`` and loading the scripted module's weights (``eager_from_loaded``).
"""
from __future__ import annotations

import io
import json
import warnings
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Dict, Iterator, Optional, Tuple

import torch
from torch import Tensor, nn

from ..types import NodeType
from .config import ModelConfig
from .export import (META_NAME, LoadedModel, ModelLoadError, PathLike, atomic_write, build_meta, load_model,
                     model_from_checkpoint, validate_meta)
from .registry import build_model

ONNX_OPSET = 17
META_KEY = "tgn_ros.meta"
INPUT_NAMES = ("node_types", "node_poses", "past_states", "rasters", "edge_index")
OUTPUT_NAMES = ("traj", "edge_logits", "edge_probs", "light_logits")
MODE_OUTPUT_NAMES = ("mode_traj", "mode_logits")  # a K-mode model's outputs besides OUTPUT_NAMES
DYNAMIC_AXES = {"node_types": {0: "N"}, "node_poses": {0: "N"}, "past_states": {0: "N"}, "rasters": {0: "N"},
                "edge_index": {1: "E"}, "traj": {0: "N"}, "edge_logits": {0: "E"}, "edge_probs": {0: "E"},
                "light_logits": {0: "N"}, "mode_traj": {0: "N"}, "mode_logits": {0: "N"}}


def output_names(cfg: ModelConfig) -> Tuple[str, ...]:
    """The ONNX outputs of a model of ``cfg``, in order: ``OUTPUT_NAMES``, then
    ``MODE_OUTPUT_NAMES`` with K > 1 modes."""
    return OUTPUT_NAMES + (MODE_OUTPUT_NAMES if cfg.modes > 1 else ())


class _OutputTuple(nn.Module):
    """``model``'s forward with the output dict as a tuple in ``names`` order."""

    def __init__(self, model: nn.Module, names: Tuple[str, ...]):
        super().__init__()
        self.model = model
        self.names = names

    def forward(self, node_types: Tensor, node_poses: Tensor, past_states: Tensor, rasters: Tensor,
                edge_index: Tensor) -> Tuple[Tensor, ...]:
        out = self.model(node_types, node_poses, past_states, rasters, edge_index)
        return tuple(out[k] for k in self.names)


def _index_add_symbolic(g, self, dim, index, source, alpha=None):
    """aten::index_add(self (N, ...), 0, index (E,), source (E, ...)) -> ScatterND(reduction add)."""
    from torch.onnx import symbolic_helper as sh  # the exporter's helpers: needed at export only

    if sh._maybe_get_const(dim, "i") != 0:
        raise RuntimeError("ONNX export: index_add is supported along dim 0 only")
    if alpha is not None and not sh._is_none(alpha) and sh._maybe_get_const(alpha, "f") != 1:
        raise RuntimeError("ONNX export: index_add with alpha != 1 is not supported")
    # ScatterND over rows: indices (E, 1) pick the row of ``self`` each source row is added to
    idx = g.op("Unsqueeze", index, g.op("Constant", value_t=torch.tensor([1], dtype=torch.int64)))
    return g.op("ScatterND", self, idx, source, reduction_s="add")


@contextmanager
def _export_mode(model: nn.Module) -> Iterator[nn.Module]:
    """``model`` in eval mode, map encoder unchunked and in float32, ``index_add`` translated;
    everything restored afterwards."""
    was_training = model.training
    enc = getattr(getattr(model, "encoder", None), "map", None)
    saved = (enc.eval_chunk, enc.bf16) if enc is not None else None
    model.eval()
    if enc is not None:
        enc.eval_chunk, enc.bf16 = 1 << 40, False
    torch.onnx.register_custom_op_symbolic("aten::index_add", _index_add_symbolic, ONNX_OPSET)
    try:
        yield model
    finally:
        torch.onnx.unregister_custom_op_symbolic("aten::index_add", ONNX_OPSET)
        if enc is not None:
            enc.eval_chunk, enc.bf16 = saved
        model.train(was_training)


def example_inputs(cfg: ModelConfig, n_actors: int = 3, n_elements: int = 2, seed: int = 0) -> Dict[str, Tensor]:
    """A small graph for tracing and checks: actors (vehicles) all connected, each element
    connected both ways to actor 0; random states, poses and rasters (``GraphBatch.to_tensors``
    dtypes and shapes)."""
    g = torch.Generator().manual_seed(seed)
    n = n_actors + n_elements
    types = torch.zeros(n, 7)
    types[:n_actors, NodeType.VEHICLE] = 1
    types[n_actors:, NodeType.RED_LIGHT] = 1
    past = torch.randn(n, cfg.history, 6, generator=g)
    past[..., 4:] = 1
    pairs = [(i, j) for i in range(n_actors) for j in range(n_actors) if i != j]
    if n_actors:
        pairs += [(k, 0) for k in range(n_actors, n)] + [(0, k) for k in range(n_actors, n)]
    rasters = (torch.rand(n, cfg.raster_channels, cfg.raster_height, cfg.raster_width, generator=g) > 0.7)
    return {"node_types": types, "node_poses": torch.randn(n, 3, generator=g) * 10, "past_states": past,
            "rasters": rasters.to(torch.uint8) * 255,
            "edge_index": torch.tensor(pairs, dtype=torch.int64).reshape(-1, 2).t().contiguous()}


def onnx_bytes(model: nn.Module, cfg: ModelConfig) -> bytes:
    """The traced ONNX model of ``model`` (see the module docstring), without metadata."""
    x = example_inputs(cfg)
    names = output_names(cfg)
    buf = io.BytesIO()
    with _export_mode(model), warnings.catch_warnings(), torch.no_grad():
        # expected warnings: the legacy exporter's deprecation, the tracer's note on every Python
        # branch on a shape (the input checks), torch's index_add note (replaced, see above)
        warnings.simplefilter("ignore")
        torch.onnx.export(_OutputTuple(model, names).eval(), tuple(x[k] for k in INPUT_NAMES), buf, dynamo=False,
                          input_names=list(INPUT_NAMES), output_names=list(names),
                          dynamic_axes={k: v for k, v in DYNAMIC_AXES.items() if k in INPUT_NAMES + names},
                          opset_version=ONNX_OPSET, do_constant_folding=True)
    return buf.getvalue()


def export_onnx(model: nn.Module, cfg: ModelConfig, pipeline_cfg, path: PathLike,
                extra_meta: Optional[Dict[str, Any]] = None, meta: Optional[Dict[str, Any]] = None) -> Path:
    """Export ``model`` to ONNX at ``path`` (atomic) with its meta in ``metadata_props``.

    ``meta``: the meta dict to store (e.g. that of a TorchScript file being converted; checked by
    ``validate_meta`` against ``cfg``); default ``build_meta(cfg, pipeline_cfg, extra_meta)``.
    The model's train/eval mode is restored afterwards.
    """
    import onnx  # the ONNX protobuf package: only the exporter needs it

    path = Path(path)
    if meta is None:
        meta = build_meta(cfg, pipeline_cfg, extra_meta)
    else:
        meta_cfg, _ = validate_meta(meta)
        if meta_cfg != cfg:
            raise ValueError("export_onnx: meta's model_config differs from cfg")
    proto = onnx.load_model_from_string(onnx_bytes(model, cfg))
    proto.producer_name = "tgn_ros"
    onnx.helper.set_model_props(proto, {META_KEY: json.dumps(meta, indent=1, sort_keys=True),
                                        "onnx_opset": str(ONNX_OPSET)})
    onnx.checker.check_model(proto)
    data = proto.SerializeToString()
    atomic_write(path, lambda tmp: Path(tmp).write_bytes(data))
    return path


def eager_from_loaded(loaded: LoadedModel) -> nn.Module:
    """The eager model (eval mode) of a loaded TorchScript model: built from its meta's
    model config, weights from the scripted module's state dict (which also lists the
    non-persistent buffers derived from the config; those are left as built)."""
    model = build_model(loaded.model_config)
    wanted = set(model.state_dict())
    state = {k: v.clone() for k, v in loaded.module.state_dict().items() if k in wanted}
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise ModelLoadError(f"model file {loaded.path}: weights do not fit its model_config "
                             f"({str(exc).splitlines()[0]})") from None
    return model.eval()


def eager_from_file(path: PathLike) -> Tuple[nn.Module, ModelConfig, Any, Dict[str, Any]]:
    """A training checkpoint or a TorchScript model file -> (eager model in eval mode, model
    config, pipeline config, meta to store).  Raises ``ModelLoadError`` naming the file when it
    is neither."""
    path = Path(path)
    if _is_exported_model(path):
        loaded = load_model(path)
        meta = json.loads(json.dumps(loaded.meta))  # a deep copy
        meta.setdefault("extra", {})["converted_from"] = path.name
        return eager_from_loaded(loaded), loaded.model_config, loaded.pipeline_config, meta
    try:
        model, ckpt = model_from_checkpoint(path)
    except ModelLoadError as exc:
        raise ModelLoadError(f"{path}: neither a training checkpoint nor an exported model ({exc})") from None
    extra = dict(ckpt.get("extra") or {})
    extra.update({"manifest_hash": ckpt["manifest_hash"], "random_init": False, "checkpoint": str(path)})
    for key in ("epoch", "step"):
        if key in ckpt:
            extra[key] = ckpt[key]
    cfg, pipe = ckpt["model_config"], ckpt["pipeline_config"]
    return model, cfg, pipe, build_meta(cfg, pipe, extra)


def _is_exported_model(path: Path) -> bool:
    """True for a TorchScript archive holding ``extra/meta.json`` (``export_model``'s files);
    a checkpoint (``torch.save``, also a zip) has none."""
    try:
        with zipfile.ZipFile(path) as zf:
            return any(name.endswith("/extra/" + META_NAME) for name in zf.namelist())
    except (zipfile.BadZipFile, OSError):
        return False
