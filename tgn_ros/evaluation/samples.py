"""Prediction samples against ground truth, with the kinematic baselines on the same samples.

A sample is one actor of one prediction cycle.  ``collect_samples`` takes the ``Predictions`` of
the cycles of one recording and its ``GroundTruth`` and returns a ``SampleSet`` of S rows (every
predicted actor of every cycle, T = 12 steps); rows with ``scored`` True have the true position
at every horizon step, and only those enter the metrics (the paper's rule).  The baselines use
the true positions at t, t - dt and t - 2 dt; where t - dt is not observed the velocity is zero.  Actors without
``scored`` still take part in the collision test of their cycle.

Per row: ``gt`` (S, T, 2) true future, ``pred`` {model name: (S, T, 2)} (the model and every
baseline of ``tgn_ros.evaluation.kinematic`` from the true positions at t, t - dt, t - 2 dt),
``speed`` (S,) at t (from t - dt to t), ``speed_change`` (S,) |mean future speed - mean past
speed over the 2 s history|, ``max_displacement`` (S,) the farthest the true future gets from the
position at t, ``element_distance`` (S,) to the nearest traffic element (inf without one),
``sizes`` (S, 2), ``yaw0`` (S,), ``scene`` (S,) cycle index (of ``num_scenes`` cycles, so the
same cycle has the same index for every model run on the same recording).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Dict, List, Optional, Sequence

import numpy as np

from ..predictions import Predictions
from .ground_truth import GroundTruth
from .kinematic import BASELINES, kinematic_predictions

DEFAULT_SIZE = (4.5, 1.8)


@dataclass
class SampleSet:
    scene: np.ndarray
    actor_ids: List[str]
    scored: np.ndarray
    gt: np.ndarray
    pred: Dict[str, np.ndarray]
    sizes: np.ndarray
    yaw0: np.ndarray
    speed: np.ndarray
    speed_change: np.ndarray
    max_displacement: np.ndarray
    element_distance: np.ndarray
    recording: List[str] = field(default_factory=list)
    num_scenes: int = 0

    def __len__(self) -> int:
        return int(self.scene.shape[0])

    @classmethod
    def empty(cls, names: Sequence[str], horizon: int = 12, num_scenes: int = 0) -> "SampleSet":
        z = np.zeros((0,))
        return cls(np.zeros((0,), np.int64), [], np.zeros((0,), bool), np.zeros((0, horizon, 2)),
                   {n: np.zeros((0, horizon, 2)) for n in names}, np.zeros((0, 2)), z, z, z, z, z, [], num_scenes)

    def select(self, idx: np.ndarray) -> "SampleSet":
        """The rows ``idx`` (K,) of every field, predictions included."""
        idx = np.asarray(idx, np.int64)
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                out[f.name] = v[idx]
            elif isinstance(v, list):
                out[f.name] = [v[i] for i in idx]
            elif isinstance(v, dict):
                out[f.name] = {k: a[idx] for k, a in v.items()}
            else:
                out[f.name] = v
        return SampleSet(**out)


def concat(sets: Sequence[SampleSet], offset_scenes: bool = True) -> SampleSet:
    """Rows of every set in order.  ``offset_scenes``: each set's scene ids are moved past the
    previous sets' ``num_scenes`` (sets of different recordings), else kept (parts of one)."""
    offsets = np.cumsum([0] + [s.num_scenes for s in sets[:-1]]) if offset_scenes else np.zeros(len(sets), int)
    total = int(sum(s.num_scenes for s in sets)) if offset_scenes else max((s.num_scenes for s in sets), default=0)
    kept = [(s, int(o)) for s, o in zip(sets, offsets) if len(s)]
    if not kept:
        return SampleSet.empty(list(sets[0].pred) if sets else [], num_scenes=total)
    names = list(kept[0][0].pred)
    cat = lambda name: np.concatenate([getattr(s, name) for s, _ in kept])
    return SampleSet(np.concatenate([s.scene + o for s, o in kept]), [a for s, _ in kept for a in s.actor_ids],
                     cat("scored"), cat("gt"), {n: np.concatenate([s.pred[n] for s, _ in kept]) for n in names},
                     cat("sizes"), cat("yaw0"), cat("speed"), cat("speed_change"), cat("max_displacement"),
                     cat("element_distance"), [r for s, _ in kept for r in s.recording], total)


def collect_samples(predictions: Sequence[Predictions], gt: GroundTruth, model_name: str,
                    element_xy: Optional[np.ndarray] = None, recording: str = "") -> SampleSet:
    """``SampleSet`` of the predicted actors of ``predictions`` (module docstring)."""
    elems = np.zeros((0, 2)) if element_xy is None else np.asarray(element_xy, float).reshape(-1, 2)
    parts: List[SampleSet] = []
    horizon = 12
    for c, p in enumerate(predictions):
        a = len(p.actor_ids)
        if not a:
            continue
        horizon = p.positions.shape[1]
        dt = p.dt
        fut_t = p.stamp + dt * np.arange(1, horizon + 1)
        past_t = p.stamp - dt * np.arange(4, -1, -1)  # t - 2 s ... t
        past = np.zeros((a, 5, 2))
        pmask = np.zeros((a, 5), bool)
        fut = np.zeros((a, horizon, 2))
        fmask = np.zeros((a, horizon), bool)
        sizes = np.tile(DEFAULT_SIZE, (a, 1)).astype(float)
        yaw0 = np.zeros(a)
        for i, tid in enumerate(p.actor_ids):
            past[i], pmask[i] = gt.positions_at(tid, past_t)
            fut[i], fmask[i] = gt.positions_at(tid, fut_t)
            st = gt.state_at(tid, p.stamp)
            if st is not None:
                yaw0[i], sizes[i, 0], sizes[i, 1] = st
        p0 = past[:, 4]
        p1 = np.where(pmask[:, 3:4], past[:, 3], p0)
        ok2 = pmask[:, 2]
        p2 = np.where(ok2[:, None], past[:, 2], p1)
        kin = kinematic_predictions(p0, p1, p2, ok2, horizon, dt)
        scored = fmask.all(axis=1) & np.isfinite(p.positions).all(axis=(1, 2))
        speed = np.hypot(*((p0 - p1) / dt).T)
        past_steps = np.hypot(*np.diff(past, axis=1).transpose(2, 0, 1)) / dt      # (a, 4)
        past_ok = pmask[:, 1:] & pmask[:, :-1]
        past_speed = np.where(past_ok.any(axis=1), (past_steps * past_ok).sum(axis=1) / np.maximum(past_ok.sum(axis=1), 1),
                              speed)
        path = np.concatenate([p0[:, None], fut], axis=1)
        fut_speed = (np.hypot(*np.diff(path, axis=1).transpose(2, 0, 1)) / dt).mean(axis=1)
        max_disp = np.hypot(*(fut - p0[:, None]).transpose(2, 0, 1)).max(axis=1)
        if len(elems):
            ed = np.hypot(p0[:, None, 0] - elems[None, :, 0], p0[:, None, 1] - elems[None, :, 1]).min(axis=1)
        else:
            ed = np.full(a, np.inf)
        pred = {model_name: np.asarray(p.positions, float)}
        pred.update(kin)
        parts.append(SampleSet(np.full(a, c), list(p.actor_ids), scored, fut, pred, sizes, yaw0, speed,
                               np.abs(fut_speed - past_speed), max_disp, ed, [recording] * a, len(predictions)))
    if not parts:
        return SampleSet.empty([model_name, *BASELINES], horizon, len(predictions))
    return concat(parts, offset_scenes=False)
