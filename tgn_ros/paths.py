"""Where the shipped package data lives (ROS-free, so offline tools need no rclpy)."""
from __future__ import annotations

import importlib.resources

DEFAULT_MODEL = "model.pt"
DEFAULT_MAP = "demo_map.json.gz"
DEFAULT_DEMO_BAG = "demo.mcap"


def package_data_path(name: str) -> str:
    """Path of a file shipped in ``tgn_ros/data`` (installed package data)."""
    return str(importlib.resources.files("tgn_ros").joinpath("data", name))
