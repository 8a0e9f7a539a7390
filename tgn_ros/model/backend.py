"""Which inference backend runs a model file (the node parameter ``inference_backend``).

* ``torchscript``: the TorchScript file (``tgn_ros.model.export.load_model``) on ``device``.
* ``onnx``: ONNX Runtime on the CPU (``tgn_ros.model.onnx_runtime``) with ``model_path`` when it
  ends in ``.onnx``, else the ``.onnx`` file beside it (``model.pt`` -> ``model.onnx``).
* ``auto`` (the node's default): ONNX Runtime when the model runs on the CPU and an ONNX file of
  the same model lies beside the TorchScript file, else TorchScript.  "The same model" means the
  ``.onnx`` was converted from the TorchScript file as it is now (``tgn export MODEL.pt --format
  onnx``): its metadata is the TorchScript file's ``meta.json`` plus ``extra.converted_from``
  (``same_model``).  A later ``tgn calibrate`` or export of the TorchScript file changes its
  ``meta.json``, so a stale ``.onnx`` is not used.  A
  ``model_path`` ending in ``.onnx`` is ONNX Runtime; ``device`` other than the CPU is
  TorchScript (ONNX Runtime runs on the CPU only here).

``load_for_backend`` returns the loaded model (both backends give a ``LoadedModel`` that
``Predictor.run_model`` calls the same way) and the backend in effect with the reason, for the
node's start-up line.
"""
from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

import torch

from .export import META_NAME, LoadedModel, ModelLoadError, PathLike, load_model
from .onnx_runtime import load_onnx_model, onnx_model_path

BACKENDS = ("auto", "torchscript", "onnx")


def stored_meta(path: PathLike) -> Optional[Dict[str, Any]]:
    """The ``meta.json`` of a TorchScript file read from its zip (the module is not loaded);
    None when the file has none or cannot be read."""
    try:
        with zipfile.ZipFile(path) as zf:
            names = [n for n in zf.namelist() if n.endswith("/extra/" + META_NAME)]
            if not names:
                return None
            return json.loads(zf.read(names[0]).decode("utf-8"))
    except (OSError, zipfile.BadZipFile, ValueError, UnicodeDecodeError):
        return None


def same_model(onnx_meta: Dict[str, Any], ts_meta: Dict[str, Any]) -> bool:
    """True when ONNX metadata ``onnx_meta`` is that of a conversion of the TorchScript file
    whose ``meta.json`` is ``ts_meta`` (equal except for ``extra.converted_from``)."""
    def strip(meta: Dict[str, Any]) -> Dict[str, Any]:
        out = dict(meta)
        extra = dict(out.get("extra") or {})
        extra.pop("converted_from", None)
        out["extra"] = extra
        return out

    return strip(onnx_meta) == strip(ts_meta)


def load_for_backend(path: PathLike, backend: str, device: torch.device,
                     threads: int = 1) -> Tuple[LoadedModel, str, str]:
    """(loaded model, backend in effect, why) for ``inference_backend`` = ``backend`` (module
    docstring); ``threads``: ONNX Runtime's intra-op threads.  Raises ``ModelLoadError`` for a
    file that cannot be loaded and ValueError for an unknown backend or ``onnx`` on a device
    other than the CPU."""
    if backend not in BACKENDS:
        raise ValueError(f"inference_backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    path = Path(path)
    onnx_path = onnx_model_path(path)
    if backend == "onnx" or (backend == "auto" and path.suffix == ".onnx"):
        if device.type != "cpu":
            raise ValueError(f"device {device} was asked for, but ONNX Runtime runs on the CPU only "
                             "(use device cpu, or inference_backend torchscript)")
        why = "asked for" if backend == "onnx" else "auto: model_path is an ONNX file"
        return load_onnx_model(onnx_path, threads=threads), "onnx", why
    if backend == "torchscript":
        return load_model(path, map_location=str(device)), "torchscript", "asked for"
    if device.type != "cpu":
        return load_model(path, map_location=str(device)), "torchscript", f"auto: device {device}"
    if not onnx_path.is_file():
        return load_model(path), "torchscript", f"auto: no {onnx_path.name} beside the model"
    meta = stored_meta(path)
    if meta is None:  # not a readable TorchScript file: load_model names the problem
        return load_model(path), "torchscript", "auto"
    try:
        onnx_model = load_onnx_model(onnx_path, threads=threads)
    except ModelLoadError as exc:
        return load_model(path), "torchscript", f"auto: {onnx_path.name} beside the model is not usable ({exc})"
    if not same_model(onnx_model.meta, meta):
        return load_model(path), "torchscript", \
            f"auto: {onnx_path.name} beside the model is from another model (its meta.json differs)"
    return onnx_model, "onnx", f"auto: {onnx_path.name} beside the model holds the same model"
