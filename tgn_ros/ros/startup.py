"""What ``TgnNode`` loads at start-up: the map file and the model, then the ``Predictor`` on them.

A missing or invalid file (or a directory given as one) raises ``StartupError`` naming the file;
``tgn_ros.ros.entry.main`` turns it into a fatal log line and exit code 1.
"""
from __future__ import annotations

import os
from typing import Dict, Mapping, Tuple

from ..model.backend import load_for_backend
from ..model.device import resolve_device
from ..model.export import LoadedModel, ModelLoadError
from ..predictor import Predictor
from ..scene.map_format import MapData, MapFormatError, load_map
from .node_params import fallback_spec, startup_overrides


class StartupError(RuntimeError):
    """The node cannot start (bad model / map file or parameter); the message names the cause."""


def load_map_file(path: str, fixed_frame: str) -> MapData:
    """The map at ``path``; its frame (when it names one) must be ``fixed_frame`` (no tf2)."""
    if os.path.isdir(path):
        raise StartupError(f"map_path {path!r} is a directory, not a map file")
    try:
        m = load_map(path)
    except MapFormatError as exc:
        raise StartupError(f"cannot load map_path {path!r}: {exc}") from None
    if m.frame_id and m.frame_id.lstrip("/") != fixed_frame.lstrip("/"):
        raise StartupError(f"map file {path!r} is in frame {m.frame_id!r} but fixed_frame is "
                           f"{fixed_frame!r} (no tf2 here: they must be the same)")
    return m


def load_model_file(path: str, prm: Mapping[str, object]) -> Tuple[LoadedModel, str]:
    """The model at ``path`` and which backend runs it, and why (``Predictor.backend_note``), by
    the node parameters ``inference_backend`` (``tgn_ros.model.backend``: auto, torchscript or
    onnx), ``device`` (where the TorchScript model runs, ``tgn_ros.model.device``) and
    ``torch_threads``."""
    if os.path.isdir(path):
        raise StartupError(f"model_path {path!r} is a directory, not a model file")
    try:
        device = resolve_device(str(prm["device"]))
    except ValueError as exc:
        raise StartupError(f"parameter 'device': {exc}") from None
    try:
        model, backend, why = load_for_backend(path, str(prm["inference_backend"]), device,
                                               threads=int(prm["torch_threads"]))
    except ValueError as exc:
        raise StartupError(f"parameter 'device': {prm['device']!r}: {exc}") from None
    except ModelLoadError as exc:
        raise StartupError(f"cannot load model_path {path!r}: {exc}") from None
    return model, f"{backend}, {why}"


def make_predictor(model: LoadedModel, backend_note: str, map_data: MapData, prm: Mapping[str, object],
                   model_values: Mapping[str, object], fixed_frame: str) -> Predictor:
    """The ``Predictor`` of ``model`` (of ``load_model_file``) on ``map_data``, set up from the node
    parameters ``prm``: the model's own pipeline configuration, except the ``MODEL_PARAMS``
    parameters whose values differ from the model's (``model_values``: ``model_parameters``)."""
    predictor = Predictor(model, map_data, fixed_frame=fixed_frame,
                          torch_threads=int(prm["torch_threads"]), node_bucket=int(prm["node_bucket"]),
                          edge_bucket=int(prm["edge_bucket"]),
                          map_encoder_precision=str(prm["map_encoder_precision"]),
                          fallback=fallback_spec(prm), **startup_overrides(prm, model_values))
    predictor.ego_id = prm["ego_id"] or None
    predictor.backend_note = backend_note
    return predictor
