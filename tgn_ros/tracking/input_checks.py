"""What the input buffers check and count: finite scalars, plausible object observations, and
drop / event counters by reason (``tgn_ros.tracking.track_store``, ``tgn_ros.tracking.light_buffer``)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Mapping, Optional, Tuple


def is_finite(v) -> bool:
    """True for a finite real number; False for NaN, inf and values that are not numbers."""
    try:
        return math.isfinite(v)
    except TypeError:
        return False


@dataclass(frozen=True)
class InputBounds:
    """Plausibility bounds of one observation (``TrackStore.add`` drops what lies outside).

    ``extent``: (xmin, ymin, xmax, ymax) in the fixed frame, None = no extent check;
    ``max_abs_coordinate``: m, bound on ``|x|`` and ``|y|`` (1e8 m is beyond any Earth frame);
    ``max_size``: m, bound on ``length`` and ``width``; ``max_speed``: m/s, bound on a given
    velocity's norm.
    """

    extent: Optional[Tuple[float, float, float, float]] = None
    max_abs_coordinate: float = 1e8
    max_size: float = 100.0
    max_speed: float = 150.0

    @classmethod
    def around(cls, bounds: Tuple[float, float, float, float], margin: float, **kwargs) -> "InputBounds":
        """Bounds of a map's ``(xmin, ymin, xmax, ymax)`` grown by ``margin`` metres on each side."""
        xmin, ymin, xmax, ymax = (float(v) for v in bounds)
        m = float(margin)
        return cls(extent=(xmin - m, ymin - m, xmax + m, ymax + m), **kwargs)

    def violation(self, x: float, y: float, length: float, width: float,
                  vx: Optional[float] = None, vy: Optional[float] = None) -> Optional[str]:
        """The drop reason for finite values outside the bounds, else None."""
        lim = self.max_abs_coordinate
        if not (abs(x) <= lim and abs(y) <= lim):
            return "implausible_position"
        if self.extent is not None:
            xmin, ymin, xmax, ymax = self.extent
            if not (xmin <= x <= xmax and ymin <= y <= ymax):
                return "implausible_position"
        if not (length <= self.max_size and width <= self.max_size):
            return "implausible_size"
        if vx is not None and vy is not None and not math.hypot(vx, vy) <= self.max_speed:
            return "implausible_speed"
        return None


class Counted:
    """Drop / event counters by reason, readable for diagnostics (``self._counters`` dict)."""

    _counters: Dict[str, int]

    @property
    def counters(self) -> Dict[str, int]:
        """Copy of the drop / event counters (reason -> count)."""
        return dict(self._counters)

    def reset_counters(self) -> None:
        self._counters.clear()

    def add_counts(self, counts: Mapping[str, int]) -> None:
        """Add the counts of one read (``HistorySnapshot.counts``, ``LightStates.counts``), in
        their order; zero counts add nothing."""
        for key, n in counts.items():
            self._count_event(key, n)

    def _count_event(self, key: str, n: int = 1) -> None:
        if n:
            self._counters[key] = self._counters.get(key, 0) + int(n)
