"""``tgn_node`` / ``python -m tgn_ros.ros``: the prediction node as a process.

``main`` raises glibc's malloc thresholds (``tgn_ros.ros.allocator``), starts rclpy with the
command line's ``--ros-args``, creates a ``TgnNode``, freezes the start-up objects for the
garbage collector and spins a two-thread ``GatedEventsExecutor`` (rclpy's ``MultiThreadedExecutor``
without its busy wait under Fast DDS, ``tgn_ros.ros.executor``; the inputs and the cycle run in
their own callback groups) until SIGINT.
"""
from __future__ import annotations

import re

import rclpy
from rclpy.executors import ExternalShutdownException

from .allocator import freeze_startup_objects, keep_freed_memory
from .executor import GatedEventsExecutor
from .prediction_node import NODE_NAME, TgnNode
from .rclpy_compat import version_note
from .startup import StartupError


def main(args=None) -> int:
    """Entry point of ``tgn_node`` / ``python -m tgn_ros.ros``: exit 0 on SIGINT, 1 on start-up errors."""
    keep_freed_memory()  # before the first tensors: no page faults on each cycle's buffers
    try:
        rclpy.init(args=args)
    except Exception as exc:  # bad --ros-args (e.g. a --params-file that is missing or not YAML)
        reason = re.sub(r", at \S+:\d+", "", str(exc))  # rcl appends C source locations
        rclpy.logging.get_logger(NODE_NAME).fatal(f"cannot start: {reason}")
        return 1
    node = None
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
    finally:
        if node is not None:
            node.stop()
            node.destroy_node()
        rclpy.try_shutdown()
    return rc
