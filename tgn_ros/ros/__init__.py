"""The node: the ROS wiring of the prediction cycle (with ``tgn_ros.bench.ros``, the only part of
``tgn_ros`` that imports rclpy; message classes stay in ``msg_adapters``).

* ``prediction_node``: ``TgnNode``, the prediction node (topics, QoS, cycle, ``/diagnostics``);
  ``input_callbacks``: its subscriptions and their callbacks (load shedding);
  ``triggered_cycles``: the cycles of ``cycle_trigger: objects``; ``startup``: the model and map
  it loads, ``StartupError``.
* ``entry``: ``main``, the ``tgn_node`` console script and ``python -m tgn_ros.ros``.
* ``executor``: ``GatedEventsExecutor``, the multi-threaded executor ``tgn_node`` and
  ``SimTimeSession`` spin (and the one to add ``TgnNode`` to in your own process).
* ``sim_time``: ``SimTimeSession``, the node on simulated time in a private rclpy context
  (``tgn replay``, the benchmarks, tests).
* ROS-free node helpers: ``node_params`` (the parameters), ``node_io`` (which decoder an input
  takes, the five outputs of a cycle), ``cycle_report`` (``/diagnostics`` and the cycle budget),
  ``cycle_trigger`` (when cycles start), ``allocator`` (malloc and GC tuning, RSS).

The names below are re-exported so ``from tgn_ros.ros import TgnNode`` (and the others) works.
"""
from msg_adapters.ros_libraries import ensure_library_path

ensure_library_path()  # first, before rclpy: this environment's ROS libraries whatever the parent's

from ..paths import DEFAULT_MAP, DEFAULT_MODEL, package_data_path  # noqa: E402
from ..predictions import drop_non_finite
from .allocator import freeze_startup_objects
from .entry import main
from .executor import GatedEventsExecutor
from .node_params import PARAMS
from .prediction_node import NODE_NAME, TgnNode
from .sim_time import SimTimeSession
from .startup import StartupError

__all__ = ["DEFAULT_MAP", "DEFAULT_MODEL", "GatedEventsExecutor", "NODE_NAME", "PARAMS", "SimTimeSession",
           "StartupError", "TgnNode", "drop_non_finite", "freeze_startup_objects", "main", "package_data_path"]
