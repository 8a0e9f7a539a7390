"""tgn_ros: TrafficGraphNet (Kumar et al., CoRL 2020) as a ROS 2 Jazzy prediction node.

The core (this package minus ``tgn_ros.ros``) imports no ROS module; ``msg_adapters`` holds every
ROS message conversion and the package ``tgn_ros.ros`` (the node, its simulated-time harness and
the latency probe) is the only part that imports rclpy.
"""
__version__ = "0.1.0"
