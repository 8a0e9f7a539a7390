"""``tgn real-eval``: models against kinematic baselines on imported real recordings.

    tgn real-eval --data DIR [--tafbw TAFBW_DIR] [--split val|test|all] --model NAME=PATH ... --out OUT

``--tafbw``: import the TAF-BW dataset folder into ``DIR`` first (``tgn import tafbw``; skipped
when ``DIR`` already holds its bags).  Every bag under ``DIR`` with a ``<bag>.info.json`` whose
``split`` matches is read through the node's decoders (``msg_adapters.scenario.read_scenario``)
and run through the node's inference path at 2 Hz (``tgn_ros.evaluation.runner``) with every
model; the samples are the predicted actors with a full 6 s future (``tgn_ros.evaluation
.samples``), scored on the same samples for every model and for the constant-velocity,
constant-acceleration and CTRV baselines (``tgn_ros.evaluation.kinematic``) and the map-based one
(Autoware's ``map_based_prediction`` on the recording's map: its most likely path and the best of
its paths, ``tgn_ros.evaluation.map_baseline``) in one table per subset
(``tgn_ros.evaluation.subsets``), and by speed band within every subset, the model and the
map-based baseline beside constant velocity with the along- and cross-track error at 6 s
(``tgn_ros.evaluation.speed_bands``) and the share of paths ending off every vehicle lane of the map
(``tgn_ros.evaluation.lane_departure``).  Pedestrians and cyclists (no model predicts them): every
track of those classes at every cycle with a full 6 s future, the map-based baseline against
constant velocity in rows of their own (``collect_class_samples``, ``subsets.class_table``).
Models with different pipeline settings can see different actors: only samples that every model
predicted are scored.

Interactions: every model's published labels on its own graph's actor -> actor edges against the
autolabels of the recorded tracks, v1 and v2 (``tgn_ros.evaluation.replay_metrics
.interaction_labels``, what ``tgn replay --metrics`` scores), summed over the recordings: GOING /
YIELDING precision / recall / F1 and how many pairs were labelled and marked; and the
reverse-pair consistency of the published labels (``replay_metrics.reverse_pair_counts``).

Several futures (``tgn_ros.evaluation.multimodal``) on all scored samples: every model (a K-mode
model's modes, also as a ``<name>, best of paths`` row in the subset tables; any other K = 1), the
kinematic baselines (K = 1) and ``map_based`` (its paths and confidences): minADE_K / minFDE_K,
miss rate, brier-minFDE and Autoware's path deviation at 1, 2, 3, 5 s (``eval.json`` ``multimodal``).

Writes ``OUT/eval_table.md``, ``OUT/eval.json`` and ``OUT/fde_by_subset.png``.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch
from tqdm import tqdm

from msg_adapters.scenario import read_scenario

from ..evaluation.ground_truth import GroundTruth
from ..evaluation.replay_metrics import (REPORT_KEYS, interaction_labels, interaction_reports, reverse_pair_counts,
                                        reverse_pairs)
from ..evaluation.runner import load_any_model, predict_record
from ..evaluation.map_baseline import MAP_BASED, MAP_BASELINES, OTHER_CLASSES, map_predictor
from ..evaluation.multimodal import multimodal_rows, sample_multimodal
from ..evaluation.samples import SampleSet, best_of, collect_class_samples, collect_samples, concat
from ..evaluation.lane_departure import OFF_LANE_DISTANCE, end_lane_distances
from ..evaluation.speed_bands import band_table
from ..evaluation.subsets import SUBSETS, class_table, markdown_table, subset_band_metrics, subset_metrics
from ..evaluation.kinematic import BASELINES
from ..importers.recording import import_tafbw
from ..metrics import finite_or_none
from ..model.cv_blend import CVBlend
from ..model.kinematic_fallback import FallbackSpec
from ..render.charts import bar_chart
from ..scene.lane_index import VehicleLaneIndex
from ..paths import DEFAULT_MODEL, package_data_path


def find_bags(data: str, split: str) -> List[str]:
    """Bags under ``data`` whose info's split matches (``all``: every bag with an info file)."""
    out = []
    for bag in sorted(glob.glob(os.path.join(data, "**", "*.mcap"), recursive=True)):
        side = bag + ".info.json"
        if not os.path.isfile(side):
            continue
        with open(side, encoding="utf-8") as f:
            info = json.load(f)
        if split == "all" or str(info.get("split", "")) == split:
            out.append(bag)
    return out


def _keys(s: SampleSet) -> List[Tuple[str, int, str]]:
    return list(zip(s.recording, s.scene.tolist(), s.actor_ids))


def merge_models(per_model: Dict[str, SampleSet]) -> SampleSet:
    """One ``SampleSet`` holding every model's and baseline's predictions on the samples all models
    share (baselines, the map-based one's paths included, from the first model's set); a sample is
    scored only where every model could score it."""
    names = list(per_model)
    first = per_model[names[0]]
    baselines = [b for b in first.pred if b not in names]
    index = {n: {k: i for i, k in enumerate(_keys(per_model[n]))} for n in names}
    keys = [k for k in _keys(first) if all(k in index[n] for n in names[1:])]
    out = first.select([index[names[0]][k] for k in keys])
    pred = {b: out.pred[b] for b in baselines}
    for n in names:
        rows = np.asarray([index[n][k] for k in keys], np.int64)
        pred[n] = per_model[n].pred[n][rows]
        out.scored &= per_model[n].scored[rows]
        if best_of(n) in per_model[n].paths:  # a K-mode model's modes
            out.paths[best_of(n)] = per_model[n].paths[best_of(n)][rows]
            out.confidences[best_of(n)] = per_model[n].confidences[best_of(n)][rows]
    out.pred = {n: pred[n] for n in names + baselines}
    return out


@dataclass
class RealEval:
    """What ``evaluate_bags`` found: the merged trajectory ``samples``, per model its interaction
    labels (``interaction_labels``' result summed over the recordings), per recording
    (``SampleSet.recording``) its map's vehicle-lane index and, per class row of
    ``map_baseline.OTHER_CLASSES``, the baselines' samples of those tracks."""

    samples: SampleSet
    interactions: Dict[str, Dict[str, Tuple[List[int], List[int]]]]
    lane_indices: Dict[str, VehicleLaneIndex] = field(default_factory=dict)  # recording -> its map's lanes
    classes: Dict[str, SampleSet] = field(default_factory=dict)  # "pedestrian" / "cyclist" -> samples
    dt: float = 0.5  # s between the predicted steps
    cv_blends: Dict[str, str] = field(default_factory=dict)  # model -> its constant-velocity blend in effect
    reverse_pairs: Dict[str, Tuple[int, int]] = field(default_factory=dict)  # model -> reverse_pair_counts summed


def evaluate_bags(bags: Sequence[str], models: Dict[str, str], progress: bool = True,
                  fallback: FallbackSpec = FallbackSpec(), input_velocity: bool = False, cv_blend: bool = True
                  ) -> RealEval:
    """Every bag through every model (module docstring).
    ``input_velocity``: the node's ``use_input_velocity`` (``HistorySpec.input_velocity``);
    ``cv_blend``: the node's ``cv_blend`` (each model's constant-velocity blend, where it has one)."""
    loaded = {name: load_any_model(path) for name, path in models.items()}
    per_model: Dict[str, List[SampleSet]] = {n: [] for n in models}
    inter: Dict[str, Dict[str, Tuple[List[int], List[int]]]] = {n: {} for n in models}
    reverse: Dict[str, Tuple[int, int]] = {n: (0, 0) for n in models}
    lanes: Dict[str, VehicleLaneIndex] = {}
    others: Dict[str, List[SampleSet]] = {c: [] for c in OTHER_CLASSES}
    for bag in tqdm(bags, desc="real-eval", unit="bag", disable=not progress):
        rec = read_scenario(bag)
        lanes[os.path.relpath(bag)] = VehicleLaneIndex(rec.map_data)
        gt = GroundTruth.from_events(rec.events, rec.true_lights)
        elems = np.array([e.position for e in rec.map_data.elements]).reshape(-1, 2)
        mapped = None  # the map-based baseline, once per recording (on the first model's samples)
        for name, lm in loaded.items():
            with torch.inference_mode():
                preds = predict_record(rec, lm, fallback=fallback, history_overrides={"input_velocity": input_velocity},
                                       cv_blend=cv_blend)
            dt = preds[0].dt if preds else 0.5
            horizon = preds[0].positions.shape[1] if preds else 12
            if mapped is None:
                mapped = map_predictor(rec.map_data, horizon, dt)
                for cls, names in OTHER_CLASSES.items():
                    others[cls].append(collect_class_samples(gt, [p.stamp for p in preds], names, dt, horizon,
                                                             os.path.relpath(bag), mapped))
                per_model[name].append(collect_samples(preds, gt, name, elems, os.path.relpath(bag), mapped))
            else:
                per_model[name].append(collect_samples(preds, gt, name, elems, recording=os.path.relpath(bag)))
            for version, (y_true, y_pred) in interaction_labels(preds, gt, dt).items():
                t, p = inter[name].setdefault(version, ([], []))
                t.extend(y_true)
                p.extend(y_pred)
            reverse[name] = tuple(a + b for a, b in zip(reverse[name], reverse_pair_counts(preds)))
    blends = {n: (b.describe() if cv_blend and (b := CVBlend.from_meta(lm.meta)) else "none")
              for n, lm in loaded.items()}
    return RealEval(merge_models({n: concat(v) for n, v in per_model.items()}), inter, lanes,
                    {c: concat(v) for c, v in others.items()}, dt if bags else 0.5, blends, reverse)


def interaction_table(reports: Dict[str, Dict[str, Dict[str, object]]]) -> List[str]:
    """Markdown rows: per model and label version, GOING / YIELDING P / R / F1, labelled and
    marked (predicted) GOING edges."""
    def f(x) -> str:
        return "" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.3f}"

    lines = ["| model | labels | labelled edges | GOING labelled | GOING marked | GOING P / R / F1 | YIELDING P / R / F1 |",
             "|---|---|---|---|---|---|---|"]
    for name, by_key in reports.items():
        for version, key in REPORT_KEYS.items():
            r = by_key[key]
            pc = r["per_class"]
            marked = int(np.asarray(r["confusion"])[:, 1].sum()) if r["count"] else 0
            prf = [" / ".join(f(pc[c][k]) for k in ("precision", "recall", "f1")) for c in ("GOING", "YIELDING")]
            lines.append(f"| {name} | {version} | {r['count']} | {pc['GOING']['support']} | {marked} | {prf[0]} | {prf[1]} |")
    return lines


def write_real_eval(out: str, res: RealEval, models: Dict[str, str], bags: Sequence[str], data: str, split: str,
                    fallback: FallbackSpec, input_velocity: bool, wall: float) -> Tuple[List[str], Dict[str, object]]:
    """The tables of ``tgn real-eval`` (module docstring) of ``evaluate_bags``' result ``res``:
    writes ``out/eval_table.md``, ``out/eval.json`` and ``out/fde_by_subset.png``; returns the
    Markdown lines and the JSON document.  ``data``: the folder the bag paths are written relative
    to; ``wall``: seconds the evaluation took (in the header line)."""
    samples = res.samples
    metrics = subset_metrics(samples)
    bands = subset_band_metrics(samples, end_lane_distances(samples, res.lane_indices))
    inter = {name: interaction_reports(labels) for name, labels in res.interactions.items()}
    os.makedirs(out, exist_ok=True)
    lines = [f"# Real traffic: {split} split", "",
             f"{len(bags)} recordings, {int(samples.scored.sum())} scored samples (predicted actors with a full "
             f"6 s future), kinematic fallback: max_predicted_accel {fallback.max_accel:g} m/s^2, "
             f"max_lateral_accel {fallback.max_lateral_accel:g} m/s^2, off-map "
             f"{'on' if fallback.off_map else 'off'}, standing_speed {fallback.standing_speed:g} m/s, "
             f"mode_fallback_votes {fallback.mode_votes}; velocities "
             f"{'from the input where it carries them' if input_velocity else 'estimated from the positions'}; "
             f"{wall:.0f} s.", ""]
    if res.cv_blends:
        lines += ["Constant-velocity blend (the model's share of each path by current speed, "
                  "`tgn_ros.model.cv_blend`): " + "; ".join(f"{n}: {b}" for n, b in res.cv_blends.items()) + ".", ""]
    lines += markdown_table(metrics)
    lines += ["", "By speed band: the speed at t from the true positions at t - 0.5 s and t (the velocity constant "
              "velocity extrapolates), lower edge included; CV = constant velocity on the same samples; along-track = "
              "the error at 6 s along the true direction of travel there (negative: short of the true position), "
              "cross-track = across it (positive: left of the true path); ends off lane = the point at 6 s farther "
              f"than {OFF_LANE_DISTANCE:g} m from every vehicle-lane centreline of the map.", ""]
    lines += band_table(bands, "speed at t (m/s)", models=list(models) + list(MAP_BASELINES))
    lines += ["", "Pedestrians and cyclists (no model predicts them): every track of the class at every cycle with a "
              f"full 6 s future; {MAP_BASED} (pedestrians: straight at constant velocity, and along a crosswalk "
              "they head for where the map has one; cyclists: along the lanes they may use, else as pedestrians) "
              "against constant velocity from the same positions.", ""]
    lines += class_table(res.classes, ["constant velocity", *MAP_BASELINES])
    lines += ["", "Interactions: each model's published labels on its own graph's actor -> actor edges against the "
              "autolabels (v1, v2) of the recorded tracks, summed over the recordings (`tgn replay --metrics` "
              "scores the same); `marked` = edges the model labelled GOING.", ""] + interaction_table(inter)
    rev = {n: reverse_pairs(c) for n, c in res.reverse_pairs.items()}
    if rev:
        lines += ["", "Reverse-pair consistency (actor pairs with an edge each way whose two published labels are "
                  "converses, i GOING j <=> j YIELDING i): " + "; ".join(
                      f"{n}: {r['converse']} of {r['pairs']}" for n, r in rev.items()) + "."]
    several = sample_multimodal(samples, res.dt)
    lines += ["", "Several futures (all scored samples): K paths per actor with confidences (single-path models and "
              "the kinematic baselines K = 1); minADE_K / minFDE_K the best of the K, miss rate = no path within 2 m "
              "at 6 s, brier-minFDE = minFDE + (1 - its confidence)^2, deviation = Autoware "
              "perception_online_evaluator's (per actor faster than 1 m/s the path with the smallest mean error up "
              "to 1, 2, 3, 5 s).", ""] + multimodal_rows(several)
    with open(os.path.join(out, "eval_table.md"), "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    doc = {"split": split, "fallback": {"max_predicted_accel": fallback.max_accel,
                                         "max_lateral_accel": fallback.max_lateral_accel, "off_map": fallback.off_map,
                                         "standing_speed": fallback.standing_speed,
                                         "mode_fallback_votes": fallback.mode_votes},
           "input_velocity": input_velocity, "bags": [os.path.relpath(b, data) for b in bags], "models": models,
           "scored_samples": int(samples.scored.sum()), "metrics": metrics, "speed_bands": bands,
           "interactions": inter, "reverse_pairs": rev, "multimodal": several,
           "classes": {c: subset_metrics(s, with_collisions=False) for c, s in res.classes.items()}}
    with open(os.path.join(out, "eval.json"), "w", encoding="utf-8") as f:
        json.dump(finite_or_none(doc), f, indent=1)
    names = list(models) + list(BASELINES) + list(MAP_BASELINES)
    bar_chart(os.path.join(out, "fde_by_subset.png"), SUBSETS, names,
              [[metrics[s][n]["fde"] for s in SUBSETS] for n in names], ylabel="FDE @ 6 s (m)",
              title=f"Real traffic ({split}): FDE by subset")
    return lines, doc


def _model_arg(text: str) -> Tuple[str, str]:
    if "=" in text:
        name, path = text.split("=", 1)
        return name.strip(), path.strip()
    return os.path.splitext(os.path.basename(text))[0], text


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="tgn real-eval", description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="folder of imported bags (tgn import)")
    ap.add_argument("--tafbw", default=None, help="TAF-BW dataset folder to import into --data first")
    ap.add_argument("--split", default="test", help="val, test or all (the info's split)")
    ap.add_argument("--model", action="append", type=_model_arg, default=[],
                    help="NAME=PATH (exported model or checkpoint); default the shipped model")
    ap.add_argument("--out", required=True)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--max-predicted-accel", type=float, default=FallbackSpec.max_accel,
                    help="kinematic fallback envelope (m/s^2, 0 = off; the node's max_predicted_accel)")
    ap.add_argument("--max-lateral-accel", type=float, default=FallbackSpec.max_lateral_accel,
                    help="m/s^2: paths turning harder than this fall back to constant velocity (0 = off; the "
                         "node's max_lateral_accel)")
    ap.add_argument("--off-map-fallback", action="store_true",
                    help="constant velocity where the map shows no vehicle lane (the node's off_map_fallback)")
    ap.add_argument("--standing-speed", type=float, default=FallbackSpec.standing_speed,
                    help="m/s: standing vehicles without an element in their graph keep standing (0 = off; the "
                         "node's standing_speed)")
    ap.add_argument("--mode-fallback-votes", type=int, default=FallbackSpec.mode_votes,
                    help="K-mode models: a vehicle falls back to constant velocity when its most likely mode fails a "
                         "check or this many of its modes do (1 = any; 0 = the most likely alone); the failing modes "
                         "of the others are dropped (the node's mode_fallback_votes)")
    ap.add_argument("--use-input-velocity", action="store_true",
                    help="use the tracker's velocity where the bags carry one (the node's use_input_velocity; "
                         "default: estimated from the positions)")
    ap.add_argument("--no-cv-blend", action="store_true",
                    help="the models' own paths, without the constant-velocity blend of their metadata (the "
                         "node's cv_blend false)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    if args.tafbw and not find_bags(args.data, "all"):
        import_tafbw(args.tafbw, args.data, log=lambda s: print(f"tgn real-eval: import: {s}", file=sys.stderr))
    bags = find_bags(args.data, args.split)
    if not bags:
        print(f"tgn real-eval: error: no bags with split {args.split!r} under {args.data!r} "
              "(import them with tgn import, or pass --tafbw)", file=sys.stderr)
        return 1
    models = dict(args.model) or {"shipped": package_data_path(DEFAULT_MODEL)}
    t0 = time.perf_counter()
    fallback = FallbackSpec(max_accel=args.max_predicted_accel, max_lateral_accel=args.max_lateral_accel,
                            off_map=args.off_map_fallback, standing_speed=args.standing_speed,
                            mode_votes=max(0, args.mode_fallback_votes))
    res = evaluate_bags(bags, models, progress=not args.no_progress, fallback=fallback,
                        input_velocity=args.use_input_velocity, cv_blend=not args.no_cv_blend)
    lines, _ = write_real_eval(args.out, res, models, bags, args.data, args.split, fallback,
                               args.use_input_velocity, time.perf_counter() - t0)
    print("\n".join(lines))
    return 0
