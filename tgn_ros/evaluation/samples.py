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
``sizes`` (S, 2), ``yaw0`` (S,), ``scene`` (S,) cycle index.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

import numpy as np

from ..predictions import Predictions
from .ground_truth import GroundTruth
from .kinematic import kinematic_predictions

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

    def __len__(self) -> int:
        return int(self.scene.shape[0])

    @classmethod
    def empty(cls, names: Sequence[str], horizon: int = 12) -> "SampleSet":
        z = np.zeros((0,))
        return cls(np.zeros((0,), np.int64), [], np.zeros((0,), bool), np.zeros((0, horizon, 2)),
                   {n: np.zeros((0, horizon, 2)) for n in names}, np.zeros((0, 2)), z, z, z, z, z, [])


def concat(sets: Sequence[SampleSet]) -> SampleSet:
    """Rows of every set in order; scene ids are renumbered so they stay distinct."""
    sets = [s for s in sets if len(s)]
    if not sets:
        return SampleSet.empty([])
    names = list(sets[0].pred)
    offset, scenes = 0, []
    for s in sets:
        scenes.append(s.scene + offset)
        offset += int(s.scene.max()) + 1
    cat = np.concatenate
    return SampleSet(cat(scenes), [a for s in sets for a in s.actor_ids], cat([s.scored for s in sets]),
                     cat([s.gt for s in sets]), {n: cat([s.pred[n] for s in sets]) for n in names},
                     cat([s.sizes for s in sets]), cat([s.yaw0 for s in sets]), cat([s.speed for s in sets]),
                     cat([s.speed_change for s in sets]), cat([s.max_displacement for s in sets]),
                     cat([s.element_distance for s in sets]), [r for s in sets for r in s.recording])


def collect_samples(predictions: Sequence[Predictions], gt: GroundTruth, model_name: str,
                    element_xy: Optional[np.ndarray] = None, recording: str = "") -> SampleSet:
    """``SampleSet`` of the predicted actors of ``predictions`` (module docstring)."""
    elems = np.zeros((0, 2)) if element_xy is None else np.asarray(element_xy, float).reshape(-1, 2)
    rows: List[dict] = []
    names: List[str] = []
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
        names = list(pred)
        rows.append(dict(scene=np.full(a, c), ids=list(p.actor_ids), scored=scored, gt=fut, pred=pred, sizes=sizes,
                         yaw0=yaw0, speed=speed, speed_change=np.abs(fut_speed - past_speed), max_disp=max_disp,
                         ed=ed))
    if not rows:
        return SampleSet.empty([model_name] + list(kinematic_predictions(np.zeros((0, 2)), np.zeros((0, 2)),
                                                                         np.zeros((0, 2)), np.zeros(0, bool),
                                                                         horizon, 0.5)), horizon)
    cat = np.concatenate
    return SampleSet(cat([r["scene"] for r in rows]), [i for r in rows for i in r["ids"]],
                     cat([r["scored"] for r in rows]), cat([r["gt"] for r in rows]),
                     {n: cat([r["pred"][n] for r in rows]) for n in names}, cat([r["sizes"] for r in rows]),
                     cat([r["yaw0"] for r in rows]), cat([r["speed"] for r in rows]),
                     cat([r["speed_change"] for r in rows]), cat([r["max_disp"] for r in rows]),
                     cat([r["ed"] for r in rows]), [recording] * sum(len(r["ids"]) for r in rows))
