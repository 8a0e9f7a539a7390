"""What a bag replay needs around the node (offline): the bag's side map and scenario info and the
check of its input topics (``inputs``), and the Foxglove scene file written beside the output bag
(``foxglove_scene``).

May import ``msg_adapters`` and the base modules; never rclpy (``tgn replay`` runs the node through
``tgn_ros.ros.SimTimeSession``).
"""
