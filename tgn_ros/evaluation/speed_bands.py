"""Displacement errors by speed band, with the along- and cross-track error at the last step.

Every job that scores trajectories (``tgn evaluate``, ``tgn real-eval``, ``tgn replay --metrics``)
splits its samples by the actor's speed at the prediction time t into ``SPEED_BANDS`` (m/s,
lower edge included, upper edge excluded: 0-1, 1-3, 3-6, 6-10, 10-15, >= 15) and reports per band
and model (``ALL_SPEEDS`` = every band together):

* ``n``, ``ade``, ``fde`` (m) and ``error_by_step`` (T,) (the mean error at each horizon step);
  for a predictor with several paths, its best of paths (``best_path_errors``): minADE, minFDE,
  the steps of each sample's min-ADE path, along / cross of its min-FDE path;
* ``along`` / ``along_abs``: signed mean / mean absolute error at the last step along the true
  direction of travel (``tgn_ros.metrics.along_cross_errors``; negative = short of the true
  position, positive = beyond it);
* ``cross`` / ``cross_abs``: the same across it (positive = left of the true path);
* where the job knows the map (``tgn real-eval``): ``off_lane`` / ``off_lane_true``, the share of
  the model's / the true paths whose last point lies off every vehicle lane
  (``tgn_ros.evaluation.lane_departure``; NaN elsewhere).

Which speed: the job says (``tgn real-eval`` and ``tgn replay``: from the true positions at
t - 0.5 s and t, the velocity of the constant-velocity baseline; ``tgn evaluate``: the input's
current velocity, the one its constant-velocity model extrapolates).
"""
from __future__ import annotations

import math
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from ..metrics import along_cross_errors, min_ade_fde

SPEED_BANDS: Tuple[Tuple[float, float], ...] = ((0.0, 1.0), (1.0, 3.0), (3.0, 6.0), (6.0, 10.0), (10.0, 15.0),
                                                (15.0, math.inf))
ALL_SPEEDS = "all speeds"


def band_label(lo: float, hi: float) -> str:
    """``"1-3"``, or ``">= 15"`` for the open top band."""
    return f">= {lo:g}" if not math.isfinite(hi) else f"{lo:g}-{hi:g}"


BAND_LABELS: Tuple[str, ...] = tuple(band_label(lo, hi) for lo, hi in SPEED_BANDS)


def speed_band(speed: np.ndarray) -> np.ndarray:
    """(S,) speeds (m/s) -> (S,) int64 index into ``SPEED_BANDS``; -1 for a negative or non-finite speed."""
    v = np.asarray(speed, np.float64).reshape(-1)
    out = np.full(v.shape, -1, np.int64)
    for k, (lo, hi) in enumerate(SPEED_BANDS):
        out[(v >= lo) & (v < hi)] = k
    return out


def sample_errors(pred: np.ndarray, gt: np.ndarray, yaw0: Optional[np.ndarray] = None
                  ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """pred, gt (S, T, 2) map frame, yaw0 (S,) -> (error (S, T), along (S,), cross (S,)): the
    displacement error at every step and its along- / cross-track parts at the last step."""
    pred = np.asarray(pred, np.float64)
    gt = np.asarray(gt, np.float64)
    err = np.linalg.norm(pred - gt, axis=-1)
    if pred.shape[0] == 0 or pred.shape[1] == 0:
        return err, np.zeros(pred.shape[0]), np.zeros(pred.shape[0])
    along, cross = along_cross_errors(pred, gt, yaw0)
    return err, along[:, -1], cross[:, -1]


def best_path_errors(paths: np.ndarray, gt: np.ndarray, yaw0: Optional[np.ndarray] = None
                     ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The best of several paths: paths (S, K, T, 2) (NaN-padded), gt (S, T, 2), yaw0 (S,) ->
    (error (S, T) of each sample's min-ADE path, along (S,) and cross (S,) at the last step of its
    min-FDE path, final (S,) its minFDE), ``tgn_ros.metrics.min_ade_fde``; ``error_summary`` takes
    ``final`` for the FDE.  A sample without a finite path: NaN."""
    paths = np.asarray(paths, np.float64)
    gt = np.asarray(gt, np.float64)
    _, min_fde, best_ade, best_fde = min_ade_fde(paths, gt)
    rows = np.arange(paths.shape[0])
    pick = lambda k: np.where((k >= 0)[:, None, None], paths[rows, np.maximum(k, 0)], np.nan)  # (S, T, 2)
    err, _, _ = sample_errors(pick(best_ade), gt, yaw0)
    _, along, cross = sample_errors(pick(best_fde), gt, yaw0)
    return err, along, cross, min_fde


def error_summary(err: np.ndarray, along: np.ndarray, cross: np.ndarray, off_lane: Optional[np.ndarray] = None,
                  off_lane_true: Optional[np.ndarray] = None, final: Optional[np.ndarray] = None) -> Dict[str, object]:
    """``{n, ade, fde, along, along_abs, cross, cross_abs, error_by_step, off_lane, off_lane_true}``
    of the rows of ``sample_errors``' result (or ``best_path_errors``': ``final`` (S,), the error
    at the last step that gives the FDE instead of ``err[:, -1]``); ``off_lane`` / ``off_lane_true``
    (S,) bool: the model's / the true path's last point off every vehicle lane (NaN shares without
    them; NaN and an empty list without rows)."""
    err = np.asarray(err, np.float64)
    n = int(err.shape[0])
    nan = float("nan")
    share = lambda x: float(np.mean(x)) if x is not None and n else nan
    if n == 0:
        return {"n": 0, "ade": nan, "fde": nan, "along": nan, "along_abs": nan, "cross": nan, "cross_abs": nan,
                "error_by_step": [], "off_lane": nan, "off_lane_true": nan}
    along = np.asarray(along, np.float64)
    cross = np.asarray(cross, np.float64)
    last = err[:, -1] if final is None else np.asarray(final, np.float64)
    return {"n": n, "ade": float(err.mean()), "fde": float(last.mean()),
            "along": float(along.mean()), "along_abs": float(np.abs(along).mean()),
            "cross": float(cross.mean()), "cross_abs": float(np.abs(cross).mean()),
            "error_by_step": err.mean(axis=0).tolist(), "off_lane": share(off_lane), "off_lane_true": share(off_lane_true)}


def band_metrics(errors: Mapping[str, Tuple[np.ndarray, np.ndarray, np.ndarray]], speed: np.ndarray,
                 mask: Optional[np.ndarray] = None, off_lane: Optional[Mapping[str, np.ndarray]] = None,
                 off_lane_true: Optional[np.ndarray] = None) -> Dict[str, Dict[str, Dict[str, object]]]:
    """{band label: {model: ``error_summary``}}, ``ALL_SPEEDS`` first, then ``BAND_LABELS``.

    errors: {model: ``sample_errors`` (or ``best_path_errors``) result on the same S samples}; speed (S,) m/s at t;
    mask (S,) bool, the samples to score (default all); off_lane {model: (S,) bool} and
    off_lane_true (S,) bool: last points off every vehicle lane (``lane_departure.off_lane``)."""
    band = speed_band(speed)
    sel = np.ones(band.shape, bool) if mask is None else np.asarray(mask, bool)
    off = off_lane or {}
    pick = lambda x, rows: None if x is None else np.asarray(x, bool)[rows]
    out: Dict[str, Dict[str, Dict[str, object]]] = {}
    for label, rows in [(ALL_SPEEDS, sel)] + [(lab, sel & (band == k)) for k, lab in enumerate(BAND_LABELS)]:
        out[label] = {model: error_summary(e[0][rows], e[1][rows], e[2][rows], pick(off.get(model), rows),
                                           pick(off_lane_true, rows), e[3][rows] if len(e) > 3 else None)
                      for model, e in errors.items()}
    return out


def _f(x: object, digits: int = 2) -> str:
    return f"{x:.{digits}f}" if isinstance(x, (float, int)) and math.isfinite(x) else ""


def _pct(x: object) -> str:
    return _f(100 * x, 1) if isinstance(x, float) and math.isfinite(x) else ""


def _rel(x: object, ref: object) -> str:
    if isinstance(x, float) and isinstance(ref, float) and math.isfinite(x) and math.isfinite(ref) and ref > 0:
        return f"{100 * (x / ref - 1):+.1f} %"
    return ""


def band_table(by_subset: Mapping[str, Mapping[str, Mapping[str, Mapping[str, object]]]], speed_words: str,
               reference: str = "constant velocity", models: Optional[Sequence[str]] = None) -> List[str]:
    """Markdown lines: a row per subset, speed band (with samples) and model, ``reference`` (CV)
    beside it on the same samples.

    by_subset: {subset: ``band_metrics`` result}; speed_words: which speed the bands are of (in
    the header); models: the rows (default every model but ``reference``; the reference alone
    when it is the only one).  A column of the off-lane shares where the summaries hold them."""
    with_lanes = any(isinstance(r.get("off_lane"), float) and math.isfinite(r["off_lane"])
                     for bands in by_subset.values() for rows in bands.values() for r in rows.values())
    lines = [f"| subset | {speed_words} | model | samples | ADE / FDE (m) | CV ADE / FDE (m) | ADE vs CV | FDE vs CV "
             "| along-track at 6 s, mean / abs (m) | CV along | cross-track at 6 s, mean / abs (m) | CV cross |"
             + (" ends off lane at 6 s, % (CV, true path) |" if with_lanes else ""),
             "|---|---|---|---|---|---|---|---|---|---|---|---|" + ("---|" if with_lanes else "")]
    for subset, bands in by_subset.items():
        for band, rows in bands.items():
            names = [m for m in (models if models is not None else rows) if m in rows and m != reference] \
                or [m for m in rows if m == reference]
            ref = rows.get(reference)
            for m in names:
                r = rows[m]
                if not r["n"]:
                    continue
                cv = ref if ref is not None and ref["n"] else None
                pair = lambda d, a, b, k=2: f"{_f(d[a], k)} / {_f(d[b], k)}" if d is not None else ""
                lines.append(
                    f"| {subset} | {band} | {m} | {r['n']} | {pair(r, 'ade', 'fde', 3)} | {pair(cv, 'ade', 'fde', 3)} | "
                    f"{_rel(r['ade'], cv['ade']) if cv and m != reference else ''} | "
                    f"{_rel(r['fde'], cv['fde']) if cv and m != reference else ''} | "
                    f"{pair(r, 'along', 'along_abs')} | {pair(cv, 'along', 'along_abs')} | "
                    f"{pair(r, 'cross', 'cross_abs')} | {pair(cv, 'cross', 'cross_abs')} |"
                    + (f" {_pct(r['off_lane'])} ({_pct(cv['off_lane']) if cv else ''}, {_pct(r['off_lane_true'])}) |"
                       if with_lanes else ""))
    return lines
