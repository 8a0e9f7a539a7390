"""Where the shipped package data lives (ROS-free, so offline tools need no rclpy), and how
reports name files."""
from __future__ import annotations

import importlib.resources
import os

DEFAULT_MODEL = "model.pt"
DEFAULT_MAP = "demo_map.json.gz"
DEFAULT_DEMO_BAG = "demo.mcap"


def package_data_path(name: str) -> str:
    """Path of a file shipped in ``tgn_ros/data`` (installed package data)."""
    return str(importlib.resources.files("tgn_ros").joinpath("data", name))


def display_path(path: str) -> str:
    """``path`` relative to the working directory when it is absolute and lies below it (reports
    that name no machine's folders), else as given."""
    if not path or not os.path.isabs(path):
        return path
    rel = os.path.relpath(path)
    return rel if not rel.startswith("..") else path
