"""ONNX Runtime backend: an ONNX model file (``tgn_ros.model.onnx_export``) run on the CPU.

``load_onnx_model(path)`` returns a ``LoadedModel`` like ``tgn_ros.model.export.load_model``
does, whose ``module`` is an ``OnnxModule``: called with the tensors of
``GraphBatch.to_tensors()`` (by name) it returns the same output dict as the scripted module
(``traj`` (N, horizon, 4), ``edge_logits`` / ``edge_probs`` (E, 3), ``light_logits`` (N, 3),
and a K-mode model's ``mode_traj`` (N, K, horizon, 4) / ``mode_logits`` (N, K); float32 torch
tensors), so ``Predictor.run_model`` is the one inference path of both backends.

``onnx_model_path``: the node's rule for ``inference_backend: onnx``: ``model_path`` itself
when it ends in ``.onnx``, else the ``.onnx`` file beside it with the same stem
(``model.pt`` -> ``model.onnx``).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Dict, Tuple

import numpy as np
import torch
from torch import Tensor

from .base import check_inputs
from .export import LoadedModel, ModelLoadError, PathLike, validate_meta
from .onnx_export import INPUT_NAMES, META_KEY, output_names

_DTYPES = {"node_types": np.float32, "node_poses": np.float32, "past_states": np.float32,
           "edge_index": np.int64}


def onnx_model_path(path: PathLike) -> Path:
    """``path`` when it ends in ``.onnx``, else the ``.onnx`` beside it (same stem)."""
    path = Path(path)
    return path if path.suffix == ".onnx" else path.with_suffix(".onnx")


class OnnxModule:
    """An ONNX Runtime session called like the scripted module (see the module docstring).

    Inputs are checked against the model's history and raster shape first (``check_inputs``:
    ValueError naming the input, as the scripted module raises); float inputs are passed as
    float32, ``edge_index`` as int64; rasters must be uint8 (what ``GraphBatch.to_tensors`` gives;
    the exported graph takes no float rasters) else ValueError.
    """

    def __init__(self, session, history: int, channels: int, height: int, width: int,
                 outputs: Tuple[str, ...]):
        self.session = session
        self.history, self.channels, self.height, self.width = history, channels, height, width
        self.outputs = tuple(outputs)  # the output names (``onnx_export.output_names``)

    def eval(self) -> "OnnxModule":
        return self

    def __call__(self, node_types: Tensor, node_poses: Tensor, past_states: Tensor, rasters: Tensor,
                 edge_index: Tensor) -> Dict[str, Tensor]:
        check_inputs(node_types, node_poses, past_states, rasters, edge_index, self.history, self.channels,
                     self.height, self.width)
        given = {"node_types": node_types, "node_poses": node_poses, "past_states": past_states,
                 "rasters": rasters, "edge_index": edge_index}
        feeds = {}
        for name in INPUT_NAMES:
            arr = given[name].detach().cpu().numpy()
            if name == "rasters":
                if arr.dtype != np.uint8:
                    raise ValueError(f"rasters must be uint8 for the ONNX backend, got {arr.dtype}")
            else:
                arr = arr.astype(_DTYPES[name], copy=False)
            feeds[name] = np.ascontiguousarray(arr)
        outs = self.session.run(list(self.outputs), feeds)
        return {name: torch.from_numpy(np.asarray(v)) for name, v in zip(self.outputs, outs)}


def load_onnx_model(path: PathLike, threads: int = 1) -> LoadedModel:
    """Load an ONNX model file into an ONNX Runtime CPU session; raises ``ModelLoadError``
    naming ``path`` and the problem (missing file, not an ONNX model, no tgn_ros metadata, bad
    metadata, inputs / outputs not those of ``tgn export --format onnx``).

    ``threads``: intra-op threads (0 = ONNX Runtime's default, one per core); the pool's
    threads do not spin between runs (the node runs one inference per cycle).
    """
    path = Path(path)
    try:
        import onnxruntime as ort  # optional backend: only loaded when ONNX is asked for
    except ImportError as exc:
        raise ModelLoadError(f"ONNX model file {path}: onnxruntime cannot be imported ({exc}); "
                             "install requirements.txt") from None
    if not path.is_file():
        raise ModelLoadError(f"ONNX model file {path}: not found")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = max(0, int(threads))
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.log_severity_level = 3  # errors only (not the optimizer's notes)
    try:
        session = ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own Fail / InvalidProtobuf / ... types
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelLoadError(f"ONNX model file {path}: not a loadable ONNX model ({first})") from None
    props = session.get_modelmeta().custom_metadata_map
    raw = props.get(META_KEY)
    if not raw:
        raise ModelLoadError(f"ONNX model file {path}: no {META_KEY} metadata (not exported by "
                             "tgn export --format onnx?)")
    try:
        meta = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise ModelLoadError(f"ONNX model file {path}: {META_KEY} is not valid JSON ({exc})") from None
    try:
        cfg, pipe = validate_meta(meta, META_KEY)
    except ValueError as exc:
        raise ModelLoadError(f"ONNX model file {path}: {exc}") from None
    ins = [i.name for i in session.get_inputs()]
    outs = [o.name for o in session.get_outputs()]
    want = output_names(cfg)
    if sorted(ins) != sorted(INPUT_NAMES) or sorted(outs) != sorted(want):
        raise ModelLoadError(f"ONNX model file {path}: inputs {ins} / outputs {outs}, expected "
                             f"{list(INPUT_NAMES)} / {list(want)}")
    module = OnnxModule(session, cfg.history, cfg.raster_channels, cfg.raster_height, cfg.raster_width, want)
    return LoadedModel(module=module, meta=meta, model_config=cfg, pipeline_config=pipe, path=path)
