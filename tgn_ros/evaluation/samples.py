"""Prediction samples against ground truth, with the kinematic baselines on the same samples.

A sample is one actor of one prediction cycle.  ``collect_samples`` takes the ``Predictions`` of
the cycles of one recording and its ``GroundTruth`` and returns a ``SampleSet`` of S rows (every
predicted actor of every cycle, T = 12 steps); rows with ``scored`` True have the true position
at every horizon step, and only those enter the metrics (the paper's rule).  The baselines use
the true positions at t, t - dt and t - 2 dt; where t - dt is not observed the velocity is zero.  Actors without
``scored`` still take part in the collision test of their cycle.

Per row: ``gt`` (S, T, 2) true future, ``pred`` {model name: (S, T, 2)} (the model and every
baseline of ``tgn_ros.evaluation.kinematic`` from the true positions at t, t - dt, t - 2 dt; with
a ``MapBasedPredictor`` also ``map_baseline.MAP_BASED``, the map-based baseline's most likely path
from the same positions, the ones of the 2 s before t and the observed heading), ``paths``
{name: (S, K, T, 2)} the predictors with several paths (``map_baseline.MAP_BASED_BEST``: every
map-based path, most likely first, NaN-padded; ``best_of(model name)``: a K-mode model's modes),
``confidences`` {the same names: (S, K)} their confidences (0 on the padding, each row summing to 1),
``speed`` (S,) at t (from t - dt to t), ``speed_change`` (S,) |mean future speed - mean past
speed over the 2 s history|, ``max_displacement`` (S,) the farthest the true future gets from the
position at t, ``element_distance`` (S,) to the nearest traffic element (inf without one),
``sizes`` (S, 2), ``yaw0`` (S,), ``scene`` (S,) cycle index (of ``num_scenes`` cycles, so the
same cycle has the same index for every model run on the same recording).

``collect_class_samples``: the same rows, baselines only, for the tracks of other object classes
(pedestrians, cyclists: no model predicts them) at the cycles' stamps.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..predictions import Predictions
from .ground_truth import GroundTruth
from ..model.map_based import MapBasedPredictor
from .kinematic import BASELINES, kinematic_predictions
from .map_baseline import MAP_BASED, MAP_BASED_BEST, map_based_paths, pad_paths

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
    paths: Dict[str, np.ndarray] = field(default_factory=dict)
    confidences: Dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.scene.shape[0])

    @classmethod
    def empty(cls, names: Sequence[str], horizon: int = 12, num_scenes: int = 0,
              path_names: Sequence[str] = ()) -> "SampleSet":
        z = np.zeros((0,))
        return cls(np.zeros((0,), np.int64), [], np.zeros((0,), bool), np.zeros((0, horizon, 2)),
                   {n: np.zeros((0, horizon, 2)) for n in names}, np.zeros((0, 2)), z, z, z, z, z, [], num_scenes,
                   {n: np.zeros((0, 1, horizon, 2)) for n in path_names}, {n: np.zeros((0, 1)) for n in path_names})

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
        return SampleSet.empty(list(sets[0].pred) if sets else [], num_scenes=total,
                               path_names=list(sets[0].paths) if sets else [])
    names = list(kept[0][0].pred)
    cat = lambda name: np.concatenate([getattr(s, name) for s, _ in kept])
    return SampleSet(np.concatenate([s.scene + o for s, o in kept]), [a for s, _ in kept for a in s.actor_ids],
                     cat("scored"), cat("gt"), {n: np.concatenate([s.pred[n] for s, _ in kept]) for n in names},
                     cat("sizes"), cat("yaw0"), cat("speed"), cat("speed_change"), cat("max_displacement"),
                     cat("element_distance"), [r for s, _ in kept for r in s.recording], total,
                     {n: pad_paths([s.paths[n] for s, _ in kept]) for n in kept[0][0].paths},
                     {n: pad_paths([s.confidences[n] for s, _ in kept], 0.0) for n in kept[0][0].confidences})


def _cycle_part(gt: GroundTruth, ids: Sequence[str], stamp: float, dt: float, horizon: int, cycle: int,
                num_scenes: int, recording: str, elems: np.ndarray, model: Optional[Tuple[str, np.ndarray]],
                map_predictor: Optional[MapBasedPredictor],
                modes: Optional[Tuple[np.ndarray, np.ndarray]] = None) -> SampleSet:
    """The rows of the actors ``ids`` of one cycle at ``stamp`` (module docstring); ``model``:
    (name, (A, T, 2) its predictions), or None (baselines only); ``modes``: a K-mode model's
    (paths (A, K, T, 2), confidences (A, K)), ``Predictions.mode_arrays``."""
    a = len(ids)
    fut_t = stamp + dt * np.arange(1, horizon + 1)
    past_t = stamp - dt * np.arange(4, -1, -1)  # t - 2 s ... t
    past = np.zeros((a, 5, 2))
    pmask = np.zeros((a, 5), bool)
    fut = np.zeros((a, horizon, 2))
    fmask = np.zeros((a, horizon), bool)
    sizes = np.tile(DEFAULT_SIZE, (a, 1)).astype(float)
    yaw0 = np.zeros(a)
    for i, tid in enumerate(ids):
        past[i], pmask[i] = gt.positions_at(tid, past_t)
        fut[i], fmask[i] = gt.positions_at(tid, fut_t)
        st = gt.state_at(tid, stamp)
        if st is not None:
            yaw0[i], sizes[i, 0], sizes[i, 1] = st
    p0 = past[:, 4]
    p1 = np.where(pmask[:, 3:4], past[:, 3], p0)
    ok2 = pmask[:, 2]
    p2 = np.where(ok2[:, None], past[:, 2], p1)
    pred = {} if model is None else {model[0]: np.asarray(model[1], float)}
    pred.update(kinematic_predictions(p0, p1, p2, ok2, horizon, dt))
    paths, confidences = {}, {}
    if model is not None and modes is not None:
        paths[best_of(model[0])], confidences[best_of(model[0])] = (np.asarray(m, float) for m in modes)
    if map_predictor is not None:
        before = np.where(pmask[:, :4, None], past[:, :4], np.nan)  # t - 2 s ... t - dt
        classes = [gt.classes.get(tid, "") for tid in ids]
        pred[MAP_BASED], paths[MAP_BASED_BEST], confidences[MAP_BASED_BEST] = map_based_paths(
            map_predictor, p0, p1, before, yaw0, classes, dt)
    scored = fmask.all(axis=1)
    if model is not None:
        scored &= np.isfinite(pred[model[0]]).all(axis=(1, 2))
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
    return SampleSet(np.full(a, cycle), list(ids), scored, fut, pred, sizes, yaw0, speed,
                     np.abs(fut_speed - past_speed), max_disp, ed, [recording] * a, num_scenes, paths, confidences)


def best_of(name: str) -> str:
    """The ``SampleSet.paths`` name of a predictor's best of paths (``map_baseline.MAP_BASED_BEST``'s form)."""
    return f"{name}, best of paths"


def _names(model_name: Optional[str], map_predictor: Optional[MapBasedPredictor]) -> List[str]:
    return ([model_name] if model_name is not None else []) + list(BASELINES) \
        + ([MAP_BASED] if map_predictor is not None else [])


def collect_samples(predictions: Sequence[Predictions], gt: GroundTruth, model_name: str,
                    element_xy: Optional[np.ndarray] = None, recording: str = "",
                    map_predictor: Optional[MapBasedPredictor] = None) -> SampleSet:
    """``SampleSet`` of the predicted actors of ``predictions`` (module docstring);
    ``map_predictor``: also the map-based baseline (``tgn_ros.evaluation.map_baseline``) on them."""
    elems = np.zeros((0, 2)) if element_xy is None else np.asarray(element_xy, float).reshape(-1, 2)
    parts: List[SampleSet] = []
    horizon = 12
    for c, p in enumerate(predictions):
        if not len(p.actor_ids):
            continue
        horizon = p.positions.shape[1]
        parts.append(_cycle_part(gt, p.actor_ids, p.stamp, p.dt, horizon, c, len(predictions), recording, elems,
                                 (model_name, p.positions), map_predictor,
                                 p.mode_arrays() if p.mode_positions is not None else None))
    if not parts:
        return SampleSet.empty(_names(model_name, map_predictor), horizon, len(predictions),
                               [MAP_BASED_BEST] if map_predictor is not None else [])
    if len({tuple(sorted(s.paths)) for s in parts}) > 1:  # cycles with modes and without (all fell back)
        k = max(s.paths[best_of(model_name)].shape[1] for s in parts if best_of(model_name) in s.paths)
        for s in parts:
            if best_of(model_name) not in s.paths:
                a = len(s)
                s.paths[best_of(model_name)] = np.concatenate(
                    [s.pred[model_name][:, None], np.full((a, k - 1, horizon, 2), np.nan)], axis=1)
                s.confidences[best_of(model_name)] = np.concatenate([np.ones((a, 1)), np.zeros((a, k - 1))], axis=1)
    return concat(parts, offset_scenes=False)


def collect_class_samples(gt: GroundTruth, stamps: Sequence[float], classes: Sequence[str], dt: float,
                          horizon: int = 12, recording: str = "",
                          map_predictor: Optional[MapBasedPredictor] = None) -> SampleSet:
    """``SampleSet`` of the tracks of ``gt`` whose class is one of ``classes`` (case-insensitive),
    at every cycle ``stamps`` (C,) (cycle index = position in ``stamps``) where they are observed
    at t: the baselines only (no model predicts them), the map-based one with ``map_predictor``."""
    wanted = {c.lower() for c in classes}
    ids = [tid for tid, cls in gt.classes.items() if str(cls).lower() in wanted]
    parts: List[SampleSet] = []
    for c, t in enumerate(stamps):
        here = [tid for tid in ids if gt.positions_at(tid, np.array([t]))[1][0]]
        if here:
            parts.append(_cycle_part(gt, here, float(t), dt, horizon, c, len(stamps), recording, np.zeros((0, 2)),
                                     None, map_predictor))
    if not parts:
        return SampleSet.empty(_names(None, map_predictor), horizon, len(stamps),
                               [MAP_BASED_BEST] if map_predictor is not None else [])
    return concat(parts, offset_scenes=False)
