"""The input side of ``TgnNode``: its subscriptions, their callbacks and the QoS events.

``InputCallbacks`` is a mixin of ``tgn_ros.ros.prediction_node.TgnNode`` (an ``rclpy`` node);
it uses the attributes ``TgnNode._setup`` creates (``params``, ``predictor``, ``_lock``,
``_counts``, ``_skew``, ``_objects``, ``objects_type``, ``lights_type``, ``light_ids``,
``fixed_frame``, ``max_objects_per_message``, ``objects_coalesce``, ``objects_backlog_window``,
``max_stamp_skew``, ``_input_group``, ``objects_sub``, ``ego_sub``) and
``TriggeredCycles.offer_objects_stamp``.

Inputs are decoded by ``msg_adapters`` (through ``tgn_ros.ros.node_io``) into the ``Predictor``'s
buffers under ``_lock``, with the node clock at receipt: stamps more than ``max_stamp_skew``
ahead of it are dropped (``objects.future_stamp``, ``lights.future_stamp``), and only the
objects the history buffer accepted are remembered for ``~/output/objects``.  MarkerArray
inputs arrive as CDR bytes: their entry count is read before they are decoded, so a message with
more than ``max_objects_per_message`` entries is rejected whole
(``<kind>.message_too_large``); they are then decoded from the bytes
(``msg_adapters.marker_cdr``).

Load shedding: objects messages that arrive as CDR bytes (MarkerArray, Autoware TrackedObjects)
are thinned out when the node falls behind. When the callback of one runs while newer ones
already wait in the subscription's queue, those are taken at once (cheap: bytes, not
deserialized, their header stamps read from the bytes). By default the messages stamped more than
``objects_backlog_window`` before the newest waiting one are skipped (``objects.stale``); the
rest, from the same moment (several publishers on the topic), are decoded in order. With
``objects_coalesce`` (for one publisher of snapshots of every track) only the newest is decoded
(``objects.coalesced``). Skipped messages count in ``objects.messages`` too. A skipped message's
DELETE markers are not applied (those tracks end by ``max_track_age``, as after a message lost on
a best-effort link). When the node keeps up the queue holds nothing newer and every message is
decoded. Odometry inputs (one message per object) are never skipped. With ``cycle_trigger:
objects`` every decoded objects message is offered to the cycle trigger
(``tgn_ros.ros.triggered_cycles``) with its stamp.

The ego vehicle's odometry (``~/input/ego_odometry``) is the track ``ego_id``: an actor of the
graph like any other, counted as ``ego.*``; it starts no cycle.

The inputs' incompatible-QoS, wrong-type and lost-message events and the outputs'
incompatible-QoS events are counted (``qos.*``) and logged.  An exception in a callback is
counted (``<kind>.input_errors``) and logged; it never stops the node.
"""
from __future__ import annotations

from typing import List, Optional

from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.qos import QoSProfile, qos_policy_name_from_kind

from msg_adapters.autoware_outputs import remember_objects
from msg_adapters.objects import cdr_objects_stamp_ns, marker_array_length, object_count
from msg_adapters.stamps import ns_to_seconds

from .node_io import decode_ego_odometry, decode_lights, decode_objects, decode_warnings, stamp_lag, trigger_stamp_ns
from .rclpy_compat import take_serialized

WARN_THROTTLE_S = 5.0
# more messages lost in one DDS event than a 20 Hz input sends in 13 hours: not a count but an
# artefact.  When a fragmented BEST_EFFORT sample is lost between processes, Fast DDS reports the
# loss twice: once with a count of 1, once with INT32_MAX.
MAX_LOST_PER_EVENT = 1_000_000


def lost_messages(change) -> Optional[int]:
    """Messages lost by one lost-message event whose ``total_count_change`` is ``change``; None
    for an implausible count (not an integer, < 1 or > ``MAX_LOST_PER_EVENT``)."""
    try:
        n = int(change)
    except (TypeError, ValueError):
        return None
    return n if 1 <= n <= MAX_LOST_PER_EVENT else None


class InputCallbacks:
    """Subscription creation and callbacks of ``TgnNode`` (module docstring)."""

    def _input_subscription(self, msg_type, topic: str, callback, qos: QoSProfile, raw: bool = False):
        """An input subscription whose incompatible-QoS / wrong-type / lost-message events are
        counted (``qos.*`` in /diagnostics) and logged."""
        def cb(kind):
            return lambda info: self._on_input_qos_event(topic, kind, info)

        kwargs = dict(incompatible_qos=cb("incompatible_qos"), incompatible_type=cb("incompatible_type"))
        try:
            events = SubscriptionEventCallbacks(message_lost=cb("messages_lost"), **kwargs)
            return self.create_subscription(msg_type, topic, callback, qos, callback_group=self._input_group,
                                            event_callbacks=events, raw=raw)
        except UnsupportedEventTypeError:  # the RMW does not report lost messages
            events = SubscriptionEventCallbacks(**kwargs)
            return self.create_subscription(msg_type, topic, callback, qos, callback_group=self._input_group,
                                            event_callbacks=events, raw=raw)

    def _on_input_qos_event(self, topic: str, kind: str, info) -> None:
        name = topic.rsplit("/", 1)[-1]
        if kind == "messages_lost":
            reported = getattr(info, "total_count_change", 1)
            n = lost_messages(reported)
            key = f"qos.{name}.messages_lost"
            with self._lock:
                if n is None:  # counted apart: Fast DDS sends it beside a plausible report of the loss
                    self._counts[f"qos.{name}.messages_lost_implausible_reports"] += 1
                else:
                    self._counts[key] += n
                total = self._counts[key]
            what = f"{n} messages" if n is not None else f"messages (DDS reported a count of {reported})"
            hint = (" (a large message over BEST_EFFORT is lost whole when one fragment is; qos_reliability: "
                    "reliable has them resent)" if self.params["qos_reliability"] == "best_effort" else "")
            self.get_logger().warning(f"{topic}: {what} lost in DDS (total {total}){hint}",
                                      throttle_duration_sec=WARN_THROTTLE_S)
            return
        with self._lock:
            self._counts[f"qos.{name}.{kind}"] += 1
        if kind == "incompatible_qos":
            policy = qos_policy_name_from_kind(info.last_policy_kind)
            self.get_logger().warning(
                f"{topic}: a publisher offers QoS incompatible with this subscription ({policy}); nothing from it "
                f"is received (inputs subscribe {self.params['qos_reliability']}, volatile)")
        else:
            self.get_logger().warning(f"{topic}: a publisher of another message type was found; nothing from it "
                                      "is received")

    def _on_output_incompatible_qos(self, info) -> None:
        with self._lock:
            self._counts["qos.output.incompatible_subscribers"] += 1
        policy = qos_policy_name_from_kind(info.last_policy_kind)
        hint = (" (set output_durability: transient_local for TRANSIENT_LOCAL subscribers)"
                if policy == "DURABILITY" else "")
        self.get_logger().warning(f"an output subscriber requests QoS this node does not offer ({policy}); it "
                                  f"receives nothing{hint}")


    # ------------------------------------------------------------------ inputs
    def now_sec(self) -> float:
        return ns_to_seconds(self.get_clock().now().nanoseconds)

    def _count_decode(self, kind: str, res) -> None:
        for reason, n in res.drops.items():
            self._counts[f"{kind}.decode.{reason}"] += n

    def _log_decode(self, kind: str, res) -> None:
        """Throttled warnings for one decoded message (wrong frames separately from the rest)."""
        for line in decode_warnings(kind, res, self.fixed_frame):
            self.get_logger().warning(line, throttle_duration_sec=WARN_THROTTLE_S)

    def _reject_large(self, kind: str, n: int) -> bool:
        """Count and log a message with more entries than allowed (True: rejected): objects
        ``max_objects_per_message``; lights that or twice the map's light count, if more."""
        limit = self.max_objects_per_message
        if kind == "lights":
            limit = max(limit, 2 * len(self.light_ids))
        if n <= limit:
            return False
        with self._lock:
            self._counts[f"{kind}.messages"] += 1
            self._counts[f"{kind}.message_too_large"] += 1
        self.get_logger().warning(f"{kind}: message with {n} entries rejected whole (more than {limit}, "
                                  "max_objects_per_message)", throttle_duration_sec=WARN_THROTTLE_S)
        return True

    def _note_skew(self, kind: str, now: float, res) -> None:
        """Skew of one message: node clock - its newest stamp (s; > 0: the input lags, < 0: it
        leads).  The largest |skew| since the last cycle goes into its diagnostics; messages beyond
        ``max_stamp_skew`` are counted as ``<kind>.stamp_skew``."""
        self._note_lag(kind, stamp_lag(now, res))

    def _note_lag(self, kind: str, lag: Optional[float]) -> None:
        if lag is None:
            return
        with self._lock:
            prev = self._skew.get(kind)
            if prev is None or abs(lag) > abs(prev):
                self._skew[kind] = lag
            if abs(lag) > self.max_stamp_skew:
                self._counts[f"{kind}.stamp_skew"] += 1

    def _queued_objects(self, data: bytes) -> List[bytes]:
        """The objects messages (CDR bytes) to decode now: ``data`` and those already waiting behind
        it in the subscription's queue, taken at once as bytes. With ``objects_coalesce`` only the
        newest (the others counted as ``objects.coalesced``); else those stamped no more than
        ``objects_backlog_window`` before the newest waiting one (the older ones, stale behind a
        backlog, counted as ``objects.stale``), so messages of several publishers from the same
        moment are all decoded; a stale one's stamp skew is noted as a decoded one's
        (``objects.stamp_skew``, the WARN diagnostic). Skipped messages count in
        ``objects.messages`` too. Runs in the input callback group, so no other take interleaves."""
        window_ns = int(self.objects_backlog_window * 1e9)
        if not self.objects_coalesce and window_ns <= 0:
            return [data]
        msgs = [data]
        sub = self.objects_sub
        while True:
            got = take_serialized(sub)
            if got is None:
                break
            msgs.append(got)
        if len(msgs) == 1:
            return msgs
        if self.objects_coalesce:
            keep, reason = msgs[-1:], "coalesced"
        else:
            stamps = [self._raw_objects_stamp_ns(m) for m in msgs]
            newest = max((t for t in stamps if t is not None), default=None)
            now_ns = int(self.get_clock().now().nanoseconds)
            keep, reason = [], "stale"
            for m, t in zip(msgs, stamps):
                if t is None or newest - t <= window_ns:
                    keep.append(m)
                else:  # stale: its clock skew counts as a decoded one's would
                    self._note_lag("objects", (now_ns - t) / 1e9)
        skipped = len(msgs) - len(keep)
        if skipped:
            with self._lock:
                self._counts["objects.messages"] += skipped
                self._counts[f"objects.{reason}"] += skipped
        return keep

    def _raw_objects_stamp_ns(self, data: bytes) -> Optional[int]:
        """Header stamp of raw objects bytes (None: empty or unreadable; such a message is kept
        and its decode reports what is wrong)."""
        try:
            return cdr_objects_stamp_ns(data, autoware=self.objects_type == "autoware")
        except ValueError:
            return None

    def _take_objects(self, data: bytes) -> List[bytes]:
        try:
            return self._queued_objects(data)
        except Exception as exc:
            self._input_error("objects", exc)
            return [data]

    def _on_autoware_raw(self, data: bytes) -> None:
        """Raw (CDR) subscription callback of an Autoware TrackedObjects ``~/input/objects``."""
        for item in self._take_objects(data):
            self.on_objects(item)

    def _size_ok(self, kind: str, data: bytes) -> bool:
        """False (counted and logged) for MarkerArray bytes with too many entries or not CDR."""
        try:
            return not self._reject_large(kind, marker_array_length(data))
        except Exception as exc:
            self._input_error(kind, exc)
            return False

    def _on_objects_raw(self, data: bytes) -> None:
        """Raw (CDR) subscription callback of a MarkerArray ``~/input/objects`` (decoded from the
        bytes, ``msg_adapters.marker_cdr``)."""
        for item in self._take_objects(data):
            if self._size_ok("objects", item):
                self.on_objects(item)

    def _on_lights_raw(self, data: bytes) -> None:
        """Raw (CDR) subscription callback of a MarkerArray ``~/input/traffic_lights`` (decoded
        from the bytes)."""
        if self._size_ok("lights", data):
            self.on_traffic_lights(data)

    def on_objects(self, msg) -> None:
        """Subscription callback of ``~/input/objects`` (MarkerArray, Odometry, TrackedObjects, or the CDR
        bytes of a MarkerArray or TrackedObjects)."""
        try:
            if not isinstance(msg, bytes) and self._reject_large("objects", object_count(msg)):
                return
            now_ns = int(self.get_clock().now().nanoseconds)
            now = ns_to_seconds(now_ns)
            res = decode_objects(msg, self.objects_type, self.fixed_frame, now)
            if self.objects_type == "autoware" and self._reject_large("objects", len(res.items)):
                return
            self._note_skew("objects", now, res)
            with self._lock:
                self._counts["objects.messages"] += 1
                self._counts["objects.observations"] += len(res.observations)
                self._count_decode("objects", res)
                # only what the history buffer accepted reaches an output (PredictedObjects)
                accepted = self.predictor.admit_objects(res.items, now, self.max_stamp_skew)
                remember_objects(self._objects, accepted, getattr(res, "tracked", {}), self.predictor.max_tracks)
                # under _lock: whoever reads the message counter sees the cycle it asked for
                self.offer_objects_stamp(trigger_stamp_ns(res, now_ns), now_ns)
            self._log_decode("objects", res)
        except Exception as exc:  # never let one message kill the node
            self._input_error("objects", exc)

    def on_traffic_lights(self, msg) -> None:
        """Subscription callback of ``~/input/traffic_lights`` (MarkerArray, its CDR bytes or
        TrafficLightGroupArray)."""
        try:
            if not isinstance(msg, bytes) and self._reject_large("lights", object_count(msg)):
                return
            now = self.now_sec()
            res = decode_lights(msg, self.lights_type, self.light_ids, float(self.params["light_min_confidence"]),
                                now)
            self._note_skew("lights", now, res)
            with self._lock:
                self._counts["lights.messages"] += 1
                self._count_decode("lights", res)
                self.predictor.add_lights(res.lights, now, self.max_stamp_skew)
            self._log_decode("lights", res)
        except Exception as exc:
            self._input_error("lights", exc)

    def on_ego_odometry(self, msg) -> None:
        """Subscription callback of ``~/input/ego_odometry`` (the ego vehicle's nav_msgs/Odometry,
        Autoware's ``/localization/kinematic_state``): an observation of the track ``ego_id``,
        which makes the ego an actor of the graph, as in training, and the centre of the
        ``ego_radius`` filter.  With ``ego_id`` empty the message is dropped (``ego.no_ego_id``,
        throttled warning); the history buffer checks it as an object (a stamp more than
        ``max_stamp_skew`` ahead of the node clock: ``objects.future_stamp``).  Counted as
        ``ego.*``; it starts no cycle and is not a tracked object of the predicted-objects output."""
        try:
            ego_id = str(self.params["ego_id"])
            if not ego_id:
                with self._lock:
                    self._counts["ego.messages"] += 1
                    self._counts["ego.no_ego_id"] += 1
                self.get_logger().warning(f"{self.ego_sub.topic_name}: ego odometry dropped: ego_id is empty (set "
                                          "ego_id to the track id the ego vehicle gets)",
                                          throttle_duration_sec=WARN_THROTTLE_S)
                return
            now = self.now_sec()
            res = decode_ego_odometry(msg, ego_id, self.fixed_frame, now)
            self._note_skew("ego", now, res)
            with self._lock:
                self._counts["ego.messages"] += 1
                self._counts["ego.observations"] += len(res.observations)
                self._count_decode("ego", res)
                self.predictor.add_objects(res.items, now, self.max_stamp_skew)
            self._log_decode("ego", res)
        except Exception as exc:  # never let one message kill the node
            self._input_error("ego", exc)

    def _input_error(self, kind: str, exc: Exception) -> None:
        with self._lock:
            self._counts[f"{kind}.input_errors"] += 1
        self.get_logger().error(f"{kind}: message could not be processed: {exc!r}",
                                throttle_duration_sec=WARN_THROTTLE_S)
