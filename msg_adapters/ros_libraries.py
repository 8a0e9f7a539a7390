"""This environment's ROS 2 libraries on the dynamic loader's path, whatever the parent process set.

In a virtual environment with the ROS 2 wheels, the ``ros-wheels-bootstrapper`` wheel (a ``.pth``
file run at interpreter start) puts ``<sys.prefix>/lib`` (the wheels' libraries and the interface
packages that ``interfaces/build.py`` builds there, such as ``autoware_perception_msgs``) and
``site-packages/ros_*.libs`` on ``LD_LIBRARY_PATH`` and re-executes the interpreter once, marking
the environment with ``_ROS_WHEELS_BOOTSTRAP_COMPLETE``.  A process started from another Python
environment that has the ROS wheels (a test harness in its own venv) inherits that mark and that
environment's ``LD_LIBRARY_PATH``: the bootstrap is skipped, and the libraries of this environment
are not found (``UnsupportedTypeSupport: Could not import 'rosidl_typesupport_c' for package
'autoware_perception_msgs'``, or rclpy's own extension failing to load).

``ensure_library_path()`` re-runs the bootstrap in that case: when one of this environment's
library folders (``library_folders``) is missing from ``LD_LIBRARY_PATH``, the interpreter is
re-executed (``os.execve``: the same process id, interpreter and arguments) with them in front of
the inherited entries.  The loader reads ``LD_LIBRARY_PATH`` only when a process starts, hence the
re-execution; it happens before the first ROS import (``msg_adapters`` and ``tgn_ros.ros`` call it
first).  Nothing happens outside a ROS-wheels environment (a sourced ROS install, a colcon
workspace), before the wheels' own bootstrap ran, or when the folders are on the path.
"""
from __future__ import annotations

import importlib.util
import os
import sys
from typing import List, Optional

BOOTSTRAP_MARK = "_ROS_WHEELS_BOOTSTRAP_COMPLETE"  # set by ros-wheels-bootstrapper once it re-executed
# the LD_LIBRARY_PATH this module re-executed with (no second re-execution with the same one)
REEXEC_MARK = "_TGN_ROS_LIBRARY_PATH"


def library_folders(prefix: Optional[str] = None) -> List[str]:
    """The folders ros-wheels-bootstrapper puts on ``LD_LIBRARY_PATH`` for the environment at
    ``prefix`` (default ``sys.prefix``): ``<prefix>/lib`` and ``site-packages/ros_*.libs``, those
    that exist."""
    prefix = sys.prefix if prefix is None else prefix
    site = os.path.join(prefix, "lib", f"python{sys.version_info.major}.{sys.version_info.minor}", "site-packages")
    try:
        libs = sorted(os.path.join(site, n) for n in os.listdir(site) if n.startswith("ros_") and n.endswith(".libs"))
    except OSError:
        libs = []
    return [d for d in [os.path.join(prefix, "lib")] + libs if os.path.isdir(d)]


def missing_folders(folders: List[str], ld_library_path: str) -> List[str]:
    """The ``folders`` not on ``ld_library_path`` (compared as real paths)."""
    have = {os.path.realpath(p) for p in ld_library_path.split(os.pathsep) if p}
    return [f for f in folders if os.path.realpath(f) not in have]


def _uses_ros_wheels() -> bool:
    """This interpreter's environment has the ROS wheels' bootstrapper."""
    try:
        return importlib.util.find_spec("ros_wheels_bootstrapper") is not None
    except (ImportError, ValueError):
        return False


def ensure_library_path() -> None:
    """Re-execute the interpreter with this environment's library folders in front of
    ``LD_LIBRARY_PATH`` when the wheels' bootstrap is marked done but one of them is missing
    (module docstring); otherwise return at once."""
    if not os.environ.get(BOOTSTRAP_MARK) or not _uses_ros_wheels():
        return
    current = os.environ.get("LD_LIBRARY_PATH", "")
    folders = library_folders()
    if not missing_folders(folders, current) or os.environ.get(REEXEC_MARK) == current:
        return
    ours = {os.path.realpath(f) for f in folders}
    rest = [p for p in current.split(os.pathsep) if p and os.path.realpath(p) not in ours]
    path = os.pathsep.join(folders + rest)
    env = dict(os.environ, LD_LIBRARY_PATH=path, **{REEXEC_MARK: path})
    argv = list(getattr(sys, "orig_argv", None) or [sys.executable] + sys.argv)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):
            pass
    try:
        os.execve(sys.executable, argv, env)
    except OSError as exc:  # go on: the ROS imports report what they cannot load
        sys.stderr.write(f"cannot re-execute {sys.executable} with this environment's ROS libraries: {exc}\n")
