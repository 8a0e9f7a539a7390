"""When the node's cycles start (ROS-free): the ``cycle_trigger`` parameter's choices and the rule
of input-triggered cycles (``ObjectsTrigger``).

* ``timer`` (default): a cycle every 1 / ``rate_hz`` s of the node clock, stamped with the node
  clock at its start (``TgnNode``'s timer).
* ``objects``: a cycle starts when an objects message has been added to the buffers, stamped
  with that message's stamp (so the outputs refer to the newest input), at most one per period
  of 1 / ``rate_hz`` s of the node clock.  A message arriving sooner than one period after the
  last cycle start is added to the history, and the cycle starts when the period has passed,
  at the stamp of the newest message received by then.  A message added after the cycle started
  but before it read the buffers is its input too: the cycle takes that message's stamp.  A
  message that arrives while a cycle runs starts the next one when the running one ends (at once
  after an overrun).  A message
  whose stamp is not newer than the last cycle's starts no cycle.  When the node clock reads
  less than at the last cycle start (a replayed bag looping), the rule starts afresh.

All times are integer nanoseconds: ``now_ns`` on the node clock, stamps as the messages carry
them.
"""
from __future__ import annotations

from typing import Optional

TRIGGERS = ("timer", "objects")


class ObjectsTrigger:
    """The ``objects`` rule (module docstring) as a state machine the node drives.

    ``offer(stamp_ns, now_ns)``: an objects message with ``stamp_ns`` was added at ``now_ns``.
    Returns the node-clock time (ns, >= ``now_ns``) at which a cycle should start, when the
    caller has to schedule one; None when nothing is to be scheduled (a cycle runs or is already
    scheduled and will take this stamp, or the stamp is not newer than the last cycle's).

    ``take(now_ns)``: a scheduled cycle starts at ``now_ns``: returns its stamp (the newest
    offered) or None when nothing is pending.  ``take_newer()``: the running cycle reads the
    buffers: the stamp of a message offered since ``take`` (it becomes the cycle's), else None.
    ``finish(now_ns)``: the cycle ended: returns when
    the next one is due (a message arrived meanwhile) or None.  Between ``take`` and ``finish``
    ``offer`` schedules nothing, so one cycle runs at a time and the caller schedules only from
    ``offer`` (idle) or ``finish``.
    """

    def __init__(self, period_ns: int):
        self.period_ns = int(period_ns)
        self.pending_ns: Optional[int] = None     # newest offered stamp not yet cycled
        self.last_stamp_ns: Optional[int] = None  # stamp of the last cycle
        self.last_start_ns: Optional[int] = None  # node clock at the last cycle start
        self.running = False
        self.scheduled = False

    def due(self, now_ns: int) -> int:
        """The earliest start allowed at ``now_ns``: one period after the last start, or now."""
        if self.last_start_ns is None:
            return int(now_ns)
        return max(int(now_ns), self.last_start_ns + self.period_ns)

    def offer(self, stamp_ns: int, now_ns: int) -> Optional[int]:
        jumped = self.last_start_ns is not None and now_ns < self.last_start_ns
        if jumped:
            self.last_start_ns = self.last_stamp_ns = self.pending_ns = None
        if self.last_stamp_ns is not None and stamp_ns <= self.last_stamp_ns:
            return None
        if self.pending_ns is None or stamp_ns > self.pending_ns:
            self.pending_ns = int(stamp_ns)
        if self.running or (self.scheduled and not jumped):
            return None
        self.scheduled = True
        return self.due(now_ns)

    def take(self, now_ns: int) -> Optional[int]:
        self.scheduled = False
        stamp, self.pending_ns = self.pending_ns, None
        if stamp is None:
            return None
        self.running = True
        self.last_start_ns, self.last_stamp_ns = int(now_ns), stamp
        return stamp

    def take_newer(self) -> Optional[int]:
        if not self.running or self.pending_ns is None:
            return None
        stamp, self.pending_ns = self.pending_ns, None
        self.last_stamp_ns = stamp
        return stamp

    def finish(self, now_ns: int) -> Optional[int]:
        self.running = False
        if self.pending_ns is None:
            return None
        self.scheduled = True
        return self.due(now_ns)

    @property
    def idle(self) -> bool:
        """No cycle runs, none is scheduled and no offered stamp waits."""
        return not (self.running or self.scheduled or self.pending_ns is not None)
