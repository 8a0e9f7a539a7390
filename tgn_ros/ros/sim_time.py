"""``SimTimeSession``: the prediction node on simulated time, in a private rclpy context
(``tgn replay``, the benchmarks, tests)."""
from __future__ import annotations

import os
import threading
import time
from typing import Dict, List, Optional

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from msg_adapters.node_types import Clock
from msg_adapters.stamps import ns_to_time

from .cycle_report import CycleResult
from .executor import GatedEventsExecutor
from .prediction_node import NODE_NAME, TgnNode


class SimTimeSession:
    """A ``TgnNode`` in a private rclpy context on simulated time (``tgn replay``, tests).

    ``parameters``: node parameter overrides (``use_sim_time`` is forced True); the context reads
    no command-line arguments (no ``--ros-args`` of the process).  ``isolated``:
    the context is created with ``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`` (restored right after
    ``rclpy.init``), so nothing outside this process is discovered: no foreign ``/clock`` or
    inputs can leak in, nothing leaks out.  ``timer``: start the node's cycle timer (realtime
    replay) or leave it cancelled (deterministic replay calls ``cycle``).

    Deterministic use: ``set_clock(t_ns)`` publishes ``rosgraph_msgs/Clock`` on ``/clock`` and
    spins until the node clock reads exactly ``t_ns``; ``feed(topic, msg)`` calls the node's
    subscription callback of that topic (the same code the DDS subscription runs); ``cycle()``
    runs one cycle at the node clock (``cycle_trigger: objects``: the input-triggered cycle that
    is due, at its input's stamp, when ``cycle_due_ns()`` is not None).  Realtime use:
    ``spin_in_background()``, then ``publish_clock`` / ``publish_input`` go over DDS and the
    node's timer fires on the sim clock (``objects``: the node schedules its cycles itself).
    """

    def __init__(self, parameters: Optional[Dict[str, object]] = None, *, isolated: bool = True,
                 timer: bool = False, domain_id: Optional[int] = None, node_name: str = NODE_NAME):
        self.context = Context()
        key = "ROS_AUTOMATIC_DISCOVERY_RANGE"
        old = os.environ.get(key)
        if isolated:
            os.environ[key] = "OFF"
        try:
            # args=[]: not the process's command line (rcl would read ``FROM:=TO`` arguments of
            # ``tgn replay --remap`` as remappings of its own)
            rclpy.init(args=[], context=self.context, domain_id=domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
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
            subs = (self.node.objects_sub, self.node.lights_sub, self.node.ego_sub)
            self._callbacks = {self.node.objects_sub.topic_name: self.node.on_objects,
                               self.node.lights_sub.topic_name: self.node.on_traffic_lights,
                               self.node.ego_sub.topic_name: self.node.on_ego_odometry}
            # the subscriptions that take CDR bytes, with their own callbacks (size check, backlog)
            self._raw_callbacks = {sub.topic_name: sub.callback for sub in subs if sub.raw}
            self._types = {sub.topic_name: sub.msg_type for sub in subs}
            self.executor = (GatedEventsExecutor(num_threads=2, context=self.context) if timer
                             else SingleThreadedExecutor(context=self.context))
            self.executor.add_node(self.node)
            self.executor.add_node(self.helper)
        except BaseException:
            self.close()
            raise

    @property
    def input_topics(self) -> Dict[str, type]:
        """Resolved input topic -> message class the node expects there (objects, traffic lights,
        ego odometry)."""
        return dict(self._types)

    def now_ns(self) -> int:
        return int(self.node.get_clock().now().nanoseconds)

    def set_clock(self, t_ns: int, timeout: float = 5.0) -> None:
        """Publish ``/clock`` = ``t_ns`` and spin until the node clock reads it (RuntimeError on timeout)."""
        msg = Clock(clock=ns_to_time(int(t_ns)))
        deadline = time.monotonic() + timeout
        while self.now_ns() != int(t_ns):
            if time.monotonic() > deadline:
                raise RuntimeError(f"node clock did not reach {t_ns} ns within {timeout} s (reads {self.now_ns()})")
            self.clock_pub.publish(msg)
            self.executor.spin_once(timeout_sec=0.01)

    @property
    def raw_topics(self) -> List[str]:
        """The input topics whose subscriptions take CDR bytes (the live node decodes those from
        the bytes; ``feed`` them bytes to take the same path)."""
        return sorted(self._raw_callbacks)

    def feed(self, topic: str, msg) -> None:
        """Hand ``msg`` to the node's subscription callback of ``topic`` (KeyError if not an
        input): CDR bytes to a ``raw_topics`` subscription's own callback, as DDS would, a message
        object to the node's message callback."""
        if isinstance(msg, (bytes, bytearray)) and topic in self._raw_callbacks:
            self._raw_callbacks[topic](bytes(msg))
            return
        self._callbacks[topic](msg)

    @property
    def cycle_trigger(self) -> str:
        return self.node.cycle_trigger

    def cycle_due_ns(self) -> Optional[int]:
        """``cycle_trigger: objects``: the node-clock time (ns) the next cycle is due at (the
        rule of ``tgn_ros.ros.cycle_trigger``), None when none is; ``timer``: always None."""
        return self.node.cycle_due_ns

    def cycle(self) -> Optional[CycleResult]:
        """One cycle: ``timer``: at the node clock; ``objects``: the due input-triggered cycle at
        its stamp (None when none was due)."""
        if self.node.cycle_trigger == "objects":
            return self.node.run_triggered_cycle()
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
        self.clock_pub.publish(Clock(clock=ns_to_time(int(t_ns))))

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
