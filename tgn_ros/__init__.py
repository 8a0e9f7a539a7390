"""tgn_ros: TrafficGraphNet (Kumar et al., CoRL 2020) as a ROS 2 Jazzy prediction node.

The core (this package minus ``node.py`` and ``sim_session.py``) imports no ROS module;
``msg_adapters`` holds every ROS message conversion and ``tgn_ros.node`` (the node) and
``tgn_ros.sim_session`` (the node on simulated time) are the only modules that import rclpy.
"""
__version__ = "0.1.0"
