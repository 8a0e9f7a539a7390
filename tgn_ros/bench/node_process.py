"""The prediction node and its probe as child processes, for the benchmarks over DDS
(``tgn bench-latency``, ``tgn bench-input-limit``).

* ``node_command(params)``: ``python -m tgn_ros.ros --ros-args -p NAME:=VALUE ...`` (the
  ``tgn_node`` entry point);
* ``ros_env(domain)``: the environment of a child: its own ``ROS_DOMAIN_ID``,
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (parallel runs and other ROS graphs do not mix),
  unbuffered output, and this checkout of ``tgn_ros`` first on ``PYTHONPATH``;
* ``run_domain(base, index)``: the ROS domain of run ``index`` (in 1..99);
* ``stop_process(proc, sig, timeout)``: signal a child and wait for it (killed after ``timeout``);
* ``log_tail(path)``: the end of a child's log on one line, for error messages;
* ``run_node_and_probe(...)``: the node and a probe side by side until the probe ends, then the
  probe's JSON result.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from typing import Callable, List, Optional, Sequence, Tuple

NODE_STOP_S = 20.0
TICK_S = 0.25  # between the calls of run_node_and_probe's ``tick``
PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def node_command(params: Sequence[str]) -> List[str]:
    """The node's command line with the ``NAME:=VALUE`` parameters ``params``."""
    cmd = [sys.executable, "-m", "tgn_ros.ros", "--ros-args"]
    for p in params:
        cmd += ["-p", p]
    return cmd


def run_domain(base: int, index: int) -> int:
    """ROS domain of run ``index``: ``base`` + index, wrapped into 1..99."""
    return 1 + (base - 1 + index) % 99


def ros_env(domain: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    # the child processes import this same checkout of tgn_ros
    env["PYTHONPATH"] = PACKAGE_ROOT + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def stop_process(proc: Optional[subprocess.Popen], sig: int = signal.SIGINT,
                 timeout: float = NODE_STOP_S) -> Optional[int]:
    """Signal one child process and wait for it (killed when it does not exit within ``timeout``)."""
    if proc is None:
        return None
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def log_tail(path: str, n: int = 1500) -> str:
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.read()[-n:].strip().replace("\n", " / ")
    except OSError:
        return ""


def run_node_and_probe(node_cmd: Sequence[str], probe_cmd: Sequence[str], env: dict, node_log: str, probe_log: str,
                       result: str, timeout: float,
                       tick: Optional[Callable[[int, int], None]] = None) -> Tuple[Optional[dict], str]:
    """Start the node and the probe (their output into ``node_log`` / ``probe_log``), wait until
    the probe ends (at most ``timeout`` s; ``tick(node pid, probe pid)`` every ``TICK_S`` s
    meanwhile), stop the probe (SIGTERM) and the node (SIGINT) -> (the probe's JSON ``result``
    or None, error text: "" when both ran and ended cleanly)."""
    node = probe = None
    error = ""
    try:
        with open(node_log, "w", encoding="utf-8") as nl, open(probe_log, "w", encoding="utf-8") as pl:
            node = subprocess.Popen(list(node_cmd), env=env, stdout=nl, stderr=subprocess.STDOUT)
            probe = subprocess.Popen(list(probe_cmd), env=env, stdout=pl, stderr=subprocess.STDOUT)
            deadline = time.monotonic() + timeout
            while probe.poll() is None:
                if node.poll() is not None:
                    error = f"node exited with {node.returncode}: {log_tail(node_log)}"
                    break
                if time.monotonic() > deadline:
                    error = "probe did not finish in time"
                    break
                if tick is not None:
                    tick(node.pid, probe.pid)
                time.sleep(TICK_S)
    finally:
        stop_process(probe, signal.SIGTERM, 5.0)
        rc_node = stop_process(node)
    if not error and probe.returncode != 0:
        error = f"probe exited with {probe.returncode}: {log_tail(probe_log)}"
    data = None
    if not error:
        with open(result, encoding="utf-8") as f:
            data = json.load(f)
        if rc_node not in (0, None):
            error = f"node exited with {rc_node} on SIGINT: {log_tail(node_log)}"
    return data, error
