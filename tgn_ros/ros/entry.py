"""``tgn_node`` / ``python -m tgn_ros.ros``: the prediction node as a process.

``main`` raises glibc's malloc thresholds (``tgn_ros.ros.allocator``), starts rclpy with the
command line's ``--ros-args``, creates a ``TgnNode``, freezes the start-up objects for the
garbage collector and spins a two-thread ``GatedEventsExecutor`` (rclpy's ``MultiThreadedExecutor``
without its busy wait under Fast DDS, ``tgn_ros.ros.executor``; the inputs and the cycle run in
their own callback groups) until SIGINT. A SIGINT that arrives while the node still starts exits
the same way (exit code 0).

Shutdown is bounded: the running cycle gets ``CYCLE_WAIT_S`` to finish and the executor's other
callbacks ``THREAD_WAIT_S`` (queued ones are dropped), then the node and the context are destroyed
(not while a callback still runs: it could touch them) and the process ends with ``os._exit``
after flushing the standard streams (rcl's log files are flushed by the context's shutdown). The
interpreter's own teardown is skipped: it takes about half a second with torch and ONNX Runtime
loaded, and it joins the executor's pool threads without a time limit (rclpy 7's
``MultiThreadedExecutor.shutdown`` does not wait for them, so a callback still running at exit
would hold the process). Should a step still hang, ``faulthandler`` writes every thread's stack
to stderr and ends the process ``EXIT_DEADLINE_S`` after the shutdown began (exit code 1).
"""
from __future__ import annotations

import faulthandler
import os
import re
import sys

import rclpy
import rclpy.utilities
from rclpy.executors import ExternalShutdownException

from .allocator import freeze_startup_objects, keep_freed_memory
from .executor import GatedEventsExecutor
from .prediction_node import NODE_NAME, TgnNode
from .rclpy_compat import join_pool_threads, version_note
from .startup import StartupError

CYCLE_WAIT_S = 1.0
THREAD_WAIT_S = 0.5
EXIT_DEADLINE_S = 1.8


def main(args=None) -> int:
    """Entry point of ``tgn_node`` / ``python -m tgn_ros.ros``: ends the process with exit code 0
    on SIGINT, 1 on start-up errors (module docstring: the bounded shutdown)."""
    keep_freed_memory()  # before the first tensors: no page faults on each cycle's buffers
    try:
        rclpy.init(args=args)
    except Exception as exc:  # bad --ros-args (e.g. a --params-file that is missing or not YAML)
        reason = re.sub(r", at \S+:\d+", "", str(exc))  # rcl appends C source locations
        rclpy.logging.get_logger(NODE_NAME).fatal(f"cannot start: {reason}")
        return 1
    node = None
    executor = None
    rc = 0
    note = version_note()
    if note:
        rclpy.logging.get_logger(NODE_NAME).warning(note)
    try:
        node = TgnNode()
        freeze_startup_objects()
        executor = GatedEventsExecutor(num_threads=2)
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(str(exc))
        rc = 1
    except Exception:
        if rclpy.ok():
            raise
        # SIGINT during start-up: rclpy's handler shut the context down, so creating the executor
        # (or a subscription) failed on it; that is a requested exit, not an error
    finally:
        faulthandler.dump_traceback_later(EXIT_DEADLINE_S, exit=True)
        if node is not None:
            node.stop(timeout=CYCLE_WAIT_S)
        idle = True
        if executor is not None:
            executor.shutdown(timeout_sec=0)
            idle = join_pool_threads(executor, THREAD_WAIT_S)
        if idle:  # no callback left that could touch what is destroyed now
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()  # also flushes and closes rcl's log files
            rclpy.utilities.get_default_context().destroy()
        else:
            rclpy.logging.get_logger(NODE_NAME).warning(
                f"a callback still ran {THREAD_WAIT_S:g} s after shutdown: exiting without destroying the node")
    _end_process(rc)


def _end_process(rc: int) -> None:
    """Flush the standard streams and end the process now (module docstring)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken pipe: nothing left to flush
            pass
    os._exit(rc)
