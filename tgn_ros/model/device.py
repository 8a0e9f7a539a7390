"""Where the model runs: ``cpu`` (the default everywhere), ``cuda`` / ``cuda:N`` on a CUDA build
of torch with a GPU, or ``auto`` (the first GPU when torch sees one, else the CPU).

``resolve_device`` turns the node parameter / ``--device`` option into a ``torch.device`` and
raises ``ValueError`` naming the cause when the request cannot be met (no CUDA build, no GPU, a
GPU index out of range), so a node asked for a GPU it cannot have stops at start-up instead of
running elsewhere.  ``module_device`` tells where a loaded module's weights are; ``run_model``
(``tgn_ros.predictor``) moves a graph's tensors there and the outputs back to the CPU, so
everything around the model (pipeline, postprocess, messages) stays on the CPU.
"""
from __future__ import annotations

import torch

DEVICE_CHOICES = ("cpu", "cuda", "auto")  # plus "cuda:N"


def resolve_device(name: str) -> torch.device:
    """``cpu`` | ``cuda`` | ``cuda:N`` | ``auto`` -> a device this process can use (ValueError
    otherwise)."""
    text = str(name).strip().lower()
    if text == "cpu":
        return torch.device("cpu")
    if text == "auto":
        return torch.device("cuda", 0) if torch.cuda.is_available() else torch.device("cpu")
    if text == "cuda" or text.startswith("cuda:"):
        index = 0
        if text.startswith("cuda:"):
            try:
                index = int(text[5:])
            except ValueError:
                raise ValueError(f"device {name!r}: the GPU index after 'cuda:' must be an integer") from None
        if not torch.cuda.is_available():
            build = "a CUDA build" if torch.version.cuda else "a CPU-only build"
            raise ValueError(f"device {name!r}: no usable GPU (torch {torch.__version__} is {build}, "
                             f"torch.cuda.is_available() is False); use device cpu or auto")
        count = torch.cuda.device_count()
        if index < 0 or index >= count:
            raise ValueError(f"device {name!r}: GPU index out of range (this machine has {count})")
        return torch.device("cuda", index)
    raise ValueError(f"device {name!r}: expected one of {DEVICE_CHOICES} or cuda:N")


def module_device(module) -> torch.device:
    """The device of a module's first parameter or buffer; the CPU for modules without tensors
    (constant velocity) and for non-torch runners (ONNX Runtime)."""
    for getter in ("parameters", "buffers"):
        items = getattr(module, getter, None)
        if items is None:
            continue
        for t in items():
            return t.device
    return torch.device("cpu")
