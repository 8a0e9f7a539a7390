"""The field's metrics of several futures per actor, for every predictor of every job.

``multimodal_summary(paths, confidences, gt, speed, dt)`` over S samples (paths (S, K, T, 2) with
confidences (S, K), most likely first; a single-path predictor is K = 1 with confidence 1):

* ``ade`` / ``fde``: the most likely path's (the first);
* ``min_ade`` / ``min_fde``: the best of the K paths (``tgn_ros.metrics.min_ade_fde``);
* ``miss_rate``: the share of samples with no path within ``MISS_THRESHOLD`` (2 m) of the truth
  at the last step (6 s);
* ``brier_min_fde``: minFDE + (1 - p)^2, p the confidence of the minFDE path (Argoverse 2);
* ``deviation``: Autoware ``perception_online_evaluator``'s predicted-path deviation, per horizon
  of ``DEVIATION_HORIZONS`` (1, 2, 3, 5 s) the mean over the samples faster than ``MOVING_SPEED``
  (1 m/s, ``speed`` at t) of the smallest mean error of a path up to that horizon
  (``tgn_ros.metrics.path_deviation``), ``deviation_count`` those samples;
* ``count`` the samples with a path and a full true future, ``k`` the most paths of a sample.

``sample_multimodal(samples, dt)``: the summary of every predictor of a ``SampleSet`` on its
scored rows (a K-mode model with its modes, ``samples.best_of``; the map-based baseline with its
paths and confidences; the kinematic baselines K = 1); ``multimodal_rows``: Markdown rows.
"""
from __future__ import annotations

import math
from typing import Dict, List, Mapping, Optional

import numpy as np

from ..metrics import DEVIATION_HORIZONS, MOVING_SPEED, multimodal_errors, path_deviation
from .map_baseline import MAP_BASED, MAP_BASED_BEST
from .samples import SampleSet, best_of


def _mean(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else math.nan


def multimodal_summary(paths: np.ndarray, confidences: np.ndarray, gt: np.ndarray, speed: np.ndarray,
                       dt: float) -> Dict[str, object]:
    """Module docstring: paths (S, K, T, 2), confidences (S, K), gt (S, T, 2), speed (S,) m/s."""
    p = np.asarray(paths, np.float64)
    c = np.asarray(confidences, np.float64)
    g = np.asarray(gt, np.float64)
    usable = np.isfinite(c) & (c > 0)
    e = multimodal_errors(p, c, g)
    ok = np.isfinite(e["min_ade"])
    first = np.linalg.norm(p[:, 0] - g, axis=-1) if len(p) else np.zeros((0, g.shape[1]))  # (S, T)
    first_ok = ok & np.isfinite(first).all(axis=1)
    moving = ok & (np.asarray(speed, np.float64) > MOVING_SPEED)
    dev = path_deviation(np.where(usable[:, :, None, None], p, np.nan)[moving], g[moving], dt)
    return {"count": int(ok.sum()), "k": int(usable.sum(axis=1).max()) if len(c) else 0,
            "ade": _mean(first[first_ok].mean(axis=1)) if first_ok.any() else math.nan,
            "fde": _mean(first[first_ok, -1]) if first_ok.any() else math.nan,
            "min_ade": _mean(e["min_ade"]), "min_fde": _mean(e["min_fde"]), "miss_rate": _mean(e["miss"]),
            "brier_min_fde": _mean(e["brier_min_fde"]),
            "deviation": {f"{h:g}s": _mean(dev[:, j]) for j, h in enumerate(DEVIATION_HORIZONS)},
            "deviation_count": int(moving.sum())}


def sample_multimodal(s: SampleSet, dt: float) -> Dict[str, Dict[str, object]]:
    """{predictor name (``s.pred``'s): ``multimodal_summary``} on the scored rows of ``s``."""
    out: Dict[str, Dict[str, object]] = {}
    rows = np.flatnonzero(s.scored)
    for name, pred in s.pred.items():
        several = MAP_BASED_BEST if name == MAP_BASED else best_of(name)
        if several in s.paths and several in s.confidences:
            paths, conf = s.paths[several][rows], s.confidences[several][rows]
        else:
            paths, conf = pred[rows][:, None], np.ones((len(rows), 1))
        out[name] = multimodal_summary(paths, conf, s.gt[rows], s.speed[rows], dt)
    return out


def _f(x, digits: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def multimodal_rows(results: Mapping[str, Optional[Mapping[str, object]]]) -> List[str]:
    """Markdown table of ``multimodal_summary`` results {predictor name: summary} (None: left out)."""
    hs = [f"{h:g}s" for h in DEVIATION_HORIZONS]
    lines = ["| predictor | K | n | ADE (m) | FDE (m) | minADE_K (m) | minFDE_K (m) | miss rate (%) | brier-minFDE (m) | "
             + " | ".join(f"deviation {h} (m)" for h in hs) + " |",
             "|---" * (9 + len(hs)) + "|"]
    for name, r in results.items():
        if not r:
            continue
        dev = r["deviation"]
        miss = r["miss_rate"]
        lines.append(f"| {name} | {r['k']} | {r['count']} | {_f(r['ade'])} | {_f(r['fde'])} | {_f(r['min_ade'])} | "
                     f"{_f(r['min_fde'])} | {_f(100 * miss if math.isfinite(miss) else miss, 1)} | "
                     f"{_f(r['brier_min_fde'])} | " + " | ".join(_f(dev[h]) for h in hs) + " |")
    return lines
