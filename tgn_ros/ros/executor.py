"""``GatedEventsExecutor``: rclpy's ``MultiThreadedExecutor`` without its busy wait under Fast DDS.

With ``rmw_fastrtps_cpp`` (the Jazzy default), a subscription's QoS event handlers (incompatible
QoS, incompatible type, lost messages: rclpy adds the first two to every subscription) wake the
executor's wait set as soon as the subscription's reader holds unread data, yet are not reported
ready. ``MultiThreadedExecutor`` leaves a subscription out of the wait set while its handler is
queued for the thread pool, but keeps that subscription's events in it: from the moment a message
arrives until a pool thread starts its callback, every wait returns at once and the executor
rebuilds the wait set in a loop. While both pool threads are busy (a cycle in one, an input message
in the other, ``/clock`` arriving at 100 Hz under simulated time) that loop holds a core and the
interpreter lock, the pool threads slow down, and the loop lasts longer still: cycles took seconds
and tracks expired on an idle two-core machine (``tgn bench-input-limit``,
``results/bench_input_limit.md``).

``GatedEventsExecutor`` leaves a subscription's events out of the wait set for as long as the
subscription itself is left out for a queued handler. Events wait at most until that callback
starts; everything else is rclpy's executor unchanged. Whether a handler is queued is an rclpy
internal (``tgn_ros.ros.rclpy_compat.handler_queued``; without it the events are not gated).
"""
from __future__ import annotations

from typing import Dict, Optional

from rclpy.event_handler import EventHandler
from rclpy.executors import MultiThreadedExecutor

from .rclpy_compat import handler_queued


class GatedEventsExecutor(MultiThreadedExecutor):
    """``MultiThreadedExecutor`` whose subscription events wait while the subscription's handler
    is queued (module docstring)."""

    def __init__(self, num_threads: Optional[int] = None, *, context=None) -> None:
        # rclpy's Executor.__del__ reads _sigint_gc, which its __init__ sets last: an executor
        # whose construction fails (a context shut down by SIGINT) is then collected quietly
        self._sigint_gc = None
        super().__init__(num_threads, context=context)
        self._event_owner: Dict[EventHandler, Optional[object]] = {}

    def can_execute(self, entity) -> bool:
        if isinstance(entity, EventHandler):
            owner = self._owner_of(entity)
            if owner is not None and handler_queued(owner):
                return False
        return super().can_execute(entity)

    def _owner_of(self, event: EventHandler):
        """The subscription ``event`` belongs to (None: a publisher's event)."""
        if event not in self._event_owner:
            for node in self.get_nodes():
                for sub in node.subscriptions:
                    for handler in sub.event_handlers:
                        self._event_owner[handler] = sub
            self._event_owner.setdefault(event, None)
        return self._event_owner[event]
