"""Metrics of every model on the subsets of a ``SampleSet`` (one table: model rows, subset blocks).

Subsets (of the scored samples):

* ``all`` vehicles;
* ``moving``: speed at t above ``MOVING_SPEED`` (1 m/s);
* ``stationary``: the true future stays within ``STATIONARY_RADIUS`` (0.5 m) of the position at t
  for the whole horizon; besides ADE / FDE it reports the share of samples predicted within
  ``STATIONARY_HIT`` (1 m) at the last step;
* ``speed change``: |mean future speed - mean past speed| >= ``TARGET_SPEED_CHANGE`` (5 m/s), the
  target rule of ``tgn evaluate`` (``tgn_ros.evaluation.batch_metrics``);
* ``near element, moving``: moving and within ``ELEMENT_RADIUS`` (25 m) of a traffic element.

A predictor with several paths (``SampleSet.paths``: the map-based one) gets its best of paths as a
row of its own: minADE / minFDE (``tgn_ros.metrics.min_ade_fde``), within 1 m = minFDE <= 1 m, no
collision rate (no single path to collide).

Collision rate per subset: the share of the subset's samples whose predicted path collides with
another predicted path of the same cycle (``tgn_ros.metrics.collision_flags``; every predicted
actor of the cycle takes part).

By speed band (``subset_band_metrics``): every subset split by the speed at t (``SampleSet.speed``,
from the true positions at t - dt and t) into the bands of ``tgn_ros.evaluation.speed_bands``,
with the along- and cross-track error at the last step.
"""
from __future__ import annotations

from typing import Dict, List, Mapping, Optional, Sequence

import numpy as np

from ..metrics import ade_fde, collision_flags, min_ade_fde
from .batch_metrics import TARGET_SPEED_CHANGE
from .samples import SampleSet
from .lane_departure import TRUE_PATH, off_lane
from .speed_bands import band_metrics, best_path_errors, sample_errors

MOVING_SPEED = 1.0
STATIONARY_RADIUS = 0.5
STATIONARY_HIT = 1.0
ELEMENT_RADIUS = 25.0
SUBSETS = ("all", "moving", "stationary", "speed change", "near element, moving")


def subset_masks(s: SampleSet) -> Dict[str, np.ndarray]:
    moving = s.speed > MOVING_SPEED
    return {
        "all": s.scored.copy(),
        "moving": s.scored & moving,
        "stationary": s.scored & (s.max_displacement <= STATIONARY_RADIUS),
        "speed change": s.scored & (s.speed_change >= TARGET_SPEED_CHANGE),
        "near element, moving": s.scored & moving & (s.element_distance <= ELEMENT_RADIUS),
    }


def subset_metrics(s: SampleSet, with_collisions: bool = True) -> Dict[str, Dict[str, Dict[str, float]]]:
    """{subset: {model: {n, ade, fde, collision_rate, within_1m}}} (NaN where a subset is empty)."""
    masks = subset_masks(s)
    # collisions are checked against every actor of the cycle: one pass per model, then per subset
    collided = {model: collision_flags(pred, s.sizes, s.scene, yaw0=s.yaw0) for model, pred in s.pred.items()} \
        if with_collisions else {}
    out: Dict[str, Dict[str, Dict[str, float]]] = {}
    for name, m in masks.items():
        out[name] = {}
        for model, pred in s.pred.items():
            full = np.ones(pred.shape[:2], bool)
            if m.any():
                ade, fde, n = ade_fde(pred[m], s.gt[m], full[m])
                fe = np.hypot(*(pred[m][:, -1] - s.gt[m][:, -1]).T)
                within = float((fe <= STATIONARY_HIT).mean())
                cr = float(collided[model][m].mean()) if with_collisions else float("nan")
            else:
                ade = fde = within = cr = float("nan")
                n = 0
            out[name][model] = {"n": int(n), "ade": ade, "fde": fde, "collision_rate": cr, "within_1m": within}
        for model, paths in s.paths.items():
            made, mfde, _, _ = min_ade_fde(paths[m], s.gt[m])
            ok = np.isfinite(made)
            out[name][model] = {"n": int(ok.sum()), "ade": float(made[ok].mean()) if ok.any() else float("nan"),
                                "fde": float(mfde[ok].mean()) if ok.any() else float("nan"),
                                "collision_rate": float("nan"),
                                "within_1m": float((mfde[ok] <= STATIONARY_HIT).mean()) if ok.any() else float("nan")}
    return out


def subset_band_metrics(s: SampleSet, lane_distances: Optional[Mapping[str, np.ndarray]] = None
                        ) -> Dict[str, Dict[str, Dict[str, Dict[str, object]]]]:
    """{subset: {speed band: {model: ``speed_bands.error_summary``}}} of every model and baseline;
    ``lane_distances``: ``lane_departure.end_lane_distances`` of ``s`` (the off-lane shares)."""
    errors = {model: sample_errors(pred, s.gt, s.yaw0) for model, pred in s.pred.items()}
    errors.update({model: best_path_errors(paths, s.gt, s.yaw0) for model, paths in s.paths.items()})
    off = off_lane(lane_distances) if lane_distances is not None else {}
    true_off = off.pop(TRUE_PATH, None)
    return {name: band_metrics(errors, s.speed, m, off or None, true_off) for name, m in subset_masks(s).items()}


def _f(x: float, digits: int = 3) -> str:
    return "" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def markdown_table(metrics: Dict[str, Dict[str, Dict[str, float]]], reference: str = "constant velocity") -> List[str]:
    """Markdown lines: one block per subset, a row per model, ADE / FDE change against ``reference``."""
    lines = ["| subset | model | samples | ADE (m) | FDE (m) | ADE vs CV | FDE vs CV | CR % | within 1 m at 6 s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for subset, rows in metrics.items():
        ref = rows.get(reference, {})
        for model, r in rows.items():
            rel = []
            for k in ("ade", "fde"):
                if model != reference and ref.get(k) and np.isfinite(ref.get(k, np.nan)) and np.isfinite(r[k]):
                    rel.append(f"{100 * (r[k] / ref[k] - 1):+.1f} %")
                else:
                    rel.append("")
            within = _f(100 * r["within_1m"], 1) if subset == "stationary" else ""
            lines.append(f"| {subset} | {model} | {r['n']} | {_f(r['ade'])} | {_f(r['fde'])} | {rel[0]} | {rel[1]} | "
                         f"{_f(100 * r['collision_rate'], 2)} | {within} |")
    return lines


CLASS_SUBSETS = ("all", "moving")


def class_table(by_class: Mapping[str, SampleSet], models: Sequence[str],
                reference: str = "constant velocity") -> List[str]:
    """Markdown lines: per object class (``by_class``: row name -> its ``SampleSet``) and subset
    (``CLASS_SUBSETS``), a row per model of ``models`` with ADE / FDE against ``reference``;
    classes without samples are left out (without any: one line saying so)."""
    lines = ["| class | subset | model | samples | ADE (m) | FDE (m) | ADE vs CV | FDE vs CV |",
             "|---|---|---|---|---|---|---|---|"]
    for cls, s in by_class.items():
        metrics = subset_metrics(s, with_collisions=False)
        for subset in CLASS_SUBSETS:
            rows = metrics[subset]
            ref = rows.get(reference, {})
            for model in models:
                r = rows.get(model)
                if r is None or not r["n"]:
                    continue
                rel = [f"{100 * (r[k] / ref[k] - 1):+.1f} %" if model != reference and ref.get(k) and np.isfinite(ref[k])
                       and np.isfinite(r[k]) else "" for k in ("ade", "fde")]
                lines.append(f"| {cls} | {subset} | {model} | {r['n']} | {_f(r['ade'])} | {_f(r['fde'])} | {rel[0]} | "
                             f"{rel[1]} |")
    if len(lines) == 2:
        return [f"No {' or '.join(by_class) or 'other'} track with a full 6 s future."]
    return lines
