"""The node module: the only part of ``tgn_ros`` that imports rclpy.

* ``prediction_node``: ``TgnNode``, the prediction node (topics, QoS, cycle, ``/diagnostics``);
  ``input_callbacks``: its subscriptions and their callbacks (load shedding);
  ``triggered_cycles``: the cycles of ``cycle_trigger: objects``; ``startup``: the model and map
  it loads, ``StartupError``.
* ``entry``: ``main``, the ``tgn_node`` console script and ``python -m tgn_ros.ros``.
* ``executor``: ``GatedEventsExecutor``, the multi-threaded executor ``tgn_node`` and
  ``SimTimeSession`` spin (and the one to add ``TgnNode`` to in your own process).
* ``sim_time``: ``SimTimeSession``, the node on simulated time in a private rclpy context
  (``tgn replay``, the benchmarks, tests).
* ``latency_probe``: a process that feeds the node over DDS and times its outputs
  (``tgn bench-latency``).

The names below are re-exported so ``from tgn_ros.ros import TgnNode`` (and the others) works.
"""
from ..allocator import freeze_startup_objects
from ..node_params import PARAMS
from ..paths import DEFAULT_MAP, DEFAULT_MODEL, package_data_path
from ..predictions import drop_non_finite
from .entry import main
from .executor import GatedEventsExecutor
from .prediction_node import NODE_NAME, TgnNode
from .sim_time import SimTimeSession
from .startup import StartupError

__all__ = ["DEFAULT_MAP", "DEFAULT_MODEL", "GatedEventsExecutor", "NODE_NAME", "PARAMS", "SimTimeSession",
           "StartupError", "TgnNode", "drop_non_finite", "freeze_startup_objects", "main", "package_data_path"]
