"""Run-time parameters and the ``cycle_budget`` actor cap of ``TgnNode``.

``RuntimeParameters`` is a mixin of ``tgn_ros.ros.prediction_node.TgnNode`` (an ``rclpy``
node); it uses the attributes ``TgnNode._setup`` creates (``params``, ``period``, ``timer``,
``map``, ``config``, ``predictor``, ``_lock``, ``_counts``, ``_actor_cap``, ``cycle_budget``,
``max_objects_per_message``, ``max_stamp_skew``, ``objects_backlog_window``) and
``TriggeredCycles`` (``_trigger``).
``ros2 param set`` changes of ``tgn_ros.ros.node_params.RUNTIME_PARAMS`` are applied under ``_lock``;
``cycle_budget`` lowers the actor cap after slow cycles (``tgn_ros.ros.cycle_report.next_actor_cap``).
"""
from __future__ import annotations

from typing import Dict, List, Optional

from rclpy.parameter import Parameter

from msg_adapters.node_types import SetParametersResult

from .cycle_report import actor_cap_warning, next_actor_cap
from .node_params import PARAMS, fallback_spec, graph_config, input_bounds


class RuntimeParameters:
    """Run-time parameter changes and the actor cap of ``TgnNode`` (module docstring)."""

    @staticmethod
    def _coerce_parameters(params: List[Parameter]) -> List[Parameter]:
        """An integer set for a float parameter becomes that float (``ros2 param set ... rate_hz 5``)."""
        floats = {p.name for p in PARAMS if isinstance(p.default, float)}
        return [Parameter(q.name, value=float(q.value)) if q.name in floats and q.type_ == Parameter.Type.INTEGER
                else q for q in params]

    def _on_set_parameters(self, params: List[Parameter]) -> SetParametersResult:
        """Apply run-time changes of ``RUNTIME_PARAMS`` (types, ranges and read-only were checked by
        rclpy against the descriptors before this is called)."""
        new = dict(self.params)
        new.update({q.name: q.value for q in params if q.name in new})
        try:
            with self._lock:
                self._apply_parameters(new)
        except Exception as exc:  # noqa: BLE001 - reported to the caller, nothing changed
            return SetParametersResult(successful=False, reason=f"{type(exc).__name__}: {exc}")
        changed = ", ".join(f"{q.name}={q.value!r}" for q in params)
        self.get_logger().info(f"parameters changed: {changed}")
        return SetParametersResult(successful=True)

    def _apply_parameters(self, prm: Dict[str, object]) -> None:
        """Make the node follow ``prm`` (the run-time parameters); called with ``_lock`` held."""
        bounds = input_bounds(self.map, prm)
        cap = self._actor_cap if self._actor_cap is None or self._actor_cap < int(prm["max_actors"]) else None
        config = graph_config(self.config, prm, cap)
        period = 1.0 / float(prm["rate_hz"])
        if period != self.period:
            if self._trigger is None:
                self.timer.timer_period_ns = int(round(period * 1e9))
            else:
                self._set_trigger_period(period)
        self.period = period
        self.params = prm
        self.max_objects_per_message = int(prm["max_objects_per_message"])
        self.max_stamp_skew = float(prm["max_stamp_skew"])
        self.objects_backlog_window = float(prm["objects_backlog_window"])
        self.cycle_budget = float(prm["cycle_budget"])
        if self.cycle_budget <= 0:
            cap = None
            config = graph_config(self.config, prm, None)
        self._actor_cap = cap
        self.config = config
        self.predictor.configure(config, bounds)
        self.predictor.ego_id = prm["ego_id"] or None
        self.predictor.fallback = fallback_spec(prm)

    def _adapt_actor_cap(self, total: float, actors: int) -> Optional[str]:
        """``cycle_budget`` (``tgn_ros.ros.cycle_report.next_actor_cap``): the actor cap of the next
        cycles after one of ``total`` s with ``actors`` actors.  Returns the diagnostics line while
        the cap is below ``max_actors``."""
        with self._lock:  # a parameter change (input thread) may replace all three meanwhile
            budget = self.cycle_budget
            if budget <= 0:
                return None
            limit = int(self.params["max_actors"])
            new = next_actor_cap(self._actor_cap, limit, budget, total, actors)
            if new != self._actor_cap:
                self._counts["actor_cap_changes"] += 1
                self._actor_cap = new
                self.config = graph_config(self.config, self.params, new)
                self.predictor.configure(self.config)
            cap = self._actor_cap
        return None if cap is None else actor_cap_warning(cap, limit, budget)
