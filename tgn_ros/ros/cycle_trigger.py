"""When the node's cycles start (ROS-free): the ``cycle_trigger`` parameter's choices and the rule
of input-triggered cycles (``ObjectsTrigger``).

* ``timer`` (default): a cycle every 1 / ``rate_hz`` s of the node clock, stamped with the node
  clock at its start (``TgnNode``'s timer).
* ``objects``: a cycle starts when an objects message has been added to the buffers, stamped
  with that message's stamp (so the outputs refer to the newest input), at most ``rate_hz`` per
  second.  The period P = 1 / ``rate_hz`` is counted on the inputs' stamps: a message stamped
  less than P after the last cycle's stamp is added to the history but starts no cycle (the
  next message a period on starts it; with 10 Hz inputs and 2 Hz, every fifth).  A message that
  arrives while a cycle runs starts the next one when the running one ends (at once after an
  overrun).  As a bound on the work, cycles also start at least P apart on the node clock: a
  message stamped a period on that arrives sooner (a burst after a stall) starts its cycle when
  that period has passed.  Both periods allow ``SLACK`` (5 %) less, for the jitter of input
  stamps and of their arrival: inputs at exactly ``rate_hz`` start a cycle each.  A message
  stamped no later than the last cycle's starts none; one added after a cycle started but before
  it read the buffers gives that cycle its stamp (its input too).  When the node clock reads
  less than at the last cycle start (a replayed bag looping), the rule starts afresh.

Why the stamps and not the node clock: a cycle deferred to the end of a node-clock period takes
an input that arrived up to one input period earlier, and the next cycles keep that phase (their
period is a multiple of the input's), so the input's wait of the timer comes back.  Counted on
the stamps, each cycle starts when the message that makes it due arrives.

All times are integer nanoseconds: ``now_ns`` on the node clock, stamps as the messages carry
them.
"""
from __future__ import annotations

from typing import Optional

TRIGGERS = ("timer", "objects")
SLACK = 0.05  # fraction of the period: jitter of stamps and arrivals that still counts as a period


class ObjectsTrigger:
    """The ``objects`` rule (module docstring) as a state machine the node drives.

    ``offer(stamp_ns, now_ns)``: an objects message with ``stamp_ns`` was added at ``now_ns``.
    Returns the node-clock time (ns, >= ``now_ns``) at which a cycle should start, when the
    caller has to schedule one; None when nothing is to be scheduled (the message starts no
    cycle, or a cycle runs or is already scheduled and will take this stamp).

    ``take(now_ns)``: a scheduled cycle starts at ``now_ns``: returns its stamp (the newest
    offered) or None when no cycle is wanted.  ``take_newer()``: the running cycle reads the
    buffers: the stamp of a message offered since ``take`` (it becomes the cycle's), else None.
    ``finish(now_ns)``: the cycle ended: returns when the next one is due (a message a period on
    arrived meanwhile) or None.  Between ``take`` and ``finish`` ``offer`` schedules nothing, so
    one cycle runs at a time and the caller schedules only from ``offer`` (idle) or ``finish``.
    """

    def __init__(self, period_ns: int):
        self.period_ns = int(period_ns)
        self.newest_ns: Optional[int] = None      # newest offered stamp not yet cycled
        self.wanted = False                       # a message a period on waits for its cycle
        self.last_stamp_ns: Optional[int] = None  # stamp of the last cycle
        self.last_start_ns: Optional[int] = None  # node clock at the last cycle start
        self.running = False
        self.scheduled = False

    @property
    def min_gap_ns(self) -> int:
        """The period less ``SLACK``: the least gap between cycle stamps and between starts."""
        return self.period_ns - int(round(SLACK * self.period_ns))

    def due(self, now_ns: int) -> int:
        """The earliest start allowed at ``now_ns`` on the node clock."""
        if self.last_start_ns is None:
            return int(now_ns)
        return max(int(now_ns), self.last_start_ns + self.min_gap_ns)

    def offer(self, stamp_ns: int, now_ns: int) -> Optional[int]:
        jumped = self.last_start_ns is not None and now_ns < self.last_start_ns
        if jumped:
            self.last_start_ns = self.last_stamp_ns = self.newest_ns = None
            self.wanted = False
        stamp_ns = int(stamp_ns)
        if self.last_stamp_ns is not None and stamp_ns <= self.last_stamp_ns:
            return None
        if self.newest_ns is None or stamp_ns > self.newest_ns:
            self.newest_ns = stamp_ns
        if self.last_stamp_ns is None or stamp_ns >= self.last_stamp_ns + self.min_gap_ns:
            self.wanted = True
        if not self.wanted or self.running or (self.scheduled and not jumped):
            return None
        self.scheduled = True
        return self.due(now_ns)

    def take(self, now_ns: int) -> Optional[int]:
        self.scheduled = False
        if not self.wanted or self.newest_ns is None:
            return None
        stamp, self.newest_ns, self.wanted = self.newest_ns, None, False
        self.running = True
        self.last_start_ns, self.last_stamp_ns = int(now_ns), stamp
        return stamp

    def take_newer(self) -> Optional[int]:
        if not self.running or self.newest_ns is None:
            return None
        stamp, self.newest_ns, self.wanted = self.newest_ns, None, False
        self.last_stamp_ns = stamp
        return stamp

    def finish(self, now_ns: int) -> Optional[int]:
        self.running = False
        if not self.wanted:
            return None
        self.scheduled = True
        return self.due(now_ns)

    @property
    def idle(self) -> bool:
        """No cycle runs, none is scheduled and no message waits for one."""
        return not (self.running or self.scheduled or self.wanted)
