"""The map-based baseline beside the kinematic ones: Autoware's ``map_based_prediction``
(``tgn_ros.model.map_based``) from the same observed positions.

Inputs as ``tgn_ros.evaluation.kinematic`` (A actors on the 2 Hz grid): ``p0`` (A, 2) at t, ``p1``
at t - dt (= ``p0`` where not observed, so the velocity is zero), ``past`` (A, H, 2) the positions
at t - H dt ... t - dt (NaN where not observed; the one 1 s back feeds the lane-change detection),
``yaw`` (A,) the observed heading at t, ``classes`` A object classes.  The velocity is the one
constant velocity extrapolates, (p0 - p1) / dt, so the two differ only by the map.

Two rows in every table:

* ``MAP_BASED``: each actor's most likely path (the highest confidence);
* ``MAP_BASED_BEST``: the best of its K_i paths, minADE / minFDE (``tgn_ros.metrics.min_ade_fde``).

``map_based_paths`` returns the most likely path (A, T, 2), every path (A, K, T, 2), sorted by
confidence (highest first) and NaN-padded to K = the largest K_i, and their confidences (A, K)
(0 on the padding, each actor's summing to 1); ``pad_paths`` joins such arrays of different K.
"""
from __future__ import annotations

from typing import Sequence, Tuple

import numpy as np

from ..model.map_based import BICYCLE_CLASSES, PEDESTRIAN_CLASSES, MapBasedParams, MapBasedPredictor
from ..scene.map_format import MapData

MAP_BASED = "map_based"
MAP_BASED_BEST = "map_based, best of paths"
MAP_BASELINES = (MAP_BASED, MAP_BASED_BEST)
#: row name -> the object classes (``MapBasedPredictor``'s) scored in their own rows on recordings
OTHER_CLASSES = {"pedestrian": PEDESTRIAN_CLASSES, "cyclist": BICYCLE_CLASSES}


def map_predictor(map_data: MapData, horizon: int, dt: float) -> MapBasedPredictor:
    """A ``MapBasedPredictor`` on ``map_data`` with Autoware's defaults, ``horizon`` steps of ``dt`` s."""
    return MapBasedPredictor(map_data, MapBasedParams(horizon=horizon * dt, dt=dt))


def map_based_paths(predictor: MapBasedPredictor, p0: np.ndarray, p1: np.ndarray, past: np.ndarray,
                    yaw: np.ndarray, classes: Sequence[str], dt: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(most likely (A, T, 2), paths (A, K, T, 2), confidences (A, K)) of the actors (module
    docstring); an actor the predictor gives no path (a non-finite position) stands at ``p0``
    (one path of confidence 1)."""
    p0 = np.asarray(p0, np.float64).reshape(-1, 2)
    a = p0.shape[0]
    steps = predictor.params.steps
    if a == 0:
        return np.zeros((0, steps, 2)), np.zeros((0, 1, steps, 2)), np.zeros((0, 1))
    v = (p0 - np.asarray(p1, np.float64).reshape(a, 2)) / dt
    res = predictor.predict(p0, v, np.asarray(yaw, np.float64).reshape(a), list(classes),
                            np.asarray(past, np.float64).reshape(a, -1, 2), past_dt=dt)
    k = max([1] + [len(c) for c in res.confidences])
    paths = np.full((a, k, steps, 2), np.nan)
    conf = np.zeros((a, k))
    for i, (p, c) in enumerate(zip(res.paths, res.confidences)):
        c = np.asarray(c, np.float64)
        if len(c):
            order = np.argsort(-c, kind="stable")
            paths[i, :len(c)] = p[order]
            conf[i, :len(c)] = c[order] / c.sum() if c.sum() > 0 else 1.0 / len(c)
        else:
            paths[i, 0] = p0[i]
            conf[i, 0] = 1.0
    return paths[:, 0].copy(), paths, conf


def pad_paths(parts: Sequence[np.ndarray], fill: float = np.nan) -> np.ndarray:
    """(S_i, K_i, ...) arrays -> one (sum S_i, max K_i, ...), ``fill`` where a part has fewer paths
    (NaN: paths (S_i, K_i, T, 2); 0: their confidences (S_i, K_i))."""
    k = max(p.shape[1] for p in parts)
    return np.concatenate([np.concatenate([p, np.full((p.shape[0], k - p.shape[1]) + p.shape[2:], fill)], axis=1)
                           for p in parts])
