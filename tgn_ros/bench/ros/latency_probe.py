"""``python -m tgn_ros.bench.ros.latency_probe``: feeds a running ``tgn_node`` over DDS and times its
outputs (the probe process of ``tgn bench-latency``).

    python -m tgn_ros.bench.ros.latency_probe --map MAP --vehicles N --seconds S --out RESULT.json
        [--warmup 4] [--input-hz 10] [--seed 0] [--node-name tgn_node] [--node-timeout 120]
        [--plan-cache FRAMES.json]

Its own process and rclpy context, in the ROS domain of the environment (``ROS_DOMAIN_ID``).

Inputs: ``GridTraffic`` (``tgn_ros.scene.grid_traffic``, ``--vehicles`` on the map ``--map``,
``--seed``) as a MarkerArray of the vehicles (DELETE markers for those that left) on
``/<node>/input/objects`` and a MarkerArray of ``GridTraffic.visible_lights`` on
``/<node>/input/traffic_lights``, both RELIABLE, KEEP_LAST 10, at ``--input-hz`` on the system
clock (the clock the node runs on): frame k carries the stamp T0 + k * P in every header (as
the headers hold it: the float seconds on the way round it to within ~0.1 us; ``frames``
records the stamp the headers carry) and is published at that time.  P = (1 + 1 / M) / input_hz, M = the number of measured frames: both the
probe and the node's timer keep exact periods, so at exactly 1 / input_hz the input's phase
against the node's cycles (and with it the age of the newest input at a cycle start) would stay
what it happened to be at the start; detuned by 1 / M it drifts through one whole input period
over the measured frames, so every phase is sampled once.  The traffic is computed before the
node is waited for, and frame k + 1 is serialized (``msg_adapters.input_cdr``: about 2 ms for 512
vehicles) right after frame k is published, so at a stamp only the publish calls run; the time
each publish call started is recorded.

Outputs: ``/<node>/output/trajectories`` and ``/<node>/output/objects`` (CDR bytes, not
deserialized) and ``/diagnostics``, RELIABLE, KEEP_LAST 50, VOLATILE (what the node offers).  Per
message the probe keeps the middleware's reception time (``received_timestamp`` of the rmw
message info: when this process's DDS had the message, before and independent of the probe's
executor) and the writer's ``source_timestamp`` (when the node's DDS writer sent it).

Which input an output used: the node stamps every output of a cycle with the cycle stamp (the
time its resampled states refer to: with ``cycle_trigger: timer`` the node clock when the cycle
started, with ``objects`` the stamp of the objects message that started it).  Independent of
that stamp, ``~/output/objects`` carries, per track, the pose of the newest observation of that
track the node had when the cycle built its graph; the probe looks the (track, x, y) of the first
``OBJECTS_CHECKED`` objects up among the frames it sent and takes the newest frame found (a
vehicle standing still in several frames matches several and is skipped).  That frame's stamp is
the newest input stamp the cycle used.

Run: waits (``--node-timeout`` s) until the node subscribes to both inputs and publishes
trajectories, starts the schedule 0.5 s later, sends ``--warmup`` s of frames (history fill and
the model's first runs), then ``--seconds`` s measured, then waits up to ``TAIL_S`` s for the
outputs of the last cycles.  ``--out`` gets JSON: ``t0_ns``, ``measure_start_ns`` (the first
measured frame's stamp), ``end_ns`` (the last frame's stamp), ``period_ns`` (P), ``frames``
([stamp_ns, publish_ns] per frame), ``outputs`` (per trajectories message: ``stamp_ns``, ``received_ns``,
``source_ns``, ``frame`` = index of the newest input frame it used or null), ``diagnostics`` (per
``/diagnostics`` status of the node: ``stamp_ns``, ``received_ns``, ``level``, ``message``,
``values`` of ``DIAG_KEYS`` and the input counters, ``DIAG_PREFIXES``).  Exit code 0, or 1 when
the node did not appear in time.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time
from typing import Dict, List, Optional, Sequence, Tuple

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from msg_adapters.autoware import track_uuid
from msg_adapters.input_cdr import serialize_marker_objects
from msg_adapters.lights import encode_marker_lights
from msg_adapters.node_types import DiagnosticArray, MarkerArray, MultiDOFJointTrajectory, PredictedObjects
from msg_adapters.cdr_reader import header_stamp_ns
from msg_adapters.output_readers import diagnostic_values, predicted_object_positions
from msg_adapters.outputs import serialize
from msg_adapters.stamps import seconds_to_ns

from ...ros.prediction_node import NODE_NAME
from ...scene.grid_traffic import GridTraffic
from ...scene.map_format import load_map
from ...types import LightState, ObjectObservation

NS = 1_000_000_000
OBJECTS_CHECKED = 8  # objects of ~/output/objects looked up per cycle
TAIL_S = 3.0         # seconds to wait after the last frame for the outputs of the last cycles
START_DELAY_S = 0.5  # from "node found" to the first frame
DIAG_KEYS = ("time.total", "period", "actors", "elements", "edges", "cycles", "cycle_overruns", "cycle_errors",
             "actors_dropped")
DIAG_PREFIXES = ("objects.", "lights.", "graph.", "qos.", "time.")  # input counters, drops by reason, stage times


class TrafficPlan:
    """The frames the probe sends: ``frames[k]`` = (observations, ended track ids, visible lights)
    of ``GridTraffic`` after k steps of ``dt`` s, and ``lookup`` (track UUID hex, x, y)
    -> the one frame index with that pose of that track (-1: in several frames).

    ``cache``: a JSON file of the frames; read when it holds the frames of the same arguments,
    else written after computing them (the runs of ``tgn bench-latency`` with one vehicle count
    send the same traffic: it is computed once).
    """

    def __init__(self, map_path: str, vehicles: int, seed: int, n_frames: int, dt: float, cache: str = ""):
        self.map = load_map(map_path)
        self.positions = {int(e.id): (float(e.position[0]), float(e.position[1])) for e in self.map.elements}
        args = {"map": os.path.abspath(map_path), "vehicles": vehicles, "seed": seed, "n_frames": n_frames, "dt": dt}
        frames = _read_frames(cache, args) if cache else None
        if frames is None:
            frames = []
            traffic = GridTraffic(self.map, vehicles, seed=seed)
            for _ in range(n_frames):
                frames.append((traffic.observations(), list(traffic.ended), traffic.visible_lights(traffic.t)))
                traffic.step(dt)
            if cache:
                _write_frames(cache, args, frames)
        self.frames: List[Tuple[list, List[str], dict]] = frames
        self.lookup: Dict[Tuple[str, float, float], int] = {}
        uuids: Dict[str, str] = {}
        for k, (obs, _, _) in enumerate(frames):
            for o in obs:
                u = uuids.get(o.track_id)
                if u is None:
                    u = uuids[o.track_id] = track_uuid(o.track_id).hex()
                key = (u, float(o.x), float(o.y))
                self.lookup[key] = k if key not in self.lookup else -1

    def serialized(self, k: int, stamp_ns: int) -> Tuple[bytes, bytes]:
        """CDR bytes of frame ``k``'s objects and lights messages, every header at ``stamp_ns``."""
        obs, ended, lights = self.frames[k]
        stamp = stamp_ns / NS
        return (serialize_marker_objects(obs, stamp, "map", ended=ended),
                serialize(encode_marker_lights(lights, stamp, "map", positions=self.positions)))

    def frame_of(self, objects: Sequence[Tuple[str, float, float]]) -> Optional[int]:
        """Newest frame among the (UUID hex, x, y) of an objects output that match one frame."""
        found = [self.lookup.get(o, -1) for o in objects]
        found = [k for k in found if k >= 0]
        return max(found) if found else None


_OBS_FIELDS = ("track_id", "object_class", "stamp", "x", "y", "yaw", "length", "width")


def _write_frames(path: str, args: dict, frames) -> None:
    doc = {"args": args, "frames": [[[[getattr(o, f) for f in _OBS_FIELDS] for o in obs], ended,
                                     [[int(lid), int(state)] for lid, state in lights.items()]]
                                    for obs, ended, lights in frames]}
    with open(path + ".tmp", "w", encoding="utf-8") as f:
        json.dump(doc, f)
    os.replace(path + ".tmp", path)


def _read_frames(path: str, args: dict):
    """The frames of ``path`` (``_write_frames``; floats round-trip exactly), None when it is
    missing, unreadable or for other arguments."""
    try:
        with open(path, encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, ValueError):
        return None
    if doc.get("args") != args:
        return None
    return [([ObjectObservation(*o) for o in obs], list(ended), {lid: LightState(state) for lid, state in lights})
            for obs, ended, lights in doc["frames"]]


class LatencyProbe:
    """The probe's rclpy node and records (module docstring)."""

    def __init__(self, node_name: str):
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("tgn_latency_probe", context=self.context)
        self.status_name = f"{node_name}: prediction"
        self._lock = threading.Lock()
        self.outputs: Dict[int, Dict[str, object]] = {}   # cycle stamp ns -> record
        self.objects: Dict[int, List[Tuple[str, float, float]]] = {}
        self.diagnostics: List[Dict[str, object]] = []
        self.out_qos = out_qos = QoSProfile(depth=50, history=HistoryPolicy.KEEP_LAST,
                                            reliability=ReliabilityPolicy.RELIABLE,
                                            durability=DurabilityPolicy.VOLATILE)
        in_qos = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
        base = f"/{node_name}"
        self.traj_sub = self.node.create_subscription(MultiDOFJointTrajectory, f"{base}/output/trajectories",
                                                      self._on_trajectories, out_qos, raw=True)
        self.node.create_subscription(PredictedObjects, f"{base}/output/objects", self._on_objects, out_qos, raw=True)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, out_qos)
        self.objects_pub = self.node.create_publisher(MarkerArray, f"{base}/input/objects", in_qos)
        self.lights_pub = self.node.create_publisher(MarkerArray, f"{base}/input/traffic_lights", in_qos)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name="latency_probe_executor", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass
        except Exception:  # the context was shut down under the executor: nothing to spin any more
            if self.context.ok():
                raise

    def _on_trajectories(self, data: bytes, info) -> None:
        stamp = header_stamp_ns(data)
        with self._lock:
            self.outputs[stamp] = {"stamp_ns": stamp, "received_ns": int(info["received_timestamp"]),
                                   "source_ns": int(info["source_timestamp"])}

    def _on_objects(self, data: bytes, info) -> None:
        stamp = header_stamp_ns(data)
        objects = predicted_object_positions(data, OBJECTS_CHECKED)
        with self._lock:
            self.objects[stamp] = objects

    def _on_diagnostics(self, msg, info) -> None:
        got = diagnostic_values(msg, self.status_name)
        if got is None:
            return
        stamp, level, message, values = got
        kept = {k: v for k, v in values.items() if k in DIAG_KEYS or k.startswith(DIAG_PREFIXES)}
        with self._lock:
            self.diagnostics.append({"stamp_ns": stamp, "received_ns": int(info["received_timestamp"]), "level": level,
                                     "message": message, "values": kept})

    def node_ready(self) -> bool:
        """The node subscribes to both inputs and publishes trajectories."""
        return (self.objects_pub.get_subscription_count() > 0 and self.lights_pub.get_subscription_count() > 0
                and self.traj_sub.get_publisher_count() > 0)

    def newest_output_ns(self) -> int:
        with self._lock:
            return max(self.outputs, default=-1)

    def wait_for_node(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for ``node_ready``; False when it did not come."""
        deadline = time.monotonic() + timeout
        while not self.node_ready():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.05)
        return True

    def wait_for_outputs(self, end_ns: int) -> None:
        """Wait up to ``TAIL_S`` s for the trajectories of a cycle stamped ``end_ns`` or later,
        then 0.2 s for the other outputs and ``/diagnostics`` of that cycle, which follow it."""
        tail = time.monotonic() + TAIL_S
        while self.newest_output_ns() < end_ns and time.monotonic() < tail:
            time.sleep(0.05)
        time.sleep(0.2)

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=5.0)
            self._thread.join(timeout=5.0)
            self.node.destroy_node()
        finally:
            if self.context.ok():
                rclpy.shutdown(context=self.context)


def sleep_until(t_ns: int) -> None:
    while True:
        left = (t_ns - time.time_ns()) / NS
        if left <= 0:
            return
        time.sleep(min(left, 0.05))


def run(map_path: str, vehicles: int, seconds: float, warmup: float, input_hz: float, seed: int,
        node_name: str = NODE_NAME, node_timeout: float = 120.0,
        plan_cache: str = "") -> Optional[Dict[str, object]]:
    """Feed the node and record its outputs (module docstring); None when the node did not appear."""
    n_warm = int(math.ceil(warmup * input_hz))
    n_frames = n_warm + int(math.ceil(seconds * input_hz))
    period_ns = int(round(NS / input_hz * (1.0 + 1.0 / max(1, n_frames - n_warm))))
    plan = TrafficPlan(map_path, vehicles, seed, n_frames, period_ns / NS, cache=plan_cache)
    probe = LatencyProbe(node_name)
    try:
        if not probe.wait_for_node(node_timeout):
            return None
        t0 = time.time_ns() + int(START_DELAY_S * NS)
        frames: List[List[int]] = []
        next_msgs = plan.serialized(0, t0)
        for k in range(n_frames):
            stamp = t0 + k * period_ns
            sleep_until(stamp)
            published = time.time_ns()
            probe.objects_pub.publish(next_msgs[0])
            probe.lights_pub.publish(next_msgs[1])
            frames.append([seconds_to_ns(stamp / NS), published])
            if k + 1 < n_frames:
                next_msgs = plan.serialized(k + 1, stamp + period_ns)
        end = t0 + (n_frames - 1) * period_ns
        probe.wait_for_outputs(end)
    finally:
        probe.close()
    outputs = []
    for stamp in sorted(probe.outputs):
        rec = dict(probe.outputs[stamp])
        objects = probe.objects.get(stamp)
        rec["frame"] = plan.frame_of(objects) if objects else None
        outputs.append(rec)
    return {"t0_ns": t0, "measure_start_ns": t0 + n_warm * period_ns, "end_ns": end, "period_ns": period_ns,
            "vehicles": vehicles, "frames": frames, "outputs": outputs,
            "diagnostics": sorted(probe.diagnostics, key=lambda d: d["stamp_ns"])}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tgn_ros.bench.ros.latency_probe", description=__doc__.split("\n\n")[0])
    p.add_argument("--map", required=True, help="map file the node runs on (GridTraffic drives on it)")
    p.add_argument("--vehicles", type=int, required=True)
    p.add_argument("--seconds", type=float, required=True, help="measured seconds of input")
    p.add_argument("--warmup", type=float, default=4.0, help="seconds of input before the measured ones (4)")
    p.add_argument("--input-hz", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=0)
    add_node_arguments(p)
    p.add_argument("--plan-cache", default="", help="JSON file of the traffic frames: read if it holds these "
                   "arguments' frames, else written (default: none, computed)")
    return p


def main(argv: Optional[List[str]] = None) -> int:
    args = _parser().parse_args(argv)
    if args.vehicles < 1 or args.seconds <= 0 or args.warmup < 0 or args.input_hz <= 0:
        print("latency_probe: error: --vehicles >= 1, --seconds > 0, --warmup >= 0, --input-hz > 0", file=sys.stderr)
        return 2
    res = run(args.map, args.vehicles, args.seconds, args.warmup, args.input_hz, args.seed, args.node_name,
              args.node_timeout, args.plan_cache)
    return write_result("latency_probe", res, args)


def add_node_arguments(p: argparse.ArgumentParser) -> None:
    """The probes' ``--node-name``, ``--node-timeout`` and ``--out`` options."""
    p.add_argument("--node-name", default=NODE_NAME)
    p.add_argument("--node-timeout", type=float, default=120.0, help="seconds to wait for the node (120)")
    p.add_argument("--out", required=True, help="JSON result")


def write_result(prog: str, res: Optional[Dict[str, object]], args) -> int:
    """A probe's exit: ``res`` written to ``args.out`` as JSON (atomic) -> 0; None (the node did
    not appear) -> the error printed, 1."""
    if res is None:
        print(f"{prog}: error: no {args.node_name} subscribing to its inputs within {args.node_timeout:g} s "
              f"(ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')})", file=sys.stderr)
        return 1
    with open(args.out + ".tmp", "w", encoding="utf-8") as f:
        json.dump(res, f)
    os.replace(args.out + ".tmp", args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
