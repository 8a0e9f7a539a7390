"""Input-triggered cycles of ``TgnNode`` (``cycle_trigger: objects``; the rule:
``tgn_ros.ros.cycle_trigger``).

``TriggeredCycles`` is a mixin of ``tgn_ros.ros.prediction_node.TgnNode``; it uses the
attributes ``TgnNode._setup`` creates (``params``, ``period``, ``timer``, ``_cycle_group``,
``_stopping``) and its ``run_cycle``.

Every objects message the callbacks added (``offer_objects_stamp``) goes to an
``ObjectsTrigger``.  When it asks for a cycle, the start is scheduled in the cycle callback
group: at once through a guard condition, later (a burst: the period has not passed on the node
clock since the last start) through the node's cycle timer, re-armed as a one-shot.  The cycle runs
at the stamp of the newest message (``run_triggered_cycle``; a message the callbacks added
before the cycle read the buffers gives it its stamp, ``newer_input_stamp``); when it ends, the
next start is scheduled if a message arrived meanwhile.  Nothing is scheduled while a cycle
runs, so the executor never sees a ready timer it cannot run (no busy waiting during an
overrun).

Without ``start_timer`` (deterministic replay) nothing is scheduled: the caller reads
``cycle_due_ns`` and calls ``run_triggered_cycle`` itself when its clock reaches it.
"""
from __future__ import annotations

import threading
from typing import Optional

from .cycle_report import CycleResult
from .cycle_trigger import ObjectsTrigger


class TriggeredCycles:
    """The ``objects`` cycle trigger of ``TgnNode`` (module docstring)."""

    def _setup_trigger(self, start_timer: bool) -> None:
        """After the cycle timer exists: the trigger of ``cycle_trigger`` (None for ``timer``)."""
        self.cycle_trigger = str(self.params["cycle_trigger"])
        self._trigger: Optional[ObjectsTrigger] = None
        self._trigger_lock = threading.Lock()
        self._autocycle = bool(start_timer)
        self._cycle_due_ns: Optional[int] = None
        if self.cycle_trigger == "objects":
            self._trigger = ObjectsTrigger(self._period_ns(self.period))
            self._cycle_guard = self.create_guard_condition(self._on_cycle_wake, callback_group=self._cycle_group)

    @staticmethod
    def _period_ns(period: float) -> int:
        return int(round(period * 1e9))

    def _set_trigger_period(self, period: float) -> None:
        with self._trigger_lock:
            self._trigger.period_ns = self._period_ns(period)

    def _now_ns(self) -> int:
        return int(self.get_clock().now().nanoseconds)

    @property
    def cycle_due_ns(self) -> Optional[int]:
        """Node-clock time (ns) of the next input-triggered cycle's start; None when none is due."""
        with self._trigger_lock:
            return self._cycle_due_ns

    @property
    def trigger_idle(self) -> bool:
        """No input-triggered cycle runs, is due or waits for its period (always True for ``timer``)."""
        if self._trigger is None:
            return True
        with self._trigger_lock:
            return self._trigger.idle

    def offer_objects_stamp(self, stamp_ns: Optional[int], now_ns: int) -> None:
        """An objects message stamped ``stamp_ns`` was added at ``now_ns`` (None: it brought nothing).

        When the node schedules its own cycles the clock is read again under the trigger lock: the
        callback read ``now_ns`` before decoding, and a cycle started by the other thread in
        between would otherwise look like the clock jumping back (which restarts the rule)."""
        if self._trigger is None or stamp_ns is None:
            return
        with self._trigger_lock:
            if self._autocycle:
                now_ns = self._now_ns()
            due = self._trigger.offer(int(stamp_ns), now_ns)
            if due is not None:
                self._schedule_locked(due, now_ns)

    def newer_input_stamp(self) -> Optional[int]:
        """Called by the running cycle with ``_lock`` held, as it reads the buffers: the stamp of
        an objects message added since its start (its input now), else None.  The callbacks offer
        under ``_lock`` too, so every message in the buffers has been offered."""
        if self._trigger is None:
            return None
        with self._trigger_lock:
            return self._trigger.take_newer()

    def _schedule_locked(self, due_ns: int, now_ns: int) -> None:
        self._cycle_due_ns = due_ns
        if not self._autocycle or self._stopping:
            return
        if due_ns <= now_ns:
            self.timer.cancel()
            self._cycle_guard.trigger()
        else:
            self.timer.timer_period_ns = due_ns - now_ns
            self.timer.reset()

    def _on_cycle_wake(self) -> None:
        """The guard condition or the one-shot timer: start the scheduled cycle."""
        self.timer.cancel()
        self.run_triggered_cycle()

    def run_triggered_cycle(self) -> Optional[CycleResult]:
        """Run the scheduled input-triggered cycle at the newest offered stamp (None: nothing
        was pending, or ``cycle_trigger`` is ``timer``), then schedule the next one if a message
        arrived meanwhile."""
        if self._trigger is None:
            return None
        with self._trigger_lock:
            now = self._now_ns()
            self._cycle_due_ns = None
            stamp = self._trigger.take(now)
        if stamp is None:
            return None
        try:
            return self.run_cycle(stamp_ns=stamp, triggered=True)
        finally:
            with self._trigger_lock:
                now = self._now_ns()
                due = self._trigger.finish(now)
                if due is not None:
                    self._schedule_locked(due, now)
