"""Metrics of replayed prediction cycles against a recording's ground truth (``tgn replay
--metrics``, ``tgn demo``), with constant velocity on the same samples.

For the predicted actors of every cycle (``tgn_ros.evaluation.samples``):

* ADE / FDE over the horizon (6 s) for actors whose true future exists at every step
  (``tgn_ros.metrics.ade_fde``; true positions by ``tgn_ros.training.dataset.interpolate_track``, the
  rule of the training labels);
* collision rate of the predicted trajectories, same actors (``tgn_ros.metrics.collision_rate``,
  sizes from the observation, scenes = cycles);
* the same three for constant velocity from the true positions at t and t - 0.5 s
  (``tgn_ros.evaluation.kinematic``), so a user sees whether the model beats it;
* with the map (``compute_metrics(..., map_data=)``): the same for the map-based baseline (Autoware's
  ``map_based_prediction`` from the same positions, ``tgn_ros.evaluation.map_baseline``): its most
  likely path (``map_based``) and the best of its paths (``map_based_best``: minADE / minFDE);
* ADE / FDE and the along- / cross-track error at 6 s of all of them by speed band (the speed at t from
  the true positions at t - 0.5 s and t; ``tgn_ros.evaluation.speed_bands``; ``speed_bands``);
* interaction accuracy of actor -> actor edges against the autolabels of the true tracks
  (unlabelled edges skipped): v1 (``tgn_ros.interactions.autolabel.label_interactions``, current + 6 s
  future; ``interactions``) and v2 (``tgn_ros.interactions.autolabel_v2.label_interactions_v2``, the
  current pose and heading + the ``LOOKAHEAD`` window where the recording has the tracks;
  ``interactions_v2``), the same predicted labels scored against both;
* reverse-pair consistency (``reverse_pairs``): of the actor pairs with an edge each way, the
  share whose two published labels are converses (i GOING j <=> j YIELDING i, IGNORING both ways),
  as the decision rules promise;
* hidden-light state accuracy: lights that were UNKNOWN in the input, predicted state vs the true
  state at the cycle stamp;
* several futures (``multimodal``, ``tgn_ros.evaluation.multimodal``): the model (a K-mode model's
  modes, else K = 1), constant velocity (K = 1) and, with the map, ``map_based`` (its paths and
  confidences): minADE_K / minFDE_K, miss rate, brier-minFDE, Autoware's path deviation at 1, 2, 3,
  5 s; a K-mode model also gets ``model_best`` (minADE / minFDE of its modes) beside ``map_based_best``.
"""
from __future__ import annotations

import json
import math
import os
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..interactions.autolabel import LABEL_VERSIONS
from ..interactions.autolabel_v2 import LOOKAHEAD, label_version_interactions
from ..metrics import ade_fde, classification_report, collision_rate, finite_or_none, min_ade_fde
from ..paths import display_path
from ..predictions import Predictions
from ..scene.map_format import MapData
from ..types import INTERACTION_NAMES, LIGHT_CLASS_NAMES, LightState
from .ground_truth import GroundTruth
from .map_baseline import MAP_BASED, MAP_BASED_BEST, MAP_BASELINES, map_predictor
from .multimodal import multimodal_rows, sample_multimodal
from .samples import DEFAULT_SIZE, SampleSet, best_of, collect_samples
from .speed_bands import band_metrics, band_table, best_path_errors, sample_errors

MODEL = "model"
REFERENCE = "constant velocity"
#: label version -> key of its interaction report in ``compute_metrics``' result
REPORT_KEYS = {"v1": "interactions", "v2": "interactions_v2"}


def trajectory_metrics(predictions: Sequence[Predictions], gt: GroundTruth) -> Dict[str, Dict[str, float]]:
    """{"model" | "constant velocity": {ade, fde, collision_rate, count}} on the same samples."""
    return sample_metrics(collect_samples(predictions, gt, MODEL))


def _map_samples(predictions: Sequence[Predictions], gt: GroundTruth, map_data: Optional[MapData]) -> SampleSet:
    """``collect_samples`` of the model's cycles, with the map-based baseline when ``map_data`` is given."""
    if map_data is None or not predictions:
        return collect_samples(predictions, gt, MODEL)
    p = predictions[0]
    horizon = p.positions.shape[1] if p.positions.ndim == 3 else 12
    return collect_samples(predictions, gt, MODEL, map_predictor=map_predictor(map_data, horizon, p.dt))


def band_split(s: SampleSet) -> Dict[str, Dict[str, Dict[str, object]]]:
    """{speed band: {"model" | "constant velocity" (| the map-based rows where ``s`` has them):
    ``speed_bands.error_summary``}} of the scored samples."""
    errors = {name: sample_errors(s.pred[name], s.gt, s.yaw0) for name in (MODEL, REFERENCE, MAP_BASED)
              if name in s.pred}
    errors.update({name: best_path_errors(p, s.gt, s.yaw0) for name, p in s.paths.items()})
    return band_metrics(errors, s.speed, s.scored)


def sample_metrics(s: SampleSet) -> Dict[str, Dict[str, float]]:
    """``trajectory_metrics`` of the samples ``s`` (and the map-based rows where ``s`` has them;
    the best of paths without a collision rate)."""
    out = {}
    for name, paths in s.paths.items():
        made, mfde, _, _ = min_ade_fde(paths[s.scored], s.gt[s.scored])
        ok = np.isfinite(made)
        out[name] = {"ade": float(made[ok].mean()) if ok.any() else float("nan"),
                     "fde": float(mfde[ok].mean()) if ok.any() else float("nan"),
                     "collision_rate": float("nan"), "count": int(ok.sum()), "samples": len(s)}
    for name in [n for n in (MODEL, REFERENCE, MAP_BASED) if n in s.pred]:
        pred = s.pred[name]
        mask = np.repeat(s.scored[:, None], pred.shape[1], axis=1) if len(s) else np.zeros((0, 12), bool)
        if s.scored.any():
            ade, fde, n = ade_fde(pred, s.gt, mask)
            cr = collision_rate(pred, s.sizes, s.scene, yaw0=s.yaw0, valid=s.scored)
        else:
            ade = fde = cr = float("nan")
            n = 0
        out[name] = {"ade": ade, "fde": fde, "collision_rate": cr, "count": int(n), "samples": len(s)}
    return out


def labelled_edges(p: Predictions, gt: GroundTruth, dt: float) -> Dict[str, Tuple[np.ndarray, np.ndarray]]:
    """Per label version (``LABEL_VERSIONS``): the indices (n,) int64 of ``p``'s actor -> actor
    edges the autolabels of the true tracks label, and those labels (n,) int64 (module docstring)."""
    a = len(p.actor_ids)
    index = {tid: i for i, tid in enumerate(p.actor_ids)}
    pairs = [(index[s], index[d], e) for e, (s, d) in enumerate(zip(p.edge_src, p.edge_dst))
             if s in index and d in index]
    empty = np.zeros(0, np.int64)
    if not pairs:
        return {v: (empty, empty) for v in LABEL_VERSIONS}
    horizon = p.positions.shape[1]
    steps = max(horizon, int(round(LOOKAHEAD / dt)))
    times = p.stamp + dt * np.arange(0, steps + 1)
    paths = np.zeros((a, steps + 1, 2))
    pmask = np.zeros((a, steps + 1), bool)
    sizes = np.tile(DEFAULT_SIZE, (a, 1)).astype(float)
    for i, tid in enumerate(p.actor_ids):
        paths[i], pmask[i] = gt.positions_at(tid, times)
        st = gt.state_at(tid, p.stamp)
        if st is not None:
            sizes[i] = st[1], st[2]
    edges = np.array([[i for i, _, _ in pairs], [j for _, j, _ in pairs]], np.int64)
    index_e = np.array([e for _, _, e in pairs], np.int64)
    headings = None if p.current_poses is None else np.asarray(p.current_poses, np.float64)[:, 2]
    out = {}
    for version in LABEL_VERSIONS:
        labels = np.asarray(label_version_interactions(version, paths, pmask, sizes, edges, dt=dt, headings=headings,
                                                       horizon_steps=horizon), np.int64)
        out[version] = (index_e[labels >= 0], labels[labels >= 0])
    return out


def _interactions(p: Predictions, gt: GroundTruth, dt: float, y_true: Dict[str, List[int]],
                  y_pred: Dict[str, List[int]]) -> None:
    """Append the autolabels (per version) and the predicted labels of ``p``'s labelled actor edges."""
    found = labelled_edges(p, gt, dt)
    if not any(len(e) for e, _ in found.values()):
        return
    pl = p.edge_labels
    for version, (index_e, labels) in found.items():
        y_true[version].extend(int(x) for x in labels)
        y_pred[version].extend(int(pl[e]) for e in index_e)


def interaction_labels(predictions: Sequence[Predictions], gt: GroundTruth,
                       dt: float) -> Dict[str, Tuple[List[int], List[int]]]:
    """Per label version (``LABEL_VERSIONS``): (autolabels, published labels) of every labelled
    actor -> actor edge of the cycles ``predictions`` (module docstring)."""
    y_true: Dict[str, List[int]] = {v: [] for v in LABEL_VERSIONS}
    y_pred: Dict[str, List[int]] = {v: [] for v in LABEL_VERSIONS}
    for p in predictions:
        if len(p.actor_ids):
            _interactions(p, gt, dt, y_true, y_pred)
    return {v: (y_true[v], y_pred[v]) for v in LABEL_VERSIONS}


_CONVERSE = np.array([0, 2, 1], np.int64)  # Interaction -> its converse (IGNORING, GOING, YIELDING)


def reverse_pair_counts(predictions: Sequence[Predictions]) -> Tuple[int, int]:
    """(pairs, converse) over the cycles: actor pairs with an edge each way (traffic elements and
    self-edges left out; a pair once per cycle), and of those the ones whose published labels
    (``Predictions.edge_labels``) are each other's converse."""
    pairs = converse = 0
    for p in predictions:
        actors = set(p.actor_ids)
        at = {(s, d): e for e, (s, d) in enumerate(zip(p.edge_src, p.edge_dst))
              if s in actors and d in actors and s != d}
        if not at:
            continue
        fwd = [(e, at[(d, s)]) for (s, d), e in at.items() if (d, s) in at and e < at[(d, s)]]
        if not fwd:
            continue
        lab = np.asarray(p.edge_labels, np.int64)
        e, r = np.array(fwd, np.int64).T
        pairs += len(e)
        converse += int(np.count_nonzero(lab[r] == _CONVERSE[lab[e]]))
    return pairs, converse


def reverse_pairs(counts: Tuple[int, int]) -> Dict[str, object]:
    """``{"pairs", "converse", "share"}`` of ``reverse_pair_counts``' result (share None without pairs)."""
    n, k = counts
    return {"pairs": int(n), "converse": int(k), "share": (k / n) if n else None}


def interaction_reports(labels: Dict[str, Tuple[List[int], List[int]]]) -> Dict[str, Dict[str, object]]:
    """``classification_report`` per label version of ``interaction_labels``' result, keyed as in
    ``compute_metrics`` (``REPORT_KEYS``)."""
    return {REPORT_KEYS[v]: classification_report(t, p, INTERACTION_NAMES) for v, (t, p) in labels.items()}


def compute_metrics(predictions: Sequence[Predictions], gt: GroundTruth, dt: float,
                    map_data: Optional[MapData] = None) -> Dict[str, object]:
    """Metrics over the replayed cycles (module docstring); JSON-ready except for NaN.
    ``map_data``: the replay's map, for the map-based baseline (``map_based``, ``map_based_best``)."""
    samples = _map_samples(predictions, gt, map_data)
    traj = sample_metrics(samples)
    inter = interaction_reports(interaction_labels(predictions, gt, dt))
    y_light_true: List[int] = []
    y_light_pred: List[int] = []
    for p in predictions:
        truth = gt.light_states_at(p.stamp)
        for lid, probs, inferred in zip(p.light_ids, p.light_probs, p.light_inferred):
            true_state = truth.get(int(lid))
            if inferred and true_state is not None and true_state != int(LightState.UNKNOWN):
                y_light_true.append(int(true_state))
                y_light_pred.append(int(np.argmax(probs)))
    horizon = predictions[0].positions.shape[1] if predictions and predictions[0].positions.ndim == 3 else 12
    model = traj[MODEL]
    return {
        "cycles": len(predictions),
        "actor_samples": model["samples"],
        "actors_with_full_future": model["count"],
        "horizon_s": float(dt * horizon),
        "ade": model["ade"],
        "fde": model["fde"],
        "collision_rate": model["collision_rate"],
        "constant_velocity": {k: traj[REFERENCE][k] for k in ("ade", "fde", "collision_rate")},
        **({"map_based": {k: traj[MAP_BASED][k] for k in ("ade", "fde", "collision_rate")},
            "map_based_best": {k: traj[MAP_BASED_BEST][k] for k in ("ade", "fde")}} if MAP_BASED in traj else {}),
        **({"model_best": {k: traj[best_of(MODEL)][k] for k in ("ade", "fde")}} if best_of(MODEL) in traj else {}),
        "speed_bands": band_split(samples),
        "multimodal": sample_multimodal(samples, dt),
        **inter,
        "reverse_pairs": reverse_pairs(reverse_pair_counts(predictions)),
        "hidden_lights": classification_report(y_light_true, y_light_pred, LIGHT_CLASS_NAMES),
    }


def _f(x, digits: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def _pct(x) -> str:
    return _f(100 * x if x is not None and math.isfinite(x) else float("nan"), 2)


def metrics_table(m: Dict[str, object]) -> List[Tuple[str, str]]:
    """(label, value) rows of ``compute_metrics``' result, constant velocity beside the model."""
    inter, lights = m["interactions"], m["hidden_lights"]
    cv = m.get("constant_velocity") or {}
    h = f"{m['horizon_s']:g}"
    rows = [
        ("cycles", str(m["cycles"])),
        ("actor samples (with full 6 s future)", f"{m['actor_samples']} ({m['actors_with_full_future']})"),
        (f"ADE @ {h} s (m), model / constant velocity", f"{_f(m['ade'])} / {_f(cv.get('ade'))}"),
        (f"FDE @ {h} s (m), model / constant velocity", f"{_f(m['fde'])} / {_f(cv.get('fde'))}"),
        ("collision rate (%), model / constant velocity", f"{_pct(m['collision_rate'])} / {_pct(cv.get('collision_rate'))}"),
    ]
    mb, best = m.get("map_based"), m.get("map_based_best")
    if mb and best:
        rows += [(f"ADE @ {h} s (m), map_based most likely / best of paths", f"{_f(mb['ade'])} / {_f(best['ade'])}"),
                 (f"FDE @ {h} s (m), map_based most likely / best of paths", f"{_f(mb['fde'])} / {_f(best['fde'])}"),
                 ("collision rate (%), map_based most likely", _pct(mb["collision_rate"]))]
    best = m.get("model_best")
    if best:
        rows += [(f"ADE / FDE @ {h} s (m), model best of its modes", f"{_f(best['ade'])} / {_f(best['fde'])}")]
    rev = m.get("reverse_pairs")
    rows += [
        (f"interaction accuracy ({inter['count']} edges)", _f(inter["accuracy"])),
        *([(f"reverse-pair consistency ({rev['pairs']} pairs with an edge each way)",
            f"{_pct(rev['share'] if rev['share'] is not None else float('nan'))} %")] if rev else []),
        ("interaction macro F1", _f(inter["macro_f1"])),
        (f"hidden-light accuracy ({lights['count']} lights)", _f(lights["accuracy"])),
    ]
    for name, r in inter["per_class"].items():
        rows.append((f"  {name} P / R / F1 (n={r['support']})",
                     f"{_f(r['precision'])} / {_f(r['recall'])} / {_f(r['f1'])}"))
    v2 = m.get("interactions_v2")
    if v2:
        rows.append((f"interaction macro F1, v2 labels ({v2['count']} edges)", _f(v2["macro_f1"])))
        for name, r in v2["per_class"].items():
            if name != INTERACTION_NAMES[0]:
                rows.append((f"  {name} P / R / F1, v2 labels (n={r['support']})",
                             f"{_f(r['precision'])} / {_f(r['recall'])} / {_f(r['f1'])}"))
    return rows


def write_metrics(m: Dict[str, object], out_dir: str) -> Tuple[str, str]:
    """``metrics.json`` and ``metrics.md`` in ``out_dir``; returns their paths."""
    os.makedirs(out_dir, exist_ok=True)
    jpath, mpath = os.path.join(out_dir, "metrics.json"), os.path.join(out_dir, "metrics.md")
    with open(jpath + ".tmp", "w", encoding="utf-8") as f:
        json.dump(finite_or_none(m), f, indent=1, sort_keys=True)
    os.replace(jpath + ".tmp", jpath)
    names = {k: display_path(str(m.get(k, ""))) for k in ("bag", "model", "map")}
    lines = ["# Replay metrics", "", f"bag: `{names['bag']}`, model: `{names['model']}`, map: `{names['map']}`", "",
             "| metric | value |", "|---|---|"]
    lines += [f"| {k.strip()} | {v} |" for k, v in metrics_table(m)]
    inter = m["interactions"]
    lines += ["", "Interaction confusion (rows = autolabel, columns = predicted): " + ", ".join(inter["names"]), ""]
    lines += ["| | " + " | ".join(inter["names"]) + " |", "|---" * (len(inter["names"]) + 1) + "|"]
    for name, row in zip(inter["names"], inter["confusion"]):
        lines.append(f"| {name} | " + " | ".join(str(v) for v in row) + " |")
    if m.get("speed_bands"):
        lines += ["", "By speed band (the speed at t from the true positions at t - 0.5 s and t); along-track = the "
                  "error at 6 s along the true direction of travel there (negative: short), cross-track = across it "
                  "(positive: left of the true path); CV = constant velocity on the same samples.", ""]
        lines += band_table({"all": m["speed_bands"]}, "speed at t (m/s)", reference=REFERENCE,
                            models=[MODEL, *MAP_BASELINES])
    if m.get("multimodal"):
        lines += ["", "Several futures (samples with a full 6 s future): K paths per actor with confidences "
                  "(constant velocity K = 1); minADE_K / minFDE_K the best of the K, miss rate = no path within 2 m "
                  "at 6 s, brier-minFDE = minFDE + (1 - its confidence)^2, deviation = Autoware "
                  "perception_online_evaluator's (per actor faster than 1 m/s the path with the smallest mean "
                  "error up to 1, 2, 3, 5 s).", ""]
        lines += multimodal_rows(m["multimodal"])
    if m.get("input_error"):
        lines += ["", f"**Input bag damaged**: {m['input_error']} (metrics cover the part before the damage)"]
    with open(mpath + ".tmp", "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(mpath + ".tmp", mpath)
    return jpath, mpath
