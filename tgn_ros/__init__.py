"""tgn_ros: TrafficGraphNet (Kumar et al., CoRL 2020) as a ROS 2 Jazzy prediction node.

One folder per stage (``docs/architecture.md`` draws the data path of a cycle through them):
``tracking`` -> ``scene`` -> ``model`` -> ``predictions`` run in the node, wired by ``ros``;
``interactions`` labels edges; ``training``, ``evaluation``, ``importers``, ``sumo``, ``render``,
``whatif`` and ``replay`` are the offline stages, ``jobs`` the ``tgn`` commands and ``bench`` the
benchmarks. The core imports no ROS module; ``msg_adapters`` holds every ROS message conversion,
and only ``tgn_ros.ros`` (the node) and ``tgn_ros.bench.ros`` (its probes) import rclpy.
"""
__version__ = "0.1.0"
