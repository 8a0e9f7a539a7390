"""The rclpy internals the node uses, each behind one function with a fallback.

rclpy has no public API for three things the node needs; these functions use the internal that
rclpy 7.x (Jazzy) has and fall back to a slower or less informative public path when it is
missing, so a newer rclpy changes performance or a log line, never correctness:

* ``handler_queued(entity)``: whether the executor has queued the entity's callback for a pool
  thread (``Executor`` sets ``entity._executor_event``). ``GatedEventsExecutor`` gates the
  subscription's QoS events on it; fallback False: the events are not gated (rclpy's own
  ``MultiThreadedExecutor`` behaviour).
* ``take_serialized(subscription)``: the next message waiting in a raw subscription's queue as
  CDR bytes, or None (``subscription.handle.take_message``, what the executor itself calls).
  Fallback None: nothing is taken out of turn, every message reaches its callback.
* ``parameter_overrides(node)``: the ``--params-file`` / ``-p`` / ``parameter_overrides`` values
  given to the node, by name (``Node._parameter_overrides``). Fallback: ``{}`` (the node cannot
  tell given parameters from defaults, and says so).
* ``join_pool_threads(executor, timeout)``: wait until a ``MultiThreadedExecutor``'s pool threads
  have finished their callbacks (its ``concurrent.futures`` pool, ``executor._executor``; rclpy
  7's ``shutdown`` does not wait for them). Fallback: True at once (nothing known to wait for).

``TESTED_MAJOR`` is the rclpy major version these internals were checked on; ``version_note()``
is the start-up line the node logs when the installed rclpy is another one.
"""
from __future__ import annotations

import importlib.metadata
import time
from typing import Dict, Optional

TESTED_MAJOR = 7
# distribution names of rclpy: the PyPI wheels and a colcon / apt install
_DISTRIBUTIONS = ("ros-jazzy-rclpy", "rclpy")


def rclpy_version() -> Optional[str]:
    """The installed rclpy's version string, or None when no distribution metadata names it."""
    for name in _DISTRIBUTIONS:
        try:
            return importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return None


def version_note() -> Optional[str]:
    """A warning line when the installed rclpy is not the major version the internals were
    checked on (None when it is, or when its version is unknown)."""
    version = rclpy_version()
    if version is None or version.split(".")[0] == str(TESTED_MAJOR):
        return None
    return (f"rclpy {version} is not rclpy {TESTED_MAJOR}.x, on which the node's use of rclpy internals was "
            f"checked (tgn_ros.ros.rclpy_compat); fallbacks apply where they are missing")


def handler_queued(entity) -> bool:
    """True while the executor has queued ``entity``'s callback and no pool thread has started it."""
    return bool(getattr(entity, "_executor_event", False))


def take_serialized(subscription) -> Optional[bytes]:
    """The next message in a raw subscription's queue as CDR bytes (None: the queue is empty, or
    this rclpy has no way to take it out of turn)."""
    handle = getattr(subscription, "handle", None)
    if handle is None or not hasattr(handle, "take_message"):
        return None
    with handle:
        got = handle.take_message(subscription.msg_type, True)
    return None if got is None else got[0]


def parameter_overrides(node) -> Dict[str, object]:
    """The parameter values given to ``node`` at start-up (``rclpy.parameter.Parameter`` by name;
    ``{}`` when this rclpy does not keep them where the node can read them)."""
    overrides = getattr(node, "_parameter_overrides", None)
    return overrides if isinstance(overrides, dict) else {}


def join_pool_threads(executor, timeout: float) -> bool:
    """Stop ``executor``'s thread pool taking work (queued callbacks are dropped) and wait up to
    ``timeout`` s for the running callbacks to end; True when no pool thread is left running."""
    pool = getattr(executor, "_executor", None)
    if pool is None or not hasattr(pool, "shutdown"):
        return True
    pool.shutdown(wait=False, cancel_futures=True)
    threads = list(getattr(pool, "_threads", ()))
    deadline = time.monotonic() + timeout
    for thread in threads:
        thread.join(max(0.0, deadline - time.monotonic()))
    return not any(thread.is_alive() for thread in threads)
