"""``tgn_node``: TrafficGraphNet prediction as a ROS 2 node (the only module importing rclpy).

Topics (relative to the node name, default ``/tgn_node/...``):

* in  ``~/input/objects``         MarkerArray (``objects_type: markers``), Odometry
                                  (``objects_type: odometry``) or Autoware TrackedObjects
                                  (``objects_type: autoware``) — decoded by ``msg_adapters``
* in  ``~/input/traffic_lights``  MarkerArray, one text marker per map light (``lights_type:
                                  markers``), or Autoware TrafficLightGroupArray (``autoware``)
* out ``~/output/trajectories``   MultiDOFJointTrajectory, every actor, ``horizon`` (12) steps
* out ``~/output/interactions``   DiagnosticArray, one status per edge (label + probabilities)
* out ``~/output/traffic_lights`` DiagnosticArray, inferred state + probabilities per light
* out ``~/output/markers``        MarkerArray for RViz (DELETEALL first)
* out ``~/output/objects``        Autoware PredictedObjects: one path per predicted actor, the
                                  tracked objects' UUID / class / shape / kinematics carried
                                  (``msg_adapters.autoware_outputs``)
* out ``/diagnostics``            DiagnosticArray: stage timings, counts, drops by reason

Every cycle publishes all six with the same header stamp (the node clock at the cycle) and the
``fixed_frame``.  The cycle runs on a timer of the node clock (``use_sim_time`` + ``/clock``
works) in its own mutually exclusive callback group; subscriptions are in another group and a
lock guards the pipeline buffers, so a ``MultiThreadedExecutor`` is safe.

Input handling: decoding (``msg_adapters``) and buffering (``ScenePipeline``) drop bad entries
and count them by reason (``/diagnostics``); a cycle that raises is logged, counted as
``cycle_errors`` and the next cycle runs.  A missing or invalid model / map file is fatal at
start-up: ``TgnNode`` raises ``StartupError`` naming the file, ``main`` logs FATAL, exits 1.

Replay (``tgn_ros.jobs.replay``) uses this same class: it constructs it with
``start_timer=False``, feeds messages through ``on_objects`` / ``on_traffic_lights`` (the
subscription callbacks) and calls ``run_cycle`` at each cycle boundary of simulated time.
"""
from __future__ import annotations

import math
import sys
import threading
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

import numpy as np
import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from msg_adapters import cdr
from msg_adapters.autoware import decode_tracked_objects, decode_tracked_objects_cdr, decode_traffic_light_groups
from msg_adapters.autoware_outputs import (encode_predicted_objects, live_objects, remember_objects,
                                           serialize_predicted_objects)
from msg_adapters.lights import decode_marker_lights
from msg_adapters.node_types import (LIGHT_MESSAGE_TYPES, OBJECT_MESSAGE_TYPES, DiagnosticArray,
                                     FloatingPointRange, IntegerRange, MarkerArray, MultiDOFJointTrajectory,
                                     ParameterDescriptor, ParameterType, PredictedObjects)
from msg_adapters.objects import decode_marker_objects, decode_odometry
from msg_adapters.stamps import ns_to_seconds
from msg_adapters.outputs import (LEVEL_ERROR, LEVEL_OK, LEVEL_WARN, encode_diagnostics,
                                  encode_interactions, encode_light_states, encode_markers,
                                  encode_trajectories)

from .allocator import keep_freed_memory
from .map_format import MapData, MapFormatError, load_map
from .model.precision import PRECISIONS
from .paths import DEFAULT_MAP, DEFAULT_MODEL, package_data_path  # noqa: F401 (re-exported)
from .predictions import Predictions

NODE_NAME = "tgn_node"
WARN_THROTTLE_S = 5.0


class StartupError(RuntimeError):
    """The node cannot start (bad model / map file or parameter); the message names the cause."""



@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: object
    description: str
    low: Optional[float] = None
    high: Optional[float] = None
    choices: Optional[tuple] = None


PARAMS = (
    ParamSpec("model_path", "", "TorchScript model file (tgn export); empty = the shipped tgn_ros/data/model.pt"),
    ParamSpec("map_path", "", "tgn_map file (.json / .json.gz); empty = the shipped tgn_ros/data/demo_map.json.gz"),
    ParamSpec("fixed_frame", "map", "frame of every input and output; inputs in other frames are dropped"),
    ParamSpec("rate_hz", 2.0, "prediction cycles per second (node clock)", 0.01, 100.0),
    ParamSpec("max_light_age", 1.0, "s: a light state older than this counts as UNKNOWN", 0.0, 3600.0),
    ParamSpec("max_track_age", 1.0, "s without an observation before a track expires", 0.0, 3600.0),
    ParamSpec("ego_id", "", "track id of the self-driving vehicle (centre of the ego_radius filter); empty = none"),
    ParamSpec("qos_depth", 10, "history depth of the input subscriptions and the output publishers", 1, 10000),
    ParamSpec("qos_reliability", "reliable", "input subscription reliability", choices=("reliable", "best_effort")),
    ParamSpec("torch_threads", 1, "torch intra-op threads for inference (0 = torch default)", 0, 256),
    ParamSpec("element_actor_radius", 25.0, "m: traffic element <-> actor edges when closer than this", 0.0, 1e4),
    ParamSpec("ego_radius", 300.0, "m: actors farther than this from the ego vehicle are dropped", 0.0, 1e6),
    ParamSpec("max_actors", 512, "hard cap on actors per graph (nearest to the ego kept)", 1, 100000),
    ParamSpec("objects_type", "markers", "message type of ~/input/objects", choices=tuple(OBJECT_MESSAGE_TYPES)),
    ParamSpec("lights_type", "markers", "message type of ~/input/traffic_lights", choices=tuple(LIGHT_MESSAGE_TYPES)),
    ParamSpec("light_min_confidence", 0.0, "lights_type autoware: light elements less confident than this "
              "count as UNKNOWN (the model infers the state)", 0.0, 1.0),
    ParamSpec("node_bucket", 16, "the model runs on graphs padded to a multiple of this many nodes "
              "(new input shapes cost slow runs); 1 = no padding", 1, 4096),
    ParamSpec("edge_bucket", 128, "the same for edges (padding edges are self-loops on a padding node)", 1, 1 << 20),
    ParamSpec("serialize_outputs", True, "publish the outputs as CDR bytes built with numpy (msg_adapters.cdr, "
              "~20x faster); false = rclpy message objects (same content)"),
    ParamSpec("map_encoder_precision", "auto", "CNN precision: auto = bfloat16 where the CPU has AMX / "
              "AVX512-BF16, else float32", choices=PRECISIONS),
)


def _descriptor(p: ParamSpec) -> ParameterDescriptor:
    d = ParameterDescriptor(name=p.name, description=p.description, read_only=True)
    if isinstance(p.default, bool):
        d.type = ParameterType.PARAMETER_BOOL
    elif isinstance(p.default, int):
        d.type = ParameterType.PARAMETER_INTEGER
        if p.low is not None:
            d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=0)]
    elif isinstance(p.default, float):
        d.type = ParameterType.PARAMETER_DOUBLE
        if p.low is not None:
            d.floating_point_range = [FloatingPointRange(from_value=float(p.low), to_value=float(p.high), step=0.0)]
    else:
        d.type = ParameterType.PARAMETER_STRING
        if p.choices:
            d.additional_constraints = "one of: " + ", ".join(p.choices)
    return d


@dataclass
class CycleResult:
    """What one cycle produced (given to ``cycle_listeners``; replay records it).

    ``stamp`` / ``stamp_ns``: the cycle time (float s / exact ns of the node clock);
    ``messages``: resolved topic -> what was published, in publish order: a message object, or
    its serialized CDR ``bytes`` (the five prediction outputs when ``serialize_outputs`` is on;
    ``rclpy.serialization.deserialize_message`` turns them back); ``predictions`` None when the
    cycle failed (then only ``/diagnostics`` was published).
    """

    stamp: float
    stamp_ns: int
    predictions: Optional[Predictions]
    messages: Dict[str, object] = field(default_factory=dict)
    level: int = LEVEL_OK
    error: str = ""
    elements: int = 0
    graph_dropped: Dict[str, int] = field(default_factory=dict)


class TgnNode(Node):
    """The prediction node.  ``kwargs`` go to ``rclpy.node.Node`` (``context``,
    ``parameter_overrides``, ``cli_args``, ``namespace``, ...).

    ``start_timer=False`` creates the cycle timer cancelled (replay drives ``run_cycle``).
    Raises ``StartupError`` for a missing/invalid model or map file or an invalid parameter.
    """

    def __init__(self, node_name: str = NODE_NAME, *, start_timer: bool = True, **kwargs):
        super().__init__(node_name, **kwargs)
        try:
            self._setup(start_timer)
        except BaseException:
            self.destroy_node()
            raise

    # ------------------------------------------------------------------ set-up
    def _setup(self, start_timer: bool) -> None:
        for p in PARAMS:
            try:
                self.declare_parameter(p.name, p.default, _descriptor(p))
            except (ParameterException, InvalidParameterTypeException, InvalidParameterValueException) as exc:
                raise StartupError(f"parameter {p.name!r}: {exc}") from None
        self.params = {p.name: self.get_parameter(p.name).value for p in PARAMS}
        for p in PARAMS:
            if p.choices and self.params[p.name] not in p.choices:
                raise StartupError(f"parameter {p.name!r}: {self.params[p.name]!r} is not one of {list(p.choices)}")
        prm = self.params
        self.fixed_frame = str(prm["fixed_frame"])
        if not self.fixed_frame:
            raise StartupError("parameter 'fixed_frame' must not be empty")
        self.period = 1.0 / float(prm["rate_hz"])
        self.serialize_outputs = bool(prm["serialize_outputs"])

        model_path = prm["model_path"] or package_data_path(DEFAULT_MODEL)
        map_path = prm["map_path"] or package_data_path(DEFAULT_MAP)
        self.model_path, self.map_path = model_path, map_path
        self.map = self._load_map(map_path)
        self.predictor = self._load_predictor(model_path)
        self.config = self.predictor.config
        self.element_positions = {int(e.id): (float(e.position[0]), float(e.position[1])) for e in self.map.elements}
        self.light_ids = set(self.map.light_ids())

        self._lock = threading.Lock()        # input buffers and counters
        self._cycle_lock = threading.Lock()  # one cycle at a time; stop() waits on it
        self._stopping = False
        self._counts: Counter = Counter()    # decode drops, messages, cycles (cumulative)
        self._base_counters: Counter = Counter()  # pipeline counters of pipelines replaced after a clock jump
        self._last_stamp: Optional[float] = None
        self.cycle_listeners: List[Callable[[CycleResult], None]] = []
        self.last_result: Optional[CycleResult] = None
        self._objects: Dict[str, tuple] = {}  # track id -> (stamp, latest TrackedObject / observation)

        depth = int(prm["qos_depth"])
        reliability = (ReliabilityPolicy.RELIABLE if prm["qos_reliability"] == "reliable"
                       else ReliabilityPolicy.BEST_EFFORT)
        in_qos = QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=reliability)
        out_qos = QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
        self._input_group = MutuallyExclusiveCallbackGroup()
        self._cycle_group = MutuallyExclusiveCallbackGroup()
        self.objects_type = str(prm["objects_type"])
        # Autoware objects arrive as CDR bytes (decode_tracked_objects_cdr: several times faster than
        # rclpy's conversion of a whole TrackedObjects into message objects)
        self.objects_sub = self.create_subscription(
            OBJECT_MESSAGE_TYPES[self.objects_type], "~/input/objects", self.on_objects, in_qos,
            callback_group=self._input_group, raw=self.objects_type == "autoware")
        self.lights_type = str(prm["lights_type"])
        self.lights_sub = self.create_subscription(
            LIGHT_MESSAGE_TYPES[self.lights_type], "~/input/traffic_lights", self.on_traffic_lights, in_qos,
            callback_group=self._input_group)
        self.pub_trajectories = self.create_publisher(MultiDOFJointTrajectory, "~/output/trajectories", out_qos)
        self.pub_interactions = self.create_publisher(DiagnosticArray, "~/output/interactions", out_qos)
        self.pub_lights = self.create_publisher(DiagnosticArray, "~/output/traffic_lights", out_qos)
        self.pub_markers = self.create_publisher(MarkerArray, "~/output/markers", out_qos)
        self.pub_objects = self.create_publisher(PredictedObjects, "~/output/objects", out_qos)
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.timer = self.create_timer(self.period, self._on_timer, callback_group=self._cycle_group,
                                       autostart=start_timer)
        self.get_logger().info(
            f"model {model_path}, map {map_path} ({len(self.map.lanes)} lanes, {len(self.map.elements)} "
            f"elements), fixed frame {self.fixed_frame!r}, {prm['rate_hz']} Hz, objects as {self.objects_type}, "
            f"map encoder {self.predictor.map_encoder_precision}")

    def _load_map(self, path: str) -> MapData:
        try:
            m = load_map(path)
        except MapFormatError as exc:
            raise StartupError(f"cannot load map_path {path!r}: {exc}") from None
        if m.frame_id and m.frame_id.lstrip("/") != self.fixed_frame.lstrip("/"):
            raise StartupError(f"map file {path!r} is in frame {m.frame_id!r} but fixed_frame is "
                               f"{self.fixed_frame!r} (no tf2 here: they must be the same)")
        return m

    def _load_predictor(self, path: str):
        from .model.export import ModelLoadError, load_model
        from .predictor import Predictor

        try:
            model = load_model(path)
        except ModelLoadError as exc:
            raise StartupError(f"cannot load model_path {path!r}: {exc}") from None
        prm = self.params
        graph = {"element_actor_radius": float(prm["element_actor_radius"]),
                 "ego_radius": float(prm["ego_radius"]), "max_actors": int(prm["max_actors"])}
        history = {"max_light_age": float(prm["max_light_age"]), "max_track_age": float(prm["max_track_age"])}
        predictor = Predictor(model, self.map, fixed_frame=self.fixed_frame,
                              torch_threads=int(prm["torch_threads"]), graph_overrides=graph,
                              history_overrides=history, node_bucket=int(prm["node_bucket"]),
                              edge_bucket=int(prm["edge_bucket"]),
                              map_encoder_precision=str(prm["map_encoder_precision"]))
        predictor.pipeline.ego_id = prm["ego_id"] or None
        return predictor

    # ------------------------------------------------------------------ inputs
    def now_sec(self) -> float:
        return ns_to_seconds(self.get_clock().now().nanoseconds)

    def _count_decode(self, kind: str, res) -> None:
        for reason, n in res.drops.items():
            self._counts[f"{kind}.decode.{reason}"] += n

    def _log_decode(self, kind: str, res) -> None:
        """Throttled warnings for one decoded message (wrong frames separately from the rest)."""
        if res.drops.get("wrong_frame"):
            self.get_logger().warning(
                f"{kind}: {res.drops['wrong_frame']} entries not in the fixed frame {self.fixed_frame!r} "
                f"dropped (no tf2: publish in {self.fixed_frame!r})", throttle_duration_sec=WARN_THROTTLE_S)
        other = [w for w in res.warnings if "(wrong_frame)" not in w]
        if other:
            self.get_logger().warning(f"{kind}: {other[0]}" + (f" (+{len(other) - 1} more)" if len(other) > 1 else ""),
                                      throttle_duration_sec=WARN_THROTTLE_S)

    def on_objects(self, msg) -> None:
        """Subscription callback of ``~/input/objects`` (MarkerArray, Odometry, TrackedObjects or its CDR bytes)."""
        try:
            now = self.now_sec()
            if self.objects_type == "markers":
                res = decode_marker_objects(msg, self.fixed_frame, default_stamp=now)
            elif self.objects_type == "autoware":
                decode = decode_tracked_objects_cdr if isinstance(msg, bytes) else decode_tracked_objects
                res = decode(msg, self.fixed_frame, default_stamp=now)
            else:
                res = decode_odometry(msg, self.fixed_frame, default_stamp=now)
            with self._lock:
                self._counts["objects.messages"] += 1
                self._count_decode("objects", res)
                self.predictor.pipeline.add_objects(res.items)
                remember_objects(self._objects, res.items, getattr(res, "tracked", {}))
            self._log_decode("objects", res)
        except Exception as exc:  # never let one message kill the node
            self._input_error("objects", exc)

    def on_traffic_lights(self, msg) -> None:
        """Subscription callback of ``~/input/traffic_lights`` (MarkerArray or TrafficLightGroupArray)."""
        try:
            if self.lights_type == "autoware":
                res = decode_traffic_light_groups(msg, self.light_ids, float(self.params["light_min_confidence"]),
                                                  default_stamp=self.now_sec())
            else:
                res = decode_marker_lights(msg, self.light_ids, default_stamp=self.now_sec())
            with self._lock:
                self._counts["lights.messages"] += 1
                self._count_decode("lights", res)
                self.predictor.pipeline.add_lights(res.lights)
            self._log_decode("lights", res)
        except Exception as exc:
            self._input_error("lights", exc)

    def _input_error(self, kind: str, exc: Exception) -> None:
        with self._lock:
            self._counts[f"{kind}.input_errors"] += 1
        self.get_logger().error(f"{kind}: message could not be processed: {exc!r}",
                                throttle_duration_sec=WARN_THROTTLE_S)

    # ------------------------------------------------------------------ cycle
    def _on_timer(self) -> None:
        self.run_cycle()

    def counters(self) -> Dict[str, int]:
        """Cumulative counts: decode drops, pipeline drops/stale, messages, cycles, errors."""
        with self._lock:
            return self._counters_locked()

    def _counters_locked(self) -> Dict[str, int]:
        c = Counter(self._counts)
        c.update(self._base_counters)
        c.update(self.predictor.pipeline.counters)
        return dict(sorted(c.items()))

    def _reset_pipeline_locked(self, stamp: float) -> None:
        """The clock went backwards (bag loop / restart): start from empty buffers."""
        from .pipeline import ScenePipeline

        old = self.predictor.pipeline
        self._base_counters.update(old.counters)
        self.predictor.pipeline = ScenePipeline(self.map, self.config, fixed_frame=self.fixed_frame, ego_id=old.ego_id)
        self._counts["clock_jumps_back"] += 1
        self._objects.clear()
        self.get_logger().warning(f"clock jumped back to {stamp:.3f} s (last cycle {self._last_stamp:.3f} s); "
                                  "history cleared", throttle_duration_sec=WARN_THROTTLE_S)

    def stop(self, timeout: float = 10.0) -> bool:
        """Stop cycling (shutdown): no new cycle starts; waits for a running one to finish.

        Returns False when the running cycle did not finish within ``timeout`` seconds.
        """
        self._stopping = True
        try:
            self.timer.cancel()
        except Exception:  # the context may already be shut down (SIGINT): nothing to cancel
            pass
        if self._cycle_lock.acquire(timeout=timeout):
            self._cycle_lock.release()
            return True
        return False

    def run_cycle(self, stamp: Optional[float] = None) -> CycleResult:
        """One prediction cycle at ``stamp`` (default: the node clock now); publishes everything.

        Never raises: an exception is logged, counted (``cycle_errors``) and reported in
        ``/diagnostics`` with level ERROR.  After ``stop()`` it returns at once (nothing published).
        """
        with self._cycle_lock:
            if self._stopping:
                return CycleResult(stamp=float("nan"), stamp_ns=-1, predictions=None, level=LEVEL_ERROR,
                                   error="node stopped")
            return self._run_cycle(stamp)

    def _run_cycle(self, stamp: Optional[float]) -> CycleResult:
        t0 = time.perf_counter()
        if stamp is None:
            stamp_ns = int(self.get_clock().now().nanoseconds)
            stamp = ns_to_seconds(stamp_ns)
        else:
            stamp_ns = int(round(stamp * 1e9))
        result = CycleResult(stamp=stamp, stamp_ns=stamp_ns, predictions=None)
        timings: Dict[str, float] = {}
        try:
            with self._lock:
                if self._last_stamp is not None and stamp < self._last_stamp - 1e-9:
                    self._reset_pipeline_locked(stamp)
                self._last_stamp = stamp
                # the input buffers are read only here; inputs keep arriving while the model runs
                built = self.predictor.build(stamp)
                build_timings = dict(self.predictor.pipeline.timings)
                for reason, n in built[0].meta.get("dropped", {}).items():
                    self._counts[f"graph.{reason}"] += int(n)
                result.graph_dropped = {k: int(v) for k, v in built[0].meta.get("dropped", {}).items()}
                result.elements = int(built[0].meta.get("num_elements", 0))
                objects = live_objects(self._objects, stamp, float(self.params["max_track_age"]))
            pred = self.predictor.infer(built[0], stamp, build_timings)
            timings.update(pred.timings)
            t1 = time.perf_counter()
            initial_yaw = actor_xy = None
            current = {}
            if built is not None:
                batch = built[0]
                rows = {nid: r for r, nid in enumerate(batch.node_ids[:len(pred.actor_ids)])}
                if all(a in rows for a in pred.actor_ids):
                    r = np.array([rows[a] for a in pred.actor_ids], np.int64)
                    initial_yaw = batch.node_poses[r, 2].astype(np.float64)
                    actor_xy = {a: batch.node_poses[rows[a], :2].astype(np.float64) for a in pred.actor_ids}
                    current = {a: tuple(float(v) for v in batch.node_poses[rows[a], :3]) for a in pred.actor_ids}
            if self.serialize_outputs:  # bytes, same content as the message encoders (msg_adapters.cdr)
                outputs = [
                    (self.pub_trajectories, cdr.serialize_trajectories(pred, initial_yaw=initial_yaw)),
                    (self.pub_interactions, cdr.serialize_interactions(pred)),
                    (self.pub_lights, cdr.serialize_light_states(pred)),
                    (self.pub_markers, cdr.serialize_markers(pred, element_positions=self.element_positions,
                                                             actor_positions=actor_xy)),
                    (self.pub_objects, serialize_predicted_objects(pred, objects, current)),
                ]
            else:
                outputs = [
                    (self.pub_trajectories, encode_trajectories(pred, initial_yaw=initial_yaw)),
                    (self.pub_interactions, encode_interactions(pred)),
                    (self.pub_lights, encode_light_states(pred)),
                    (self.pub_markers, encode_markers(pred, element_positions=self.element_positions,
                                                      actor_positions=actor_xy)),
                    (self.pub_objects, encode_predicted_objects(pred, objects, current)),
                ]
            timings["encode"] = time.perf_counter() - t1
            t2 = time.perf_counter()
            for pub, msg in outputs:
                pub.publish(msg)
                result.messages[pub.topic_name] = msg
            timings["publish"] = time.perf_counter() - t2
            result.predictions = pred
        except Exception as exc:
            if self._stopping or not self.context.ok():  # shutting down under a running cycle
                return result
            with self._lock:
                self._counts["cycle_errors"] += 1
            result.level = LEVEL_ERROR
            result.error = f"{type(exc).__name__}: {exc}"
            self.get_logger().error(f"prediction cycle at {stamp:.3f} s failed: {result.error}\n"
                                    f"{traceback.format_exc()}", throttle_duration_sec=WARN_THROTTLE_S)
        total = time.perf_counter() - t0
        timings["total"] = total
        self._publish_diagnostics(result, timings, total)
        self.last_result = result
        for listener in list(self.cycle_listeners):
            try:
                listener(result)
            except Exception as exc:
                self.get_logger().error(f"cycle listener failed: {exc!r}", throttle_duration_sec=WARN_THROTTLE_S)
        return result

    def _publish_diagnostics(self, result: CycleResult, timings: Dict[str, float], total: float) -> None:
        try:
            with self._lock:
                self._counts["cycles"] += 1
                overrun = total > self.period
                if overrun:
                    self._counts["cycle_overruns"] += 1
                counters = self._counters_locked()
            pred = result.predictions
            values: Dict[str, object] = {f"time.{k}": float(v) for k, v in timings.items()}
            values["period"] = self.period
            values["stamp"] = f"{result.stamp:.9f}"
            if pred is not None:
                values["actors"] = len(pred.actor_ids)
                values["elements"] = result.elements
                values["edges"] = len(pred.edge_src)
                values["lights"] = len(pred.light_ids)
                values["lights_inferred"] = int(sum(pred.light_inferred))
            values["actors_dropped"] = int(sum(result.graph_dropped.values()))
            values.update(counters)
            values.setdefault("cycle_errors", 0)
            if result.level == LEVEL_ERROR:
                level, message = LEVEL_ERROR, f"cycle failed: {result.error}"
            elif overrun:
                level = LEVEL_WARN
                message = f"cycle took {total * 1e3:.0f} ms, longer than the {self.period * 1e3:.0f} ms period"
                result.level = LEVEL_WARN
            else:
                level, message = LEVEL_OK, f"{values.get('actors', 0)} actors, {values.get('edges', 0)} edges"
            msg = encode_diagnostics(f"{self.get_name()}: prediction", level, message, values, result.stamp)
            msg.header.frame_id = self.fixed_frame
            self.pub_diagnostics.publish(msg)
            result.messages[self.pub_diagnostics.topic_name] = msg
        except Exception as exc:
            self.get_logger().error(f"diagnostics failed: {exc!r}", throttle_duration_sec=WARN_THROTTLE_S)


class SimTimeSession:
    """A ``TgnNode`` in a private rclpy context on simulated time (``tgn replay``, tests).

    ``parameters``: node parameter overrides (``use_sim_time`` is forced True).  ``isolated``:
    the context is created with ``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` (restored right after
    ``rclpy.init``), so nothing outside this process is discovered: no foreign ``/clock`` or
    inputs can leak in, nothing leaks out.  ``timer``: start the node's cycle timer (realtime
    replay) or leave it cancelled (deterministic replay calls ``cycle``).

    Deterministic use: ``set_clock(t_ns)`` publishes ``rosgraph_msgs/Clock`` on ``/clock`` and
    spins until the node clock reads exactly ``t_ns``; ``feed(topic, msg)`` calls the node's
    subscription callback of that topic (the same code the DDS subscription runs); ``cycle()``
    runs one cycle at the node clock.  Realtime use: ``spin_in_background()``, then
    ``publish_clock`` / ``publish_input`` go over DDS and the node's timer fires on the sim clock.
    """

    def __init__(self, parameters: Optional[Dict[str, object]] = None, *, isolated: bool = True,
                 timer: bool = False, domain_id: Optional[int] = None, node_name: str = NODE_NAME):
        import os

        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.signals import SignalHandlerOptions

        from msg_adapters.node_types import Clock

        self._Clock = Clock
        self.context = Context()
        key = "ROS_AUTOMATIC_DISCOVERY_RANGE"
        old = os.environ.get(key)
        if isolated:
            os.environ[key] = "OFF"
        try:
            rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        finally:
            if isolated:
                if old is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = old
        self.node: Optional[TgnNode] = None
        self.helper: Optional[Node] = None
        self._thread: Optional[threading.Thread] = None
        try:
            params = dict(parameters or {})
            params["use_sim_time"] = True
            overrides = [Parameter(k, value=v) for k, v in params.items()]
            self.node = TgnNode(node_name, context=self.context, parameter_overrides=overrides, start_timer=timer)
            self.helper = Node(f"{node_name}_replay_driver", context=self.context)
            self.clock_pub = self.helper.create_publisher(Clock, "/clock", 10)
            self._input_pubs: Dict[str, object] = {}
            self._callbacks = {self.node.objects_sub.topic_name: self.node.on_objects,
                               self.node.lights_sub.topic_name: self.node.on_traffic_lights}
            self._types = {self.node.objects_sub.topic_name: self.node.objects_sub.msg_type,
                           self.node.lights_sub.topic_name: self.node.lights_sub.msg_type}
            self.executor = (MultiThreadedExecutor(num_threads=2, context=self.context) if timer
                             else SingleThreadedExecutor(context=self.context))
            self.executor.add_node(self.node)
            self.executor.add_node(self.helper)
        except BaseException:
            self.close()
            raise

    @property
    def input_topics(self) -> Dict[str, type]:
        """Resolved input topic -> message class the node expects there."""
        return dict(self._types)

    def now_ns(self) -> int:
        return int(self.node.get_clock().now().nanoseconds)

    def set_clock(self, t_ns: int, timeout: float = 5.0) -> None:
        """Publish ``/clock`` = ``t_ns`` and spin until the node clock reads it (RuntimeError on timeout)."""
        from msg_adapters.stamps import ns_to_time

        msg = self._Clock(clock=ns_to_time(int(t_ns)))
        deadline = time.monotonic() + timeout
        while self.now_ns() != int(t_ns):
            if time.monotonic() > deadline:
                raise RuntimeError(f"node clock did not reach {t_ns} ns within {timeout} s (reads {self.now_ns()})")
            self.clock_pub.publish(msg)
            self.executor.spin_once(timeout_sec=0.01)

    def feed(self, topic: str, msg) -> None:
        """Hand ``msg`` to the node's subscription callback of ``topic`` (KeyError if not an input)."""
        self._callbacks[topic](msg)

    def cycle(self) -> CycleResult:
        return self.node.run_cycle()

    # ---------------------------------------------------------------- realtime
    def spin_in_background(self) -> None:
        self._thread = threading.Thread(target=self._spin, name="tgn_replay_executor", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except (ExternalShutdownException, KeyboardInterrupt):
            pass
        except Exception as exc:  # the context was shut down under us: nothing to spin any more
            if self.context.ok():
                raise
            del exc

    def publish_clock(self, t_ns: int) -> None:
        from msg_adapters.stamps import ns_to_time

        self.clock_pub.publish(self._Clock(clock=ns_to_time(int(t_ns))))

    def publish_input(self, topic: str, msg) -> None:
        """Publish ``msg`` on the node's input ``topic`` over DDS (reliable, deep queue)."""
        pub = self._input_pubs.get(topic)
        if pub is None:
            qos = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
            pub = self._input_pubs[topic] = self.helper.create_publisher(self._types[topic], topic, qos)
        pub.publish(msg)

    def close(self) -> None:
        """Stop spinning, destroy the nodes and shut the private context down (idempotent)."""
        try:
            if self.node is not None:
                self.node.stop()
            if getattr(self, "executor", None) is not None:
                self.executor.shutdown(timeout_sec=5.0)
            if self._thread is not None:
                self._thread.join(timeout=5.0)
            for n in (self.helper, self.node):
                if n is not None:
                    n.destroy_node()
        finally:
            self.helper = self.node = None
            if self.context.ok():
                rclpy.shutdown(context=self.context)

    def __enter__(self) -> "SimTimeSession":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def freeze_startup_objects() -> None:
    """``gc.freeze()`` after start-up: the model, map and rclpy objects made so far move to the
    permanent generation, so the cyclic collector no longer rescans them in the cycles (each cycle
    allocates thousands of message objects, which triggers collections; bench-node measured
    64-vehicle p95 266 -> 170 ms on the session-1 model)."""
    import gc

    gc.collect()
    gc.freeze()


def main(args=None) -> int:
    """Entry point of ``tgn_node`` / ``python -m tgn_ros.node``: exit 0 on SIGINT, 1 on start-up errors."""
    keep_freed_memory()  # before the first tensors: no page faults on each cycle's buffers
    rclpy.init(args=args)
    node = None
    rc = 0
    try:
        node = TgnNode()
        freeze_startup_objects()
        executor = MultiThreadedExecutor(num_threads=2)
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as exc:
        rclpy.logging.get_logger(NODE_NAME).fatal(str(exc))
        rc = 1
    finally:
        if node is not None:
            node.stop()
            node.destroy_node()
        rclpy.try_shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())
