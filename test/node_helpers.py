"""Shared helpers of the node tests (test_node*.py, test_replay.py): real model and map files,
a scene on the built-in map, and an in-process harness around ``TgnNode``.

The model is a randomly initialised TrafficGraphNet exported by the real export code
(``tgn export --random-init``) with a coarse 1 m/px raster (7x40x40) for speed; the map is
``builtin_scene.builtin_map()`` saved with ``map_format.save_map``.
"""
from __future__ import annotations

import contextlib
import functools
import math
import os
import signal
import subprocess
import time
from typing import Dict, List, Optional

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def domain_for_test(offset: int = 0) -> int:
    """A ROS domain in 100..199 for this test process (parallel test processes do not cross-talk)."""
    return 100 + (os.getpid() * 7 + offset) % 100


@contextlib.contextmanager
def ros_domain(offset: int = 0):
    """Set ``ROS_DOMAIN_ID`` to ``domain_for_test(offset)`` for the block, then restore it."""
    old = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = str(domain_for_test(offset))
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = old


@contextlib.contextmanager
def rclpy_context(offset: int):
    """A private rclpy context in ``domain_for_test(offset)`` (no signal handlers) for the block."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    c = Context()
    rclpy.init(context=c, domain_id=domain_for_test(offset), signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield c
    finally:
        rclpy.shutdown(context=c)


def make_model(directory: str, resolution: float = 1.0, seed: int = 0) -> str:
    """Random-init scripted model via ``tgn export --random-init`` (the real export code)."""
    from tgn_ros.jobs.export import main as export_main

    path = os.path.join(str(directory), f"model_r{resolution:g}_s{seed}.pt")
    if not os.path.exists(path):
        rc = export_main(["--random-init", "--out", path, "--resolution", str(resolution), "--seed", str(seed)])
        assert rc == 0, "tgn export --random-init failed"
    return path


def make_map(directory: str) -> str:
    from tgn_ros.scene.builtin_scene import builtin_map
    from tgn_ros.scene.map_format import save_map

    path = os.path.join(str(directory), "builtin_map.json.gz")
    if not os.path.exists(path):
        save_map(builtin_map(), path)
    return path


# ------------------------------------------------------------------------------ scene
# (track id, lane id, metres before the lane end at t = T0, speed m/s); lanes of builtin_map():
# r2_0 eastbound towards J0, r0_1 westbound towards J0, r5_0 northbound, r4_1 southbound
SCENE = ((1, "builtin_r2_0", 30.0, 8.0), (2, "builtin_r0_1", 35.0, 10.0),
         (3, "builtin_r5_0", 3.0, 0.0), (4, "builtin_r4_1", 25.0, 6.0))
T0 = 100.0
# lights published in the input (light 4, controlling southbound traffic, is never published)
INPUT_LIGHTS = {1: "GREEN", 2: "RED", 3: "GREEN"}
HIDDEN_LIGHT = 4


def _along(poly: np.ndarray, s: float):
    seg = np.diff(poly, axis=0)
    ln = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(ln)])
    i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1))
    tan = seg[i] / max(ln[i], 1e-12)
    return poly[i] + tan * (s - cum[i]), math.atan2(tan[1], tan[0]), float(cum[-1])


@functools.lru_cache(maxsize=1)
def _builtin_lanes():
    from tgn_ros.scene.builtin_scene import builtin_map

    return {l.id: l for l in builtin_map().lanes}


def scene_observations(t: float, scene=SCENE, frame_id: str = "map"):
    """ObjectObservations of ``scene`` at time ``t`` (constant speed along lane centrelines)."""
    from tgn_ros.types import ObjectObservation

    lanes = _builtin_lanes()
    out = []
    for tid, lane_id, before_end, speed in scene:
        poly = lanes[lane_id].centerline
        total = _along(poly, 0.0)[2]
        (x, y), yaw, _ = _along(poly, total - before_end + speed * (t - T0))
        out.append(ObjectObservation(str(tid), "car", t, float(x), float(y), yaw, 4.5, 1.8, frame_id=frame_id))
    return out


def objects_msg(t: float, scene=SCENE, frame_id: str = "map", stamp: Optional[float] = None):
    """MarkerArray of ``scene`` at scene time ``t``, stamped ``stamp`` (default ``t``)."""
    from msg_adapters.objects import encode_marker_objects

    return encode_marker_objects(scene_observations(t, scene), t if stamp is None else stamp, frame_id)


def lights_msg(t: float, states: Optional[Dict[int, str]] = None):
    from msg_adapters.lights import encode_marker_lights
    from tgn_ros.types import LightState

    states = INPUT_LIGHTS if states is None else states
    return encode_marker_lights({k: LightState.parse(v) for k, v in states.items()}, t, "map")


def diag_values(msg) -> Dict[str, str]:
    """key -> value of the first status of a /diagnostics DiagnosticArray."""
    return {kv.key: kv.value for kv in msg.status[0].values}


def header_of(msg):
    """The header of a message; a MarkerArray's is its first marker's (-1 ns stamp when empty)."""
    if hasattr(msg, "header"):
        return msg.header
    return msg.markers[0].header if msg.markers else None


def stamp_ns(msg) -> int:
    h = header_of(msg)
    return -1 if h is None else int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)


# ------------------------------------------------------------------------------ harness
OUTPUTS = ("trajectories", "interactions", "traffic_lights", "markers", "objects")


class Harness:
    """A ``TgnNode`` on sim time and a driver node in one private rclpy context.

    The driver publishes ``/clock`` and the inputs over DDS and records every output topic and
    ``/diagnostics``.  ``advance(t)`` publishes the clock and spins until the node clock reads t;
    cycles come from the node's own timer on the sim clock (``wait_cycle``).
    """

    def __init__(self, params: Dict[str, object], domain_id: int, node_name: str = "tgn_node"):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        from msg_adapters.node_types import (Clock, DiagnosticArray, MarkerArray, MultiDOFJointTrajectory,
                                             PredictedObjects)
        from tgn_ros.ros import TgnNode

        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        params = dict(params)
        params.setdefault("use_sim_time", True)
        self.node = TgnNode(node_name, context=self.context,
                            parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        self.driver = Node("test_driver", context=self.context)
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.clock_pub = self.driver.create_publisher(Clock, "/clock", 10)
        self.objects_pub = self.driver.create_publisher(
            self.node.objects_sub.msg_type, f"/{node_name}/input/objects", qos)
        self.lights_pub = self.driver.create_publisher(
            self.node.lights_sub.msg_type, f"/{node_name}/input/traffic_lights", qos)
        self.received: Dict[str, List] = {k: [] for k in OUTPUTS + ("diagnostics",)}
        types = {"trajectories": MultiDOFJointTrajectory, "interactions": DiagnosticArray,
                 "traffic_lights": DiagnosticArray, "markers": MarkerArray, "objects": PredictedObjects}
        for key, cls in types.items():
            self.driver.create_subscription(cls, f"/{node_name}/output/{key}",
                                            lambda m, k=key: self.received[k].append(m), qos)
        self.driver.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, qos)
        self._Clock = Clock
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.driver)
        self._wait_for_match()

    def _on_diag(self, msg) -> None:
        if msg.status and msg.status[0].name.startswith(self.node.get_name()):
            self.received["diagnostics"].append(msg)

    def _wait_for_match(self, timeout: float = 5.0) -> None:
        """Until the driver's publishers and the node's publishers are matched (DDS discovery)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if (self.objects_pub.get_subscription_count() and self.lights_pub.get_subscription_count()
                    and self.node.pub_diagnostics.get_subscription_count()
                    and self.node.pub_trajectories.get_subscription_count()):
                return
            self.executor.spin_once(timeout_sec=0.02)
        raise AssertionError("DDS discovery between the test driver and the node timed out")

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, predicate, timeout: float = 5.0, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out waiting for {what}")
            self.executor.spin_once(timeout_sec=0.01)

    def advance(self, t: float) -> None:
        """Sim clock to ``t`` s (spins until the node clock reads it)."""
        from msg_adapters.stamps import seconds_to_ns, to_time

        want = seconds_to_ns(t)
        msg = self._Clock(clock=to_time(t))
        deadline = time.monotonic() + 5.0
        while self.node.get_clock().now().nanoseconds != want:
            if time.monotonic() > deadline:
                raise AssertionError(f"node clock did not reach {t}")
            self.clock_pub.publish(msg)
            self.executor.spin_once(timeout_sec=0.01)

    def publish(self, objects=None, lights=None) -> None:
        """Publish inputs and spin until the node has taken them (its message counters)."""
        c0 = self.node.counters()
        if objects is not None:
            self.objects_pub.publish(objects)
        if lights is not None:
            self.lights_pub.publish(lights)

        def taken():
            c = self.node.counters()
            ok = objects is None or c.get("objects.messages", 0) > c0.get("objects.messages", 0)
            return ok and (lights is None or c.get("lights.messages", 0) > c0.get("lights.messages", 0))

        self.spin_until(taken, what="the node to receive the inputs")

    def wait_cycle(self, t: float, timeout: float = 10.0):
        """Spin until every output of the cycle stamped ``t`` arrived; returns {key: msg}."""
        from msg_adapters.stamps import seconds_to_ns

        want = seconds_to_ns(t)

        def found():
            return all(any(stamp_ns(m) == want for m in self.received[k]) for k in OUTPUTS + ("diagnostics",))

        self.spin_until(found, timeout, what=f"the outputs of the cycle at {t}")
        return {k: next(m for m in self.received[k] if stamp_ns(m) == want) for k in OUTPUTS + ("diagnostics",)}

    def drive(self, t_start: float, t_end: float, step: float = 0.1, objects_fn=None, lights_fn=None,
              period: float = 0.5) -> Dict[float, Dict[str, object]]:
        """Advance the clock from ``t_start`` to ``t_end`` in ``step``s, publishing inputs at each
        step; at each multiple of ``period`` wait for that cycle's outputs (the timer fires when
        the clock reaches the boundary, before the clock moves on).  Returns {stamp: outputs}."""
        cycles = {}
        n = int(round((t_end - t_start) / step))
        for k in range(n + 1):
            t = round(t_start + k * step, 9)
            self.advance(t)
            self.publish(objects_fn(t) if objects_fn else None, lights_fn(t) if lights_fn else None)
            if abs(t / period - round(t / period)) < 1e-9:
                cycles[t] = self.wait_cycle(t)
        return cycles

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=2.0)
            self.node.destroy_node()
            self.driver.destroy_node()
        finally:
            if self.context.ok():
                self.rclpy.shutdown(context=self.context)


# ------------------------------------------------------------------------------ predictions
def small_predictions():
    """Two actors ("a" along +x at 2 m/s; "b" standing, then moving +y), three edges (GOING,
    YIELDING, IGNORING incl. an element edge), two lights (7 hidden in the input, 8 GREEN); T = 4."""
    import numpy as np

    from tgn_ros.predictions import Predictions
    from tgn_ros.types import LightState

    T = 4
    pos = np.zeros((2, T, 2))
    vel = np.zeros((2, T, 2))
    pos[0, :, 0] = np.arange(1, T + 1)
    vel[0, :, 0] = 2.0
    pos[1] = [[5.0, 0.0], [5.0, 0.0], [5.0, 1.0], [5.0, 2.0]]
    vel[1] = [[0.0, 0.0], [0.0, 0.0], [0.0, 2.0], [0.0, 2.0]]
    return Predictions(
        stamp=100.25, frame_id="map", dt=0.5, actor_ids=["a", "b"], positions=pos, velocities=vel,
        edge_src=["a", "b", "element:7"], edge_dst=["b", "a", "a"],
        edge_probs=np.array([[0.1, 0.7, 0.2], [0.2, 0.1, 0.7], [0.9, 0.05, 0.05]]),
        light_ids=[7, 8], light_probs=np.array([[0.1, 0.2, 0.7], [0.6, 0.3, 0.1]]),
        light_input=[LightState.UNKNOWN, LightState.GREEN])


class Feed:
    """Sim time of a ``Harness`` moving forward in 0.1 s steps; ``cycle()`` runs to the next
    ``period`` boundary and returns that cycle's outputs and ``/diagnostics`` values."""

    def __init__(self, h: "Harness", t: float, period: float = 0.5):
        self.h, self.t, self.period = h, t, period

    def step(self, objects=None, lights=None):
        self.t = round(self.t + 0.1, 6)
        self.h.advance(self.t)
        self.h.publish(objects(self.t) if callable(objects) else objects,
                       lights(self.t) if callable(lights) else lights)

    def scene(self, steps: int = 3):
        for _ in range(steps):
            self.step(objects_msg, lights_msg)

    def cycle(self):
        nxt = round((math.floor(self.t / self.period + 1e-9) + 1) * self.period, 6)
        self.t = nxt
        self.h.advance(nxt)
        out = self.h.wait_cycle(nxt)
        return out, diag_values(out["diagnostics"])


def started_feed(h: "Harness", steps: int = 5) -> Feed:
    """A ``Feed`` at ``T0`` after the first cycle and ``steps`` steps of the scene."""
    f = Feed(h, T0)
    h.advance(T0)
    h.wait_cycle(T0)
    f.scene(steps)
    return f


def stop_node_process(proc, timeout: float = 20.0) -> str:
    """SIGINT a ``tgn_node`` subprocess and return its stderr; fails the test when it does not
    exit within ``timeout`` s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"tgn_node did not exit within {timeout:g} s of SIGINT")
    return err
