"""What one prediction cycle of ``tgn_node`` reports (ROS-free): the ``CycleResult`` given to
cycle listeners, the ``/diagnostics`` values, level and message, and the ``cycle_budget`` rule
that lowers the actor cap after slow cycles.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Optional, Tuple

from msg_adapters.outputs import LEVEL_ERROR, LEVEL_OK, LEVEL_WARN

from ..predictions import Predictions

MIN_ACTOR_CAP = 16  # cycle_budget never lowers the actor cap below this


@dataclass
class CycleResult:
    """What one cycle produced (given to ``cycle_listeners``; replay records it).

    ``stamp`` / ``stamp_ns``: the cycle time (float s / exact ns of the node clock);
    ``messages``: resolved topic -> what was published, in publish order: a message object, or
    its serialized CDR ``bytes`` (the five prediction outputs when ``serialize_outputs`` is on;
    ``rclpy.serialization.deserialize_message`` turns them back); ``predictions`` None when the
    cycle failed (then only ``/diagnostics`` was published).  ``level``: ERROR for a failed
    cycle, WARN for an overrun; ``warnings``: the other WARN lines of ``/diagnostics`` (stamp
    skew, no actors while inputs arrive, non-finite outputs dropped).
    """

    stamp: float
    stamp_ns: int
    predictions: Optional[Predictions]
    messages: Dict[str, object] = field(default_factory=dict)
    level: int = LEVEL_OK
    error: str = ""
    warnings: List[str] = field(default_factory=list)
    elements: int = 0
    graph_dropped: Dict[str, int] = field(default_factory=dict)


def next_actor_cap(cap: Optional[int], max_actors: int, budget: float, total: float, actors: int) -> Optional[int]:
    """The ``cycle_budget`` rule: the actor cap (None = ``max_actors``) for the next cycle after
    one of ``total`` seconds with ``actors`` actors.  Over budget: 80 % of the count that would
    have fit, at least ``MIN_ACTOR_CAP``; under half the budget: 25 % more, up to ``max_actors``."""
    current = max_actors if cap is None else cap
    new = current
    if total > budget and actors > MIN_ACTOR_CAP:
        new = max(MIN_ACTOR_CAP, min(current, int(actors * 0.8 * budget / total)))
    elif total < 0.5 * budget and current < max_actors:
        new = min(max_actors, int(current * 1.25) + 1)
    return None if new >= max_actors else new


def actor_cap_warning(cap: int, max_actors: int, budget: float) -> str:
    return (f"actor cap {cap} of max_actors {max_actors} (nearest to the ego kept): cycles over the "
            f"{budget * 1e3:.0f} ms cycle_budget")


def non_finite_warning(non_finite: Mapping[str, int]) -> str:
    """The WARN line of outputs dropped as non-finite (``output.non_finite_<what>`` -> count)."""
    return "non-finite outputs dropped: " + ", ".join(f"{k.split('.', 1)[1]} {v}" for k, v in sorted(non_finite.items()))


def input_warnings(pred: Optional[Predictions], delta: Mapping[str, int], skew: Mapping[str, float],
                   max_stamp_skew: float) -> List[str]:
    """WARN lines of one cycle: input stamps off the node clock by more than ``max_stamp_skew``
    (``skew``: input kind -> the largest lag since the last cycle), and no object with a path (no
    actor and no map-based object) although object observations (or objects messages that were rejected or failed) arrived since the last cycle,
    with the drop reasons counted since then (``delta``: counter -> increase since then)."""
    out = []
    for kind, lag in sorted(skew.items()):
        if abs(lag) > max_stamp_skew:
            way = "lag" if lag > 0 else "lead"
            out.append(f"{kind} stamps {way} the node clock by {abs(lag):.3f} s "
                       f"(max_stamp_skew {max_stamp_skew:g} s)")
    arrived = delta.get("objects.observations", 0)
    refused = delta.get("objects.message_too_large", 0) + delta.get("objects.input_errors", 0)
    if pred is not None and not pred.actor_ids and not len(pred.map_based) and (arrived > 0 or refused > 0):
        skip = ("objects.messages", "objects.observations", "objects.velocity_unknown")
        reasons = sorted(((v, k) for k, v in delta.items()
                          if v > 0 and k not in skip and k.startswith(("objects.", "graph."))),
                         reverse=True)
        why = ", ".join(f"{k} {v}" for v, k in reasons[:4]) or "no drop counted"
        out.append(f"no actors although {delta.get('objects.messages', 0)} objects messages with {arrived} "
                   f"observations arrived since the last cycle ({why})")
    return out


def cycle_values(result: CycleResult, timings: Mapping[str, float], counters: Mapping[str, int],
                 skew: Mapping[str, float], period: float) -> Dict[str, object]:
    """The ``/diagnostics`` key-values of one cycle: stage times, period, stamp, sizes of the
    graph and outputs (``actors``: the model's; ``objects_with_paths``: every object with a
    path; ``paths.<source>.<class>``: those per source, ``model`` / ``map_based``, and object
    class), the interaction labels of the cycle (``interactions.published``: edges labelled GOING
    or YIELDING; ``interactions.abstained``: edges the rule labelled so but its confidence gate, or
    an abstaining rule, published IGNORING), input stamp lags and every cumulative counter
    (``map_based.unknown_class``: objects of a class the map-based predictor does not know,
    predicted straight at constant velocity)."""
    pred = result.predictions
    values: Dict[str, object] = {f"time.{k}": float(v) for k, v in timings.items()}
    values["period"] = period
    values["stamp"] = f"{result.stamp:.9f}"
    if pred is not None:
        values["actors"] = len(pred.actor_ids)
        values["elements"] = result.elements
        values["edges"] = len(pred.edge_src)
        values["lights"] = len(pred.light_ids)
        values["lights_inferred"] = int(sum(pred.light_inferred))
        counts = pred.path_counts()
        values["objects_with_paths"] = int(sum(counts.values()))
        values.update({f"paths.{k}": v for k, v in sorted(counts.items())})
        published, abstained = pred.edge_scores.counts()
        values["interactions.published"] = published
        values["interactions.abstained"] = abstained
    values["actors_dropped"] = int(sum(result.graph_dropped.values()))
    for kind, lag in sorted(skew.items()):
        values[f"{kind}.stamp_lag"] = float(lag)
    values.update(counters)
    values.setdefault("cycle_errors", 0)
    return values


def cycle_status(result: CycleResult, values: Mapping[str, object], total: float, period: float
                 ) -> Tuple[int, str]:
    """(level, message) of the cycle's ``/diagnostics`` status: ERROR for a failed cycle; WARN
    with every problem (an overrun of ``period`` first, then ``result.warnings``; an overrun also
    sets ``result.level``); else OK with the actor and edge counts."""
    if result.level == LEVEL_ERROR:
        return LEVEL_ERROR, f"cycle failed: {result.error}"
    problems = list(result.warnings)
    if total > period:
        problems.insert(0, f"cycle took {total * 1e3:.0f} ms, longer than the {period * 1e3:.0f} ms period")
        result.level = LEVEL_WARN
    if problems:
        return LEVEL_WARN, "; ".join(problems)
    return LEVEL_OK, f"{values.get('actors', 0)} actors, {values.get('edges', 0)} edges"
