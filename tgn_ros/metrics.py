"""Prediction metrics (ROS-free): ADE/FDE, collision rate, classification report.

Used by ``tgn replay --metrics`` and by model evaluation, so both report the same numbers.

* ``ade_fde``: paper 4 "ADE / FDE ... only for actors which have at least 6 s of future track":
  an actor counts only when its ground truth is present at every horizon step.
* ``collision_rate``: paper 4 "percentage of actors' predicted trajectories colliding in
  space-time"; returned as a fraction in [0, 1] (multiply by 100 for %).  Geometry: each actor is
  a row of discs of radius ``width / 2`` along its length (see ``actor_discs``); two actors collide
  at step t when any of their discs overlap at that step (strictly: centre distance < r_i + r_j).
* ``classification_report``: accuracy, per-class precision / recall / F1, confusion matrix.
* ``along_cross_errors``: the displacement error split along and across the true direction of
  travel (signed: ahead / behind the true position, left / right of the true path).
* ``min_ade_fde``: the best of several predicted paths per actor (minADE / minFDE over its K
  paths, each minimum taken on its own), for predictors with more than one path (``map_based``,
  a K-mode model).
* ``multimodal_errors``: the field's metrics of K paths with confidences per actor (Waymo /
  Argoverse / nuScenes): minADE_K, minFDE_K, miss (no path within ``MISS_THRESHOLD`` m of the
  truth at the last step, 6 s) and brier-minFDE (minFDE + (1 - p)^2, p the confidence of the
  minFDE path, Argoverse 2).
* ``path_deviation``: Autoware ``perception_online_evaluator``'s predicted-path deviation: per
  object the path with the smallest mean error over the steps up to each horizon of
  ``DEVIATION_HORIZONS`` (1, 2, 3, 5 s); it scores objects faster than ``MOVING_SPEED`` (1 m/s).
"""
from __future__ import annotations

import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .geometry import motion_headings

MIN_MOTION = 0.05  # m: displacement below which a predicted step gives no heading
MISS_THRESHOLD = 2.0  # m: a miss when no path is this close to the truth at the last step
DEVIATION_HORIZONS = (1.0, 2.0, 3.0, 5.0)  # s: perception_online_evaluator's path deviation horizons
MOVING_SPEED = 1.0  # m/s: the objects the path deviation scores are faster


def ade_fde(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> Tuple[float, float, int]:
    """Average / final displacement error over actors whose ground truth is complete.

    pred (A, T, 2), gt (A, T, 2) map-frame positions; mask (A, T) bool, True where ``gt`` is
    known.  Only actors with ``mask`` all True count.  Returns ``(ade, fde, count)``: ADE = mean
    over counted actors of the mean L2 error over the T steps, FDE = mean L2 error at step T-1;
    ``(nan, nan, 0)`` when no actor counts.
    """
    pred = np.asarray(pred, np.float64)
    gt = np.asarray(gt, np.float64)
    mask = np.asarray(mask, bool)
    if pred.shape != gt.shape or pred.ndim != 3 or pred.shape[2] != 2 or mask.shape != pred.shape[:2]:
        raise ValueError(f"ade_fde: expected pred/gt (A, T, 2) and mask (A, T), got "
                         f"{pred.shape}, {gt.shape}, {mask.shape}")
    full = mask.all(axis=1) if mask.shape[1] else np.zeros(mask.shape[0], bool)
    full &= np.isfinite(pred).all(axis=(1, 2)) & np.isfinite(gt).all(axis=(1, 2))
    n = int(full.sum())
    if n == 0:
        return float("nan"), float("nan"), 0
    err = np.linalg.norm(pred[full] - gt[full], axis=2)  # (n, T)
    return float(err.mean(axis=1).mean()), float(err[:, -1].mean()), n


def min_ade_fde(paths: np.ndarray, gt: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per actor, the best of its K predicted paths against the true future.

    paths (A, K, T, 2) map-frame positions, a path with any non-finite point is no path (an actor
    with K_i < K paths has its rows K_i.. NaN); gt (A, T, 2).  Returns ``(min_ade (A,), min_fde
    (A,), best_ade (A,) int64, best_fde (A,) int64)``: min_ade = min over the paths k of the mean
    L2 error over the T steps, min_fde = min over k of the L2 error at step T-1 (each minimum on
    its own: the two may pick different paths), best_* = the k of each minimum (the first on a
    tie); NaN and -1 for an actor without a finite path or with a non-finite ``gt``.
    Example: gt at (1, 0), (2, 0); paths (1, 1), (2, 1) and (1, 0), (2, 2): ADE 1.0 and 1.0,
    FDE 1.0 and 2.0 -> min_ade 1.0 (path 0), min_fde 1.0 (path 0).
    """
    p = np.asarray(paths, np.float64)
    g = np.asarray(gt, np.float64)
    if p.ndim != 4 or p.shape[3] != 2 or g.shape != (p.shape[0], p.shape[2], 2):
        raise ValueError(f"min_ade_fde: expected paths (A, K, T, 2) and gt (A, T, 2), got {p.shape}, {g.shape}")
    a, k = p.shape[:2]
    if k == 0 or p.shape[2] == 0:
        return np.full(a, np.nan), np.full(a, np.nan), np.full(a, -1, np.int64), np.full(a, -1, np.int64)
    err = np.linalg.norm(p - g[:, None], axis=-1)  # (A, K, T)
    ok = np.isfinite(err).all(axis=2)  # (A, K)
    ade = np.where(ok, np.where(ok[..., None], err, 0.0).mean(axis=2), np.inf)
    fde = np.where(ok, err[:, :, -1], np.inf)
    best_ade = np.argmin(ade, axis=1)
    best_fde = np.argmin(fde, axis=1)
    rows = np.arange(a)
    has = ok.any(axis=1)
    return (np.where(has, ade[rows, best_ade], np.nan), np.where(has, fde[rows, best_fde], np.nan),
            np.where(has, best_ade, -1).astype(np.int64), np.where(has, best_fde, -1).astype(np.int64))


def multimodal_errors(paths: np.ndarray, confidences: np.ndarray, gt: np.ndarray,
                      miss_threshold: float = MISS_THRESHOLD) -> Dict[str, np.ndarray]:
    """Per actor the metrics of its K paths with confidences against the true future.

    paths (A, K, T, 2) map-frame positions (a path with a non-finite point, or of confidence 0 or
    NaN, is no path), confidences (A, K) >= 0 (renormalised over each actor's paths), gt (A, T, 2).
    Returns (A,) float64 arrays: ``min_ade``, ``min_fde`` (``min_ade_fde``), ``miss`` 1.0 when
    ``min_fde`` > ``miss_threshold`` else 0.0, ``brier_min_fde`` = min_fde + (1 - p)^2 with p the
    confidence of the minFDE path, ``best_confidence`` = that p; all NaN for an actor without a
    path or with a non-finite ``gt``.  Example: gt ends at (10, 0); paths ending at (10, 3) with
    0.7 and (10, 1) with 0.3: min_fde 1.0, miss 0, brier 1.0 + 0.7^2 = 1.49.
    """
    p = np.asarray(paths, np.float64)
    c = np.asarray(confidences, np.float64)
    if p.ndim != 4 or c.shape != p.shape[:2]:
        raise ValueError(f"multimodal_errors: expected paths (A, K, T, 2) and confidences (A, K), got "
                         f"{p.shape}, {c.shape}")
    usable = np.isfinite(c) & (c > 0) & np.isfinite(p).all(axis=(2, 3))
    p = np.where(usable[:, :, None, None], p, np.nan)
    min_ade, min_fde, _, best = min_ade_fde(p, gt)
    has = best >= 0
    total = np.where(usable, c, 0.0).sum(axis=1)
    conf = np.where(has, np.where(usable, c, 0.0)[np.arange(len(best)), np.maximum(best, 0)]
                    / np.where(total > 0, total, 1.0), np.nan)
    miss = np.where(has, (min_fde > float(miss_threshold)).astype(np.float64), np.nan)
    return {"min_ade": min_ade, "min_fde": min_fde, "miss": miss, "brier_min_fde": min_fde + (1.0 - conf) ** 2,
            "best_confidence": conf}


def path_deviation(paths: np.ndarray, gt: np.ndarray, dt: float,
                   horizons: Sequence[float] = DEVIATION_HORIZONS) -> np.ndarray:
    """Autoware ``perception_online_evaluator``'s predicted-path deviation per object and horizon.

    paths (A, K, T, 2) map-frame positions at t + (k + 1) ``dt`` (a path with a non-finite point
    up to a horizon is no path there), gt (A, T, 2).  Returns (A, H) float64: for horizon h the
    smallest over the paths of the mean L2 error over the steps k with (k + 1) dt <= h; NaN where
    no path, where ``gt`` is not finite on those steps, or where h is beyond the horizon T dt.
    The caller keeps the objects faster than ``MOVING_SPEED``, as the evaluator does.
    """
    p = np.asarray(paths, np.float64)
    g = np.asarray(gt, np.float64)
    if p.ndim != 4 or p.shape[3] != 2 or g.shape != (p.shape[0], p.shape[2], 2):
        raise ValueError(f"path_deviation: expected paths (A, K, T, 2) and gt (A, T, 2), got {p.shape}, {g.shape}")
    a, k, t = p.shape[:3]
    out = np.full((a, len(horizons)), np.nan)
    if k == 0 or t == 0:
        return out
    err = np.linalg.norm(p - g[:, None], axis=-1)  # (A, K, T)
    gt_ok = np.isfinite(g).all(axis=2)  # (A, T)
    for j, h in enumerate(horizons):
        n = int(np.floor(float(h) / float(dt) + 1e-9))
        if n < 1 or n > t:
            continue
        e = err[:, :, :n]
        ok = np.isfinite(e).all(axis=2)  # (A, K)
        mean = np.where(ok, np.where(ok[..., None], e, 0.0).mean(axis=2), np.inf)
        best = mean.min(axis=1)
        out[:, j] = np.where(ok.any(axis=1) & gt_ok[:, :n].all(axis=1), best, np.nan)
    return out


def trajectory_headings(positions: np.ndarray, yaw0: Optional[np.ndarray] = None) -> np.ndarray:
    """Heading per actor and step from the predicted motion.

    positions (A, T, 2) -> (A, T) radians: ``geometry.motion_headings`` of the displacements
    (step t from step t-1 to t, step 0 from step 0 to 1) with ``MIN_MOTION``: where an actor
    moves less the previous heading is kept; before any motion ``yaw0`` (A,) (current yaw).
    """
    p = np.asarray(positions, np.float64)
    a, t = p.shape[:2]
    d = np.zeros((a, t, 2))
    if t > 1:
        d[:, 1:] = p[:, 1:] - p[:, :-1]
        d[:, 0] = d[:, 1]
    return motion_headings(d, MIN_MOTION, yaw0)


def along_cross_errors(pred: np.ndarray, gt: np.ndarray,
                       yaw0: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Error of ``pred`` against ``gt`` along and across the true direction of travel.

    pred, gt (A, T, 2) map-frame positions; yaw0 (A,) current yaw (the direction before the true
    path moves).  The direction of travel at step t is the true path's heading there
    (``trajectory_headings`` of ``gt``: from step t-1 to t, the last step at least ``MIN_MOTION``
    long where it moves less, ``yaw0`` before it moves).  Returns ``(along, cross)`` (A, T) in
    metres: along = (pred - gt) . u with u the unit direction of travel, positive ahead of the true
    position (overshoot), negative behind it (short); cross = (pred - gt) . n with n = u turned by
    +90 degrees, positive to the left of the true direction of travel, negative to its right.
    """
    pred = np.asarray(pred, np.float64)
    gt = np.asarray(gt, np.float64)
    if pred.shape != gt.shape or pred.ndim != 3 or pred.shape[2] != 2:
        raise ValueError(f"along_cross_errors: expected pred and gt (A, T, 2), got {pred.shape}, {gt.shape}")
    heading = trajectory_headings(gt, yaw0)  # (A, T)
    ux, uy = np.cos(heading), np.sin(heading)
    d = pred - gt
    return d[..., 0] * ux + d[..., 1] * uy, d[..., 1] * ux - d[..., 0] * uy


def actor_discs(length: float, width: float) -> Tuple[np.ndarray, float]:
    """Disc cover of an actor box: (offsets along the heading (n,), radius).

    Radius r = width / 2; n = ceil(length / width) discs (at least 1) spread evenly so the first
    and last disc touch the box's front and rear (centres from -(L/2 - r) to +(L/2 - r)).
    Example: 4.5 x 1.8 -> r = 0.9, 3 discs at -1.35, 0, +1.35.
    """
    length, width = float(length), float(width)
    r = max(width, 1e-3) / 2.0
    n = max(1, int(math.ceil(length / max(width, 1e-3) - 1e-9)))
    half = max(length / 2.0 - r, 0.0)
    offsets = np.linspace(-half, half, n) if n > 1 else np.zeros(1)
    return offsets, r


def collision_rate(positions: np.ndarray, sizes: np.ndarray, scene_ids: Sequence[int],
                   yaw0: Optional[np.ndarray] = None, valid: Optional[np.ndarray] = None) -> float:
    """Fraction of (valid) actors whose predicted trajectory collides with another actor's.

    positions (A, T, 2) predicted map-frame positions; sizes (A, 2) (length, width);
    scene_ids (A,) — only actors of the same scene can collide; yaw0 (A,) current yaw used for
    headings until an actor moves (``trajectory_headings``); valid (A,) bool, the actors counted
    (e.g. those with a full 6 s future; default all) — collisions are checked against every actor
    of the scene (``collision_flags``).  Returns ``nan`` when no actor is counted.
    """
    valid = np.ones(np.shape(positions)[0], bool) if valid is None else np.asarray(valid, bool)
    if not valid.any():
        return float("nan")
    return float(collision_flags(positions, sizes, scene_ids, yaw0)[valid].mean())


def collision_flags(positions: np.ndarray, sizes: np.ndarray, scene_ids: Sequence[int],
                    yaw0: Optional[np.ndarray] = None) -> np.ndarray:
    """(A,) bool: the actor's predicted trajectory collides with another actor's of its scene.

    Inputs as ``collision_rate``.  Geometry: ``actor_discs`` along the heading at each step; a
    collision is any overlap of two actors' discs at the same step; actors with non-finite
    positions collide with nobody.
    """
    p = np.asarray(positions, np.float64)
    sizes = np.asarray(sizes, np.float64)
    scene_ids = np.asarray(scene_ids)
    a = p.shape[0]
    if p.ndim != 3 or p.shape[2] != 2 or sizes.shape != (a, 2) or scene_ids.shape != (a,):
        raise ValueError(f"collision_flags: expected positions (A, T, 2), sizes (A, 2), scene_ids (A,), "
                         f"got {p.shape}, {sizes.shape}, {scene_ids.shape}")
    if a == 0:
        return np.zeros(0, bool)
    heading = trajectory_headings(p, yaw0)  # (A, T)
    # discs per actor, padded to the largest count: centres (A, T, D, 2), radius (A,), used (A, D)
    covers = [actor_discs(l, w) for l, w in sizes]
    dmax = max(len(o) for o, _ in covers) if covers else 1
    off = np.zeros((a, dmax))
    used = np.zeros((a, dmax), bool)
    rad = np.zeros(a)
    for i, (o, r) in enumerate(covers):
        off[i, :len(o)] = o
        used[i, :len(o)] = True
        rad[i] = r
    direction = np.stack([np.cos(heading), np.sin(heading)], axis=-1)  # (A, T, 2)
    centres = p[:, :, None, :] + off[:, None, :, None] * direction[:, :, None, :]
    collided = np.zeros(a, bool)
    for s in np.unique(scene_ids):
        idx = np.nonzero(scene_ids == s)[0]
        if len(idx) < 2:
            continue
        c = centres[idx]  # (n, T, D, 2)
        u = used[idx]
        r = rad[idx]
        limit = r[:, None] + r[None, :]  # (n, n)
        pair_used = u[:, None, :, None] & u[None, :, None, :]  # (n, n, D, D)
        hit = np.zeros((len(idx), len(idx)), bool)
        for k in range(p.shape[1]):
            ck = c[:, k]  # (n, D, 2)
            diff = ck[:, None, :, None, :] - ck[None, :, None, :, :]  # (n, n, D, D, 2)
            dist = np.sqrt((diff ** 2).sum(-1))
            close = (dist < limit[:, :, None, None]) & pair_used
            hit |= close.any(axis=(2, 3))
        np.fill_diagonal(hit, False)
        finite = np.isfinite(c).all(axis=(1, 2, 3))
        hit &= finite[:, None] & finite[None, :]
        collided[idx] = hit.any(axis=1)
    return collided


def classification_report(y_true: Sequence[int], y_pred: Sequence[int], names: Sequence[str]) -> Dict:
    """Accuracy, per-class precision / recall / F1 / support and the confusion matrix.

    y_true, y_pred (N,) class indices into ``names``; entries with ``y_true < 0`` (unlabelled) are
    ignored.  Returns ``{"count", "accuracy", "per_class": {name: {precision, recall, f1,
    support}}, "macro_f1", "confusion": [[...]] (rows = true, columns = predicted), "names"}``.
    F1 = 2 TP / (2 TP + FP + FN).  Undefined ratios (precision without predictions, recall
    without support, F1 of a class absent from both) are ``nan``; ``macro_f1`` averages F1 over
    classes with support; accuracy is ``nan`` for N = 0.
    """
    y_true = np.asarray(y_true, np.int64).reshape(-1)
    y_pred = np.asarray(y_pred, np.int64).reshape(-1)
    if y_true.shape != y_pred.shape:
        raise ValueError(f"classification_report: y_true {y_true.shape} and y_pred {y_pred.shape} differ")
    k = len(names)
    keep = y_true >= 0
    y_true, y_pred = y_true[keep], y_pred[keep]
    if len(y_true) and (y_true.max() >= k or y_pred.min() < 0 or y_pred.max() >= k):
        raise ValueError(f"classification_report: labels outside 0..{k - 1}")
    conf = np.zeros((k, k), np.int64)
    np.add.at(conf, (y_true, y_pred), 1)
    per: Dict[str, Dict[str, float]] = {}
    f1s: List[float] = []
    for i, name in enumerate(names):
        tp = float(conf[i, i])
        support = int(conf[i].sum())
        predicted = float(conf[:, i].sum())
        precision = tp / predicted if predicted else float("nan")
        recall = tp / support if support else float("nan")
        fp, fn = predicted - tp, support - tp
        f1 = 2 * tp / (2 * tp + fp + fn) if (2 * tp + fp + fn) else float("nan")
        per[str(name)] = {"precision": precision, "recall": recall, "f1": f1, "support": support}
        if support:
            f1s.append(f1)
    n = int(len(y_true))
    return {
        "count": n,
        "accuracy": float(np.trace(conf) / n) if n else float("nan"),
        "per_class": per,
        "macro_f1": float(np.mean(f1s)) if f1s else float("nan"),
        "confusion": conf.tolist(),
        "names": [str(x) for x in names],
    }


def finite_or_none(x):
    """JSON helper: float(x) when finite, else None (JSON has no NaN)."""
    if isinstance(x, dict):
        return {k: finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_or_none(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    return x
