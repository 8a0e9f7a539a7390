"""What a bag replay needs around the node (offline): the bag's side map and scenario info and the
check of its input topics (``inputs``), the ROS 2 ``--params-file`` and ``--remap`` conventions
(``ros_args``), and the Foxglove scene file written beside the output bag (``foxglove_scene``).

May import ``msg_adapters`` and the base modules; never rclpy (``tgn replay`` runs the node through
``tgn_ros.ros.SimTimeSession``).
"""
