"""``TgnNode``: TrafficGraphNet prediction as a ROS 2 node (``tgn_node``).

Topics (relative to the node name, default ``/tgn_node/...``):

* in  ``~/input/objects``         MarkerArray (``objects_type: markers``), Odometry
                                  (``objects_type: odometry``) or Autoware TrackedObjects
                                  (``objects_type: autoware``) — decoded by ``msg_adapters``
* in  ``~/input/traffic_lights``  MarkerArray, one text marker per map light (``lights_type:
                                  markers``), or Autoware TrafficLightGroupArray (``autoware``)
* in  ``~/input/ego_odometry``    Odometry of the ego vehicle (Autoware:
                                  ``/localization/kinematic_state``): the track ``ego_id``
* out ``~/output/trajectories``   MultiDOFJointTrajectory, every tracked object's most likely path,
                                  ``horizon`` (12) steps
* out ``~/output/interactions``   DiagnosticArray, one status per edge (label + probabilities)
* out ``~/output/traffic_lights`` DiagnosticArray, inferred state + probabilities per light
* out ``~/output/markers``        MarkerArray for RViz (DELETEALL first; paths in a namespace per source)
* out ``~/output/objects``        Autoware PredictedObjects: every tracked object with its paths (the
                                  model's one, or the map-based predictor's with confidences), the
                                  tracked objects' UUID / class / shape / kinematics carried
                                  (``msg_adapters.autoware_outputs``); the ego left out

The model predicts the vehicles of its graph (``model_classes``); every other live track (other
classes, parked, beyond ``max_actors``, dropped by the graph filters) gets the map-based
predictor's paths (``tgn_ros.predictor``), counted per source and class in ``/diagnostics``
(``paths.<source>.<class>``).
* out ``/diagnostics``            DiagnosticArray: stage timings, counts, drops by reason

Every cycle publishes all six with the same header stamp and the ``fixed_frame``, each output
as soon as it is encoded, the paths first: trajectories, objects, interactions, traffic lights,
markers, then ``/diagnostics`` (``tgn_ros.ros.node_io.OUTPUT_ORDER``).  With
``cycle_trigger: timer`` (default) the cycle runs on a timer of the node clock (``use_sim_time``
+ ``/clock`` works), stamped with the node clock at its start; with ``objects`` it starts when an
objects message arrives, stamped with that message's stamp, at most ``rate_hz`` per second
(``tgn_ros.ros.cycle_trigger``, ``tgn_ros.ros.triggered_cycles``).  Cycles run in their own mutually
exclusive callback group; subscriptions are in another group and a lock guards the pipeline
buffers, so a multi-threaded executor is safe (spin ``GatedEventsExecutor``,
``tgn_ros.ros.executor``, rather than rclpy's ``MultiThreadedExecutor``, which busy-waits under
Fast DDS).

Bad input is dropped and counted by reason (``/diagnostics``): by the decoders
(``msg_adapters``), by the Predictor's buffers (plausibility bounds from the map extent and the
``position_margin`` / ``max_object_size`` / ``max_speed`` parameters) and, for messages with more
than ``max_objects_per_message`` entries, whole before they are deserialized (MarkerArray inputs
arrive as CDR bytes).  Non-finite outputs are dropped and counted by the Predictor.
``/diagnostics`` is WARN, with the reason, on an overrun, on input stamps off the node clock by
more than ``max_stamp_skew``, when no actor is left although objects arrive, and while
``cycle_budget`` holds the actor cap down.  QoS events (``qos.*``) are counted and logged.  A cycle
that raises is logged and counted (``cycle_errors``); the next cycle runs.  A missing or invalid
model / map file is fatal: ``TgnNode`` raises ``StartupError`` naming the file
(``tgn_ros.ros.startup``), ``main`` (``tgn_ros.ros.entry``) exits 1.

The node is wiring: parameters (``tgn_ros.ros.node_params``; run-time changes:
``tgn_ros.ros.runtime_params``), subscriptions that decode inputs (``msg_adapters``; the
callbacks: ``tgn_ros.ros.input_callbacks``) into the ``Predictor``
(``tgn_ros.predictor``: inputs, graph, model, output checks), the encoders of the outputs and
``/diagnostics`` (``tgn_ros.ros.cycle_report``).  Replay (``tgn_ros.jobs.replay``) uses this same
class through ``SimTimeSession`` (``tgn_ros.ros.sim_time``): it
constructs it with ``start_timer=False``, feeds messages through ``on_objects`` /
``on_traffic_lights`` (the subscription callbacks) and calls ``run_cycle`` at each cycle boundary
of simulated time (``cycle_trigger: objects``: ``run_triggered_cycle`` when ``cycle_due_ns`` is
reached).
"""
from __future__ import annotations

import threading
import time
import traceback
from collections import Counter
from typing import Callable, Dict, List, Optional

from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from msg_adapters.autoware_outputs import live_objects
from msg_adapters.node_types import (LIGHT_MESSAGE_TYPES, OBJECT_MESSAGE_TYPES, DiagnosticArray, MarkerArray,
                                     MultiDOFJointTrajectory, Odometry, PredictedObjects)
from msg_adapters.outputs import LEVEL_ERROR, encode_diagnostics
from msg_adapters.parameters import parameter_descriptor
from msg_adapters.stamps import ns_to_seconds

from ..paths import DEFAULT_MAP, DEFAULT_MODEL, package_data_path
from .cycle_report import CycleResult, cycle_status, cycle_values, input_warnings, non_finite_warning
from .input_callbacks import WARN_THROTTLE_S, InputCallbacks
from .node_io import encode_outputs
from .node_params import (MODEL_PARAMS, PARAMS, RUNTIME_PARAMS, input_bounds, invalid_choice, model_config_log,
                          model_parameters)
from .rclpy_compat import parameter_overrides
from .runtime_params import RuntimeParameters
from .startup import StartupError, load_map_file, load_model_file, make_predictor
from .triggered_cycles import TriggeredCycles

NODE_NAME = "tgn_node"
# s of cycle stamps with ``ego_id`` set and no ego in the graph before the node warns
EGO_MISSING_S = 5.0
EGO_WARN_THROTTLE_S = 30.0


class TgnNode(InputCallbacks, RuntimeParameters, TriggeredCycles, Node):
    """The prediction node.  ``kwargs`` go to ``rclpy.node.Node`` (``context``,
    ``parameter_overrides``, ``cli_args``, ``namespace``, ...).

    ``start_timer=False`` creates the cycle timer cancelled (replay drives ``run_cycle``, or
    ``run_triggered_cycle`` with ``cycle_trigger: objects``).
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
        # the --params-file / -p / parameter_overrides values (an rclpy internal, no public
        # accessor): an integer given for a float parameter (rate_hz:=5) is turned into a float
        overrides = parameter_overrides(self)
        overrides.update({q.name: q for q in self._coerce_parameters(list(overrides.values()))})
        # MODEL_PARAMS are declared once the model is loaded, with its values as their defaults
        self._declare([p for p in PARAMS if p.name not in MODEL_PARAMS], {})
        self.params = {p.name: self.get_parameter(p.name).value for p in PARAMS if p.name not in MODEL_PARAMS}
        self.unknown_parameters = sorted(n for n in overrides if not self.has_parameter(n)
                                         and n not in MODEL_PARAMS and not n.startswith("qos_overrides."))
        if self.unknown_parameters:
            self.get_logger().warning(f"unknown parameters ignored: {', '.join(self.unknown_parameters)} "
                                      f"(known: {', '.join(p.name for p in PARAMS)})")
        bad_choice = invalid_choice(self.params)
        if bad_choice:
            raise StartupError(bad_choice)
        prm = self.params
        self.fixed_frame = str(prm["fixed_frame"])
        if not self.fixed_frame:
            raise StartupError("parameter 'fixed_frame' must not be empty")
        self.period = 1.0 / float(prm["rate_hz"])
        self.serialize_outputs = bool(prm["serialize_outputs"])
        self.max_objects_per_message = int(prm["max_objects_per_message"])
        self.objects_coalesce = bool(prm["objects_coalesce"])
        self.objects_backlog_window = float(prm["objects_backlog_window"])
        self.max_stamp_skew = float(prm["max_stamp_skew"])
        self.cycle_budget = float(prm["cycle_budget"])
        self._actor_cap: Optional[int] = None  # lowered by cycle_budget; None = max_actors

        model_path = prm["model_path"] or package_data_path(DEFAULT_MODEL)
        map_path = prm["map_path"] or package_data_path(DEFAULT_MAP)
        self.model_path, self.map_path = model_path, map_path
        self.map_load = load_map_file(map_path, self.fixed_frame, prm)  # how: converted, cached, timed
        self.map = self.map_load.map
        if self.map_load.note:
            self.get_logger().info(self.map_load.note)
        model, backend_note = load_model_file(model_path, prm)
        model_values = model_parameters(model.pipeline_config)
        self._declare([p for p in PARAMS if p.name in MODEL_PARAMS], model_values)
        prm.update({name: self.get_parameter(name).value for name in MODEL_PARAMS})
        self.predictor = make_predictor(model, backend_note, self.map, prm, model_values, self.fixed_frame)
        self.predictor.load_map_based()  # the map's lane graph now, not in the first cycle that needs it
        overridden, from_model = model_config_log(prm, model_values, set(overrides))
        for line in overridden:
            self.get_logger().warning(line)
        if from_model:
            self.get_logger().info(from_model)
        self.config = self.predictor.config
        self.element_positions = {int(e.id): (float(e.position[0]), float(e.position[1])) for e in self.map.elements}
        self.light_ids = set(self.map.light_ids())
        self.predictor.configure(self.config, input_bounds(self.map, prm))

        self._lock = threading.Lock()        # input buffers and counters
        self._cycle_lock = threading.Lock()  # one cycle at a time; stop() waits on it
        self._stopping = False
        self._counts: Counter = Counter()    # decode drops, messages, cycles (cumulative)
        self._last_stamp: Optional[float] = None
        self._prev_counters: Dict[str, int] = {}  # counters at the previous cycle (per-cycle deltas)
        self._skew: Dict[str, float] = {}         # input kind -> largest |stamp skew| since the last cycle
        self.cycle_listeners: List[Callable[[CycleResult], None]] = []
        self.last_result: Optional[CycleResult] = None
        self._objects: Dict[str, tuple] = {}  # track id -> (stamp, latest TrackedObject / observation)
        self._ego_watch: Optional[tuple] = None  # (ego id, stamp since which it is missing or was last seen)

        reliability = (ReliabilityPolicy.RELIABLE if prm["qos_reliability"] == "reliable"
                       else ReliabilityPolicy.BEST_EFFORT)
        in_qos = QoSProfile(depth=int(prm["qos_depth"]), history=HistoryPolicy.KEEP_LAST, reliability=reliability)
        durability = (DurabilityPolicy.TRANSIENT_LOCAL if prm["output_durability"] == "transient_local"
                      else DurabilityPolicy.VOLATILE)
        out_qos = QoSProfile(depth=int(prm["output_qos_depth"]), history=HistoryPolicy.KEEP_LAST,
                             reliability=ReliabilityPolicy.RELIABLE, durability=durability)
        self._input_group = MutuallyExclusiveCallbackGroup()
        self._cycle_group = MutuallyExclusiveCallbackGroup()
        self.objects_type = str(prm["objects_type"])
        objects_cls = OBJECT_MESSAGE_TYPES[self.objects_type]
        # MarkerArray inputs arrive as CDR bytes: the entry count is read before deserializing, so
        # an oversized message costs no Python objects (10,000 markers: ~0.9 s to deserialize);
        # Autoware objects arrive as CDR bytes too (decode_tracked_objects_cdr: several times faster
        # than rclpy's conversion of a whole TrackedObjects into message objects)
        if objects_cls is MarkerArray:
            objects_cb, raw_objects = self._on_objects_raw, True
        elif self.objects_type == "autoware":
            objects_cb, raw_objects = self._on_autoware_raw, True
        else:
            objects_cb, raw_objects = self.on_objects, False
        self.objects_sub = self._input_subscription(objects_cls, "~/input/objects", objects_cb, in_qos,
                                                    raw=raw_objects)
        self.lights_type = str(prm["lights_type"])
        lights_cls = LIGHT_MESSAGE_TYPES[self.lights_type]
        self.lights_sub = self._input_subscription(
            lights_cls, "~/input/traffic_lights",
            self._on_lights_raw if lights_cls is MarkerArray else self.on_traffic_lights, in_qos,
            raw=lights_cls is MarkerArray)
        self.ego_sub = self._input_subscription(Odometry, "~/input/ego_odometry", self.on_ego_odometry, in_qos)
        pub_events = PublisherEventCallbacks(incompatible_qos=self._on_output_incompatible_qos)
        self.pub_trajectories = self.create_publisher(MultiDOFJointTrajectory, "~/output/trajectories", out_qos,
                                                      event_callbacks=pub_events)
        self.pub_interactions = self.create_publisher(DiagnosticArray, "~/output/interactions", out_qos,
                                                      event_callbacks=pub_events)
        self.pub_lights = self.create_publisher(DiagnosticArray, "~/output/traffic_lights", out_qos,
                                                event_callbacks=pub_events)
        self.pub_markers = self.create_publisher(MarkerArray, "~/output/markers", out_qos,
                                                 event_callbacks=pub_events)
        self.pub_objects = self.create_publisher(PredictedObjects, "~/output/objects", out_qos,
                                                 event_callbacks=pub_events)
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10,
                                                     event_callbacks=pub_events)
        # cycle_trigger objects: the timer is the one-shot of a deferred start (TriggeredCycles)
        self.timer = self.create_timer(self.period, self._on_timer, callback_group=self._cycle_group,
                                       autostart=start_timer and prm["cycle_trigger"] == "timer")
        self._setup_trigger(start_timer)
        self.add_pre_set_parameters_callback(self._coerce_parameters)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(
            f"model {self.predictor.model.path} ({self.predictor.backend_note}; on {self.predictor.device}), map {map_path} "
            f"({len(self.map.lanes)} lanes, {len(self.map.elements)} elements), fixed frame {self.fixed_frame!r}, "
            f"{prm['rate_hz']} Hz ({self.cycle_trigger} trigger), objects as {self.objects_type}, "
            f"map encoder {self.predictor.map_encoder_precision}, driving side {self.predictor.driving_side_note}, "
            f"constant-velocity blend {self.predictor.cv_blend.describe() if self.predictor.cv_blend else 'off'}, "
            f"inputs {prm['qos_reliability']} "
            f"depth {prm['qos_depth']}, outputs reliable {prm['output_durability']} depth {prm['output_qos_depth']}")

    def _declare(self, specs, defaults: Dict[str, object]) -> None:
        """Declare the parameters ``specs`` (``ParamSpec``) with their descriptors; ``defaults``:
        name -> the default to declare instead of ``ParamSpec.default``.  A given value of the
        wrong type or out of range raises ``StartupError``."""
        for p in specs:
            try:
                self.declare_parameter(p.name, defaults.get(p.name, p.default),
                                       parameter_descriptor(p, read_only=p.name not in RUNTIME_PARAMS))
            except (ParameterException, InvalidParameterTypeException, InvalidParameterValueException) as exc:
                raise StartupError(f"parameter {p.name!r}: {exc}") from None

    # ------------------------------------------------------------------ cycle
    def _on_timer(self) -> None:
        if self._trigger is None:
            self.run_cycle()
        else:
            self._on_cycle_wake()

    def counters(self) -> Dict[str, int]:
        """Cumulative counts: decode drops, pipeline drops/stale, messages, cycles, errors."""
        with self._lock:
            return self._counters_locked()

    def _counters_locked(self) -> Dict[str, int]:
        c = Counter(self._counts)
        c.update(self.predictor.counters)
        return dict(sorted(c.items()))

    def _reset_pipeline_locked(self, stamp: float) -> None:
        """The clock went backwards (bag loop / restart): start from empty buffers."""
        self.predictor.reset()
        self._counts["clock_jumps_back"] += 1
        self._objects.clear()
        self._ego_watch = None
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

    def run_cycle(self, stamp: Optional[float] = None, *, stamp_ns: Optional[int] = None,
                  triggered: bool = False) -> CycleResult:
        """One prediction cycle at ``stamp`` s or exactly ``stamp_ns`` (default: the node clock
        now); publishes everything.  ``triggered``: an input-triggered cycle (``cycle_trigger:
        objects``), which takes the stamp of an objects message added before it reads the buffers.

        Never raises: an exception is logged, counted (``cycle_errors``) and reported in
        ``/diagnostics`` with level ERROR.  After ``stop()`` it returns at once (nothing published).
        """
        with self._cycle_lock:
            if self._stopping:
                return CycleResult(stamp=float("nan"), stamp_ns=-1, predictions=None, level=LEVEL_ERROR,
                                   error="node stopped")
            return self._run_cycle(stamp, stamp_ns, triggered)

    def _run_cycle(self, stamp: Optional[float], stamp_ns: Optional[int], triggered: bool) -> CycleResult:
        t0 = time.perf_counter()
        if stamp_ns is not None:
            stamp = ns_to_seconds(stamp_ns)
        elif stamp is None:
            stamp_ns = int(self.get_clock().now().nanoseconds)
            stamp = ns_to_seconds(stamp_ns)
        else:
            stamp_ns = int(round(stamp * 1e9))
        result = CycleResult(stamp=stamp, stamp_ns=stamp_ns, predictions=None)
        timings: Dict[str, float] = {}
        try:
            with self._lock:
                newer = self.newer_input_stamp() if triggered else None
                if newer is not None:  # an objects message added since the cycle started
                    stamp_ns, stamp = newer, ns_to_seconds(newer)
                    result.stamp, result.stamp_ns = stamp, stamp_ns
                if self._last_stamp is not None and stamp < self._last_stamp - 1e-9:
                    self._reset_pipeline_locked(stamp)
                self._last_stamp = stamp
                # the input buffers are read only here; inputs keep arriving while the model runs
                batch, _ = self.predictor.build(stamp)
                result.graph_dropped = {k: int(v) for k, v in batch.meta.get("dropped", {}).items()}
                result.elements = int(batch.meta.get("num_elements", 0))
                ego_missing = self._watch_ego_locked(stamp, bool(batch.meta.get("ego_found")))
                if ego_missing:
                    result.warnings.append(ego_missing)
                objects = live_objects(self._objects, stamp, float(self.params["max_track_age"]),
                                       self.predictor.track_ids)
            cycle = self.predictor.predict(batch, stamp)
            pred = cycle.predictions
            if cycle.counts:
                with self._lock:
                    self._counts.update(cycle.counts)
            if cycle.non_finite:
                result.warnings.append(non_finite_warning(cycle.non_finite))
            timings.update(pred.timings)
            # each output published as soon as it is encoded (node_io.OUTPUT_ORDER: paths first)
            encoded = encode_outputs(pred, objects, self.element_positions, self.serialize_outputs,
                                     ego_id=self.predictor.ego_id)
            timings["encode"] = timings["publish"] = 0.0
            for pub in (self.pub_trajectories, self.pub_objects, self.pub_interactions, self.pub_lights,
                        self.pub_markers):
                t1 = time.perf_counter()
                msg = next(encoded)
                t2 = time.perf_counter()
                pub.publish(msg)
                timings["encode"] += t2 - t1
                timings["publish"] += time.perf_counter() - t2
                result.messages[pub.topic_name] = msg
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
        capped = self._adapt_actor_cap(total, len(result.predictions.actor_ids) if result.predictions else 0)
        if capped:
            result.warnings.append(capped)
        self._publish_diagnostics(result, timings, total)
        self.last_result = result
        for listener in list(self.cycle_listeners):
            try:
                listener(result)
            except Exception as exc:
                self.get_logger().error(f"cycle listener failed: {exc!r}", throttle_duration_sec=WARN_THROTTLE_S)
        return result

    def _watch_ego_locked(self, stamp: float, found: bool) -> Optional[str]:
        """With ``ego_id`` set: count a cycle whose graph holds no ego (``ego.not_in_graph``) and,
        once it has been missing for ``EGO_MISSING_S`` s of cycle stamps (since start-up, since
        ``ego_id`` changed or since it was last seen), log a throttled WARN and return the
        ``/diagnostics`` line.  Called with ``_lock`` held."""
        ego = self.predictor.ego_id
        if ego is None:
            self._ego_watch = None
            return None
        if found or self._ego_watch is None or self._ego_watch[0] != ego or stamp < self._ego_watch[1]:
            self._ego_watch = (ego, stamp)
        if found:
            return None
        self._counts["ego.not_in_graph"] += 1
        missing = stamp - self._ego_watch[1]
        if missing < EGO_MISSING_S:
            return None
        line = (f"ego_id {ego!r} not in the graph for {missing:.1f} s: no ego_radius filter, the ego is not "
                f"predicted (publish its odometry on {self.ego_sub.topic_name}, or name a track of "
                f"{self.objects_sub.topic_name})")
        self.get_logger().warning(line, throttle_duration_sec=EGO_WARN_THROTTLE_S)
        return line

    def _publish_diagnostics(self, result: CycleResult, timings: Dict[str, float], total: float) -> None:
        try:
            with self._lock:
                self._counts["cycles"] += 1
                if total > self.period:
                    self._counts["cycle_overruns"] += 1
                counters = self._counters_locked()
                skew, self._skew = self._skew, {}
            delta = {k: v - self._prev_counters.get(k, 0) for k, v in counters.items()}
            self._prev_counters = counters
            values = cycle_values(result, timings, counters, skew, self.period)
            result.warnings.extend(input_warnings(result.predictions, delta, skew, self.max_stamp_skew))
            level, message = cycle_status(result, values, total, self.period)
            msg = encode_diagnostics(f"{self.get_name()}: prediction", level, message, values, result.stamp)
            msg.header.frame_id = self.fixed_frame
            self.pub_diagnostics.publish(msg)
            result.messages[self.pub_diagnostics.topic_name] = msg
        except Exception as exc:
            self.get_logger().error(f"diagnostics failed: {exc!r}", throttle_duration_sec=WARN_THROTTLE_S)
