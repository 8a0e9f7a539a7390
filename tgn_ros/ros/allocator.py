"""Process-wide memory tuning for the prediction cycle: glibc's malloc thresholds
(``keep_freed_memory``, glibc only; a no-op elsewhere) and the garbage collector
(``freeze_startup_objects``), and the resident set size of a process (``proc_rss_mib``).

Each inference allocates and frees ~15 MB of tensors (the raster batch as float, the first conv
layer's output, per-step decoder buffers).  With glibc's defaults the freed top of the heap is
handed back to the kernel (``M_TRIM_THRESHOLD``) and large blocks are ``mmap``ed afresh
(``M_MMAP_THRESHOLD``), so every cycle page-faults the same memory in again (thousands of
minor faults per inference of a busy scene).  ``keep_freed_memory`` raises both
thresholds so the heap keeps (and reuses) that memory; peak RSS grows by at most the working set.

A user who sets glibc's own ``MALLOC_MMAP_THRESHOLD_`` / ``MALLOC_TRIM_THRESHOLD_`` environment
variables keeps them: the function then changes nothing.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os

M_TRIM_THRESHOLD = -1  # glibc malloc.h
M_MMAP_THRESHOLD = -3
ENV_VARS = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_")


def keep_freed_memory(mmap_threshold_mb: int = 32, trim_threshold_mb: int = 256) -> bool:
    """Set glibc's mmap / trim thresholds (MiB; 32 is the documented maximum of the mmap threshold
    on 64-bit); True when both were applied, False when not glibc, when the user set the
    environment variables, or when ``mallopt`` refused either."""
    if any(v in os.environ for v in ENV_VARS):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok_mmap = mallopt(M_MMAP_THRESHOLD, int(mmap_threshold_mb) << 20) == 1
    ok_trim = mallopt(M_TRIM_THRESHOLD, int(trim_threshold_mb) << 20) == 1
    return ok_mmap and ok_trim


def freeze_startup_objects() -> None:
    """``gc.freeze()`` after start-up: the model, map and rclpy objects made so far move to the
    permanent generation, so the cyclic collector no longer rescans them in the cycles (each cycle
    allocates thousands of message objects, which triggers collections; ``tgn bench-node
    --no-gc-freeze`` shows what it saves)."""
    gc.collect()
    gc.freeze()


def proc_rss_mib(pid="self") -> float:
    """VmRSS of process ``pid`` ("self" = this process) in MiB, from /proc (NaN once it is gone or
    where /proc is unavailable)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")
