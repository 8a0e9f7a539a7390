"""Inference precision of the map encoder (the CNN), a run-time setting of a loaded model.

``map_encoder_precision``: ``float32`` (the reference), ``bfloat16`` (convolutions in bfloat16,
see ``MapEncoder``), or ``auto`` = bfloat16 where the CPU computes it natively (AMX or
AVX512-BF16), float32 elsewhere.  Training always runs in float32, and so does ``tgn evaluate``
unless asked otherwise; the node and replay default to ``auto``.
"""
from __future__ import annotations

PRECISIONS = ("auto", "float32", "bfloat16")


def native_bf16() -> bool:
    """True when this CPU has bfloat16 instructions (AMX tiles or AVX512-BF16)."""
    import torch  # here, so that PRECISIONS is importable without torch (command-line parsers)

    try:
        return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())
    except AttributeError:  # private helpers of torch.cpu; without them assume none
        return False


def resolve(precision: str) -> str:
    """``auto`` -> ``bfloat16`` / ``float32`` for this CPU; others unchanged (ValueError if unknown)."""
    if precision not in PRECISIONS:
        raise ValueError(f"map encoder precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if precision == "auto":
        return "bfloat16" if native_bf16() else "float32"
    return precision


def set_map_encoder_precision(module, precision: str) -> str:
    """Set the precision of ``module.encoder.map`` (eager or TorchScript TrafficGraphNet / RasterNet
    / SpAGNN); returns the precision in effect: ``float32`` for models without a map encoder and
    for TorchScript files exported before this setting existed."""
    want = resolve(precision)
    enc = getattr(getattr(module, "encoder", None), "map", None)
    if enc is None or not hasattr(enc, "bf16"):
        return "float32"
    enc.bf16 = want == "bfloat16"
    return "bfloat16" if bool(enc.bf16) else "float32"
