"""TrafficGraphNet model, baselines, losses and export (torch; no ROS)."""
