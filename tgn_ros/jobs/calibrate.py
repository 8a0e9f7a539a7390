"""``tgn calibrate``: fit the interaction decision rule of an exported model on validation data.

    tgn calibrate MODEL --data DATA [--data DATA ...] --out MODEL_OUT [--split val] [--max-scenes 0]
                  [--rule best|pair_margin|predicted_paths|predicted_modes] [--objective precision|f1] [--labels both|v1|v2]
                  [--min-precision 0.5] [--precision-confidence 0.95] [--element-pairs auto|on|off]
                  [--batch-scenes 16] [--threads 0]
                  [--report REPORT.json]

Each ``--data`` is a validation set: a built dataset folder (``manifest.json``; one set, its
interaction labels those it was built with), a folder of imported recordings (``tgn import``:
the bags whose ``<bag>.info.json`` split is ``--split``) or one recording (``BAG.mcap`` with its
side map); a recording folder or bag gives two sets, its v1 and its v2 autolabels (``--labels v1``
/ ``v2``: only those).

Datasets run through ``tgn evaluate``'s ``evaluate_model`` (the same inference and the same
labelled pairs: the model's graph plus the labelled pairs its edge limits removed, counted as
IGNORING); recordings through the node's inference path at 2 Hz (``evaluation.runner
.predict_record``), their labelled actor -> actor edges those ``tgn real-eval`` / ``tgn replay
--metrics`` score (``evaluation.replay_metrics.labelled_edges``).  On every labelled edge it
keeps the candidates of the three rules of ``tgn_ros.interactions.interaction_decision`` -- the
pair rule's direction, the ``predicted_paths`` labels (the autolabeler v2 on the model's
predicted paths) and the ``predicted_modes`` labels (the same on every pair of modes, weighted by
their probabilities) -- and their confidence (the pair margin; for the modes, the pair margin
plus the modes' log-odds).

``--objective precision`` (default; the rule's version 2): a published GOING / YIELDING must be
right at least ``--min-precision`` of the time on *every* set, with ``--precision-confidence``
(default 0.95: the lower end of the precision's Wilson interval must reach it; 0: the point
estimate).  For each rule the gate on its
confidence is the lowest one that reaches it (``fit_precision_gate``: the pair rule's threshold,
the path rules' ``min_confidence``); ``--rule best`` stores the rule whose gate keeps the highest
mean GOING / YIELDING recall over the sets (ties: the paths, then the pair rule, then the modes);
with ``--element-pairs auto`` (default) each rule is also fitted on the pairs whose two vehicles
have a traffic element neighbour each (the rule's ``element_pairs``; ``on`` / ``off``: only with
/ without), and the best of all these is stored; when no rule has a gate that publishes anything,
the model abstains (``abstain``: every edge IGNORING, the probabilities still
published).  ``--objective f1``: the earlier rule, fitted on the pooled sets -- the pair rule's
threshold maximising the GOING / YIELDING macro F1, the path rules ungated, ``best`` the
highest macro F1.

MODEL_OUT is MODEL with ``meta.json["interaction_decision"]`` added (replaced if MODEL had one);
the weights are unchanged.  The node, ``tgn replay`` / ``tgn demo``, ``tgn evaluate`` and ``tgn
real-eval`` then label interactions with the rule (one decision per actor pair).

Printed (and with ``--report`` written as JSON): GOING / YIELDING precision / recall / F1, labelled
and marked counts, pooled (``rows``) and per set (``sets``), for the argmax, the pair rule at
threshold 0, prior-corrected, F1-fitted and precision-gated, and the predicted-paths and
predicted-modes rules ungated and precision-gated.  Fit on validation only; score the test splits once afterwards.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
from dataclasses import dataclass
from statistics import NormalDist
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from msg_adapters.scenario import read_scenario

from ..config import PipelineConfig
from ..evaluation.batch_metrics import Accumulator
from ..evaluation.ground_truth import GroundTruth
from ..evaluation.replay_metrics import labelled_edges
from ..evaluation.runner import predict_record
from ..interactions.autolabel import LABEL_VERSIONS
from ..interactions.interaction_decision import (META_KEY, MIN_PRECISION, MODES_RULE, PAIR_RULE, PATHS_RULE,
                                                 InteractionDecision, element_pair_mask, fit_precision_gate,
                                                 fit_threshold, labels_at, pair_margins, prior_threshold)
from ..metrics import classification_report, finite_or_none
from ..model.export import ModelLoadError, load_model, write_meta
from ..predictions import endpoint_codes
from ..training.dataset import GraphDataset
from ..types import INTERACTION_NAMES, Interaction
from .evaluate import EvalModel, evaluate_model, same_pipeline
from .real_eval import find_bags

RULE_CHOICES = ("best", PAIR_RULE, PATHS_RULE, MODES_RULE)
ELEMENT_PAIR_CHOICES = ("auto", "on", "off")  # --element-pairs: the rule's element_pairs picked, or set
DEFAULT_CONFIDENCE = 0.95  # --precision-confidence: the precision's Wilson lower bound must reach --min-precision
_RULE_ROWS = {PAIR_RULE: "pair rule", PATHS_RULE: "predicted paths", MODES_RULE: "predicted modes"}
_ON = {True: "on", False: "off"}
# (rule, element_pairs) in the order ties are broken (``--rule best``)
_VARIANTS = tuple((r, ep) for ep in (False, True) for r in (PATHS_RULE, PAIR_RULE, MODES_RULE))
OBJECTIVES = ("precision", "f1")
LABEL_CHOICES = ("both",) + tuple(LABEL_VERSIONS)  # --labels: the recordings' autolabel versions used
_IGN = int(Interaction.IGNORING)


@dataclass
class LabelledEdges:
    """One validation set's labelled edges (N,): autolabels ``labels``, the pair rule's ``margin``
    (its confidence, -inf for pairs outside the graph) and ``direction``, the ``predicted_paths``
    candidates ``paths``, the head's ``argmax``, the ``predicted_modes`` candidates ``modes``,
    their confidence ``mode_conf`` and ``element_pair`` (both vehicles have a traffic element
    neighbour: ``interaction_decision.element_pair_mask``)."""

    name: str
    labels: np.ndarray
    margin: np.ndarray
    direction: np.ndarray
    paths: np.ndarray
    argmax: np.ndarray
    modes: np.ndarray
    mode_conf: np.ndarray
    element_pair: np.ndarray
    scenes: int = 0

    FIELDS = ("labels", "margin", "direction", "paths", "argmax", "modes", "mode_conf", "element_pair")

    @classmethod
    def concat(cls, name: str, parts: Sequence["LabelledEdges"]) -> "LabelledEdges":
        cat = {k: np.concatenate([getattr(p, k) for p in parts]) for k in cls.FIELDS}
        return cls(name, scenes=int(sum(p.scenes for p in parts)), **cat)


def _report(y_true: np.ndarray, y_pred: np.ndarray) -> Dict[str, object]:
    r = classification_report(y_true, y_pred, INTERACTION_NAMES)
    pc = r["per_class"]
    f1 = [pc[n]["f1"] for n in ("GOING", "YIELDING")]
    r["going_yielding_macro_f1"] = float(np.nanmean(f1)) if any(math.isfinite(x) for x in f1) else math.nan
    r["labelled_going"] = int(np.sum(np.asarray(y_true) == int(Interaction.GOING)))
    r["marked_going"] = int(np.sum(np.asarray(y_pred) == int(Interaction.GOING)))
    return r


def _manifest_digest(data: str) -> str:
    with open(os.path.join(data, "manifest.json"), "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()[:16]


def dataset_edges(lm, data: str, split: str, max_scenes: int, batch_scenes: int) -> LabelledEdges:
    """The labelled edges of a built dataset's split (module docstring).  ValueError when the
    dataset does not fit the model or has no scenes on the split."""
    with open(os.path.join(data, "manifest.json")) as f:
        manifest = json.load(f)
    pipe = PipelineConfig.from_dict(manifest["params"]["pipeline_config"])
    if not same_pipeline(pipe, lm.pipeline_config):
        raise ValueError(f"dataset {data!r} was built with another pipeline (raster / history) than {lm.path}")
    ds = GraphDataset(data, split, graph=lm.pipeline_config.graph)
    if not len(ds):
        raise ValueError(f"dataset {data!r} has no {split!r} scenes")
    cfg = lm.model_config
    m = EvalModel("model", lm.module, cfg, lm.pipeline_config, str(lm.path), decision=None)
    # the accumulator's own decisions are the predicted-paths rule's; the margins are the pair rule's
    acc = Accumulator(cfg.horizon, decision=InteractionDecision(rule=PATHS_RULE), collect_margins=True, dt=cfg.dt)
    evaluate_model(m, ds, batch_scenes, max_scenes, accumulator=acc)

    def cat(parts, dtype):
        return np.concatenate(parts).astype(dtype) if parts else np.zeros(0, dtype)

    missed = np.repeat(np.arange(3), acc.missed)
    none = np.zeros_like(missed)
    version = str(manifest["params"].get("labels", "v1"))
    return LabelledEdges(f"{os.path.basename(os.path.normpath(data))} ({version})",
                         np.concatenate([cat(acc.margin_labels, np.int64), missed]),
                         np.concatenate([cat(acc.margins, np.float64), np.full(len(missed), -np.inf)]),
                         np.concatenate([cat(acc.directions, np.int64), none]),
                         np.concatenate([cat(acc.margin_decided, np.int64), none]),
                         np.concatenate([cat(acc.argmax_pred, np.int64), none]),
                         np.concatenate([cat(acc.mode_candidates, np.int64), none]),
                         np.concatenate([cat(acc.mode_confidence, np.float64), np.full(len(missed), -np.inf)]),
                         np.concatenate([cat(acc.element_pairs, bool), np.zeros(len(missed), bool)]),
                         scenes=min(len(ds), max_scenes) if max_scenes else len(ds))


def recording_edges(lm, data: str, split: str) -> List[LabelledEdges]:
    """Per label version (``LABEL_VERSIONS``) the labelled edges of the recordings (module
    docstring): ``data`` a bag, or a folder of imported bags of ``split``.  ValueError without any."""
    bags = [data] if os.path.isfile(data) else find_bags(data, split)
    if not bags:
        raise ValueError(f"{data!r}: no recordings with split {split!r} (tgn import writes <bag>.info.json)")
    ungated = InteractionDecision(rule=PATHS_RULE)
    ungated_modes = InteractionDecision(rule=MODES_RULE)
    parts: Dict[str, List[LabelledEdges]] = {v: [] for v in LABEL_VERSIONS}
    for bag in bags:
        rec = read_scenario(bag)
        gt = GroundTruth.from_events(rec.events, rec.true_lights)
        with torch.inference_mode():
            preds = predict_record(rec, lm)
        for p in preds:
            if not len(p.actor_ids):
                continue
            found = labelled_edges(p, gt, p.dt)
            if not any(len(e) for e, _ in found.values()):
                continue
            p.interaction_decision = ungated_modes
            by_modes = p.edge_scores
            p.interaction_decision = ungated
            scored = p.edge_scores
            src, dst, is_element = endpoint_codes(p.edge_src, p.edge_dst)
            _, direction = pair_margins(src, dst, p.edge_probs, ~(is_element[src] | is_element[dst]))
            pairs = element_pair_mask(src, dst, is_element)
            argmax = np.argmax(p.edge_probs, axis=1).astype(np.int64) if len(p.edge_probs) else np.zeros(0, np.int64)
            for version, (index, labels) in found.items():
                parts[version].append(LabelledEdges("", labels, scored.confidence[index], direction[index],
                                                    scored.candidates[index], argmax[index],
                                                    by_modes.candidates[index], by_modes.confidence[index],
                                                    pairs[index], scenes=1))
    name = os.path.basename(os.path.normpath(data))
    return [LabelledEdges.concat(f"{name} ({v})", parts[v]) if parts[v] else
            LabelledEdges(f"{name} ({v})", *(np.zeros(0, t) for t in (np.int64, np.float64, np.int64, np.int64,
                                                                      np.int64, np.int64, np.float64, bool)))
            for v in LABEL_VERSIONS]


def _scored(e: LabelledEdges, rule: str, element_pairs: bool = False) -> Tuple[np.ndarray, np.ndarray]:
    """(confidence (N,), candidates (N,)) of ``rule`` on ``e``; with ``element_pairs`` the pairs
    without a traffic element neighbour each are no candidates."""
    if rule == PAIR_RULE:
        conf, cand = e.margin, np.where(np.isfinite(e.margin), e.direction, _IGN)
    elif rule == MODES_RULE:
        conf, cand = e.mode_conf, e.modes
    else:
        conf, cand = e.margin, e.paths
    if element_pairs:
        cand = np.where(e.element_pair, cand, _IGN)
    return conf, np.asarray(cand, np.int64)


def _gated(e: LabelledEdges, rule: str, gate: Optional[float], element_pairs: bool = False) -> np.ndarray:
    """(N,) the labels ``rule`` publishes on ``e`` with ``gate`` on its confidence (None: abstains)."""
    if gate is None:
        return np.zeros_like(e.labels)
    conf, cand = _scored(e, rule, element_pairs)
    keep = conf > gate if rule == PAIR_RULE else conf >= gate
    return np.where(keep, cand, _IGN).astype(np.int64)


def _set_rows(e: LabelledEdges, thr_f1: float, t_prior: float, gates: Dict[Tuple[str, bool], Optional[float]]
              ) -> Dict[str, Dict[str, object]]:
    rows = {"argmax": {"threshold": None, **_report(e.labels, e.argmax)}}
    for name, t in (("pair rule, threshold 0", 0.0), ("pair rule, prior-corrected", t_prior),
                    ("pair rule, fitted", thr_f1)):
        rows[name] = {"threshold": t, **_report(e.labels, labels_at(e.margin, e.direction, t))}
    rows["predicted paths (autolabeler v2)"] = {"threshold": None, **_report(e.labels, e.paths)}
    rows["predicted modes (autolabeler v2)"] = {"threshold": None, **_report(e.labels, e.modes)}
    for rule, pairs in _VARIANTS:
        rows[_row_name(rule, pairs)] = {"threshold": gates[rule, pairs],
                                        **_report(e.labels, _gated(e, rule, gates[rule, pairs], pairs))}
    return rows


def _row_name(rule: str, element_pairs: bool) -> str:
    return f"{_RULE_ROWS[rule]}, precision gate{', element pairs' if element_pairs else ''}"


def _mean_recall(sets: Sequence[LabelledEdges], rule: str, gate: Optional[float], element_pairs: bool = False) -> float:
    """Mean over the sets with GOING / YIELDING labels of their GOING / YIELDING recall."""
    rec = []
    for e in sets:
        pos = e.labels != _IGN
        if pos.any():
            rec.append(float(np.mean(_gated(e, rule, gate, element_pairs)[pos] == e.labels[pos])))
    return float(np.mean(rec)) if rec else 0.0


def calibrate(model_path: str, data: Union[str, Sequence[str]], out: str, split: str = "val", max_scenes: int = 0,
              batch_scenes: int = 16, rule: str = "best", objective: str = "precision",
              min_precision: float = MIN_PRECISION, labels: str = "both", element_pairs: str = "auto",
              precision_confidence: float = DEFAULT_CONFIDENCE) -> Dict[str, object]:
    """Fit, write ``out``; returns the report (see the module docstring).  ValueError when the
    model has no interaction head, a dataset does not fit the model, the sets have no GOING /
    YIELDING labels, or ``rule`` / ``objective`` is not one of ``RULE_CHOICES`` / ``OBJECTIVES``."""
    if rule not in RULE_CHOICES:
        raise ValueError(f"rule must be one of {RULE_CHOICES}, got {rule!r}")
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if labels not in LABEL_CHOICES:
        raise ValueError(f"labels must be one of {LABEL_CHOICES}, got {labels!r}")
    if not (0.0 <= precision_confidence < 1.0):
        raise ValueError(f"precision_confidence must be in [0, 1), got {precision_confidence!r}")
    if element_pairs not in ELEMENT_PAIR_CHOICES:
        raise ValueError(f"element_pairs must be one of {ELEMENT_PAIR_CHOICES}, got {element_pairs!r}")
    if not (0.0 < min_precision <= 1.0):
        raise ValueError(f"min_precision must be in (0, 1], got {min_precision!r}")
    datas = [data] if isinstance(data, str) else list(data)
    if not datas:
        raise ValueError("no validation data")
    lm = load_model(model_path)
    cfg = lm.model_config
    if not (cfg.model_kind == "tgn" and cfg.typed_interactions):
        raise ValueError(f"{model_path}: the model has no interaction head (model_kind={cfg.model_kind}, "
                         f"interaction_prediction={cfg.interaction_prediction}, "
                         f"interaction_types={cfg.interaction_types})")
    sets: List[LabelledEdges] = []
    for d in datas:
        if os.path.isfile(os.path.join(d, "manifest.json")):
            sets.append(dataset_edges(lm, d, split, max_scenes, batch_scenes))
        else:
            sets.extend(e for e, version in zip(recording_edges(lm, d, split), LABEL_VERSIONS)
                        if labels in ("both", version))
    seen: Dict[str, int] = {}
    for e in sets:  # one name per set (the same folder given twice: "name #2")
        seen[e.name] = seen.get(e.name, 0) + 1
        if seen[e.name] > 1:
            e.name = f"{e.name} #{seen[e.name]}"
    pooled = LabelledEdges.concat("all", sets)
    if not np.any(pooled.labels != _IGN):
        raise ValueError("fit: no GOING / YIELDING labels in the validation data")
    fin = np.isfinite(pooled.margin)
    missed = np.bincount(pooled.labels[~fin], minlength=3)[:3]
    thr, f1 = fit_threshold(pooled.margin[fin], pooled.direction[fin], pooled.labels[fin], missed)
    t_prior = prior_threshold(cfg.interaction_weights)
    z = float(NormalDist().inv_cdf(0.5 + 0.5 * precision_confidence)) if precision_confidence > 0 else 0.0
    gates = {(r, ep): fit_precision_gate([(*_scored(e, r, ep), e.labels) for e in sets], min_precision, z)
             for r, ep in _VARIANTS}
    rows = _set_rows(pooled, thr, t_prior, gates)
    per_set = {e.name: {"scenes": e.scenes, "labelled_edges": int(len(e.labels)),
                        "rows": _set_rows(e, thr, t_prior, gates)} for e in sets}
    f1_paths = rows["predicted paths (autolabeler v2)"]["going_yielding_macro_f1"]
    f1_modes = rows["predicted modes (autolabeler v2)"]["going_yielding_macro_f1"]
    recall = {v: _mean_recall(sets, v[0], gates[v], v[1]) for v in _VARIANTS}
    if objective == "f1":
        f1s = {PAIR_RULE: f1, PATHS_RULE: f1_paths, MODES_RULE: f1_modes}
        chosen = max((r for r in (PAIR_RULE, PATHS_RULE, MODES_RULE) if math.isfinite(f1s[r])),
                     key=lambda r: f1s[r], default=PAIR_RULE) if rule == "best" else rule
        decision_args = {"threshold": thr if chosen == PAIR_RULE else 0.0}
        pairs = False
    else:
        allowed = [v for v in _VARIANTS if (rule == "best" or v[0] == rule) and element_pairs in ("auto", _ON[v[1]])]
        usable = [v for v in allowed if gates[v] is not None]
        chosen, pairs = max(usable, key=lambda v: recall[v]) if usable else allowed[0]
        gate = gates[chosen, pairs]
        if chosen == PAIR_RULE:
            decision_args = {"threshold": gate if gate is not None else thr, "abstain": gate is None}
        else:
            decision_args = {"min_confidence": gate, "abstain": gate is None}
        decision_args["element_pairs"] = pairs and gate is not None
    fitted = {"split": split, "data": [os.path.basename(os.path.normpath(d)) for d in datas],
              "dataset_manifest_sha256": ",".join(_manifest_digest(d) for d in datas
                                                  if os.path.isfile(os.path.join(d, "manifest.json"))),
              "sets": [e.name for e in sets], "scenes": int(pooled.scenes), "labelled_edges": int(len(pooled.labels)),
              "objective": (("GOING / YIELDING precision >= %g on every set%s, then recall"
                             % (min_precision, f" ({precision_confidence:.0%} confidence)" if z else ""))
                            if objective == "precision" else "GOING / YIELDING macro F1"),
              "chosen_by": rule, "min_precision": min_precision, "precision_confidence": precision_confidence,
              "recording_labels": labels,
              "macro_f1": (rows[_row_name(chosen, pairs)]["going_yielding_macro_f1"]
                           if objective == "precision"
                           else {PAIR_RULE: f1, PATHS_RULE: f1_paths, MODES_RULE: f1_modes}[chosen]),
              "pair_margin_threshold": thr, "pair_margin_macro_f1": f1, "predicted_paths_macro_f1": f1_paths,
              "predicted_modes_macro_f1": f1_modes,
              **{f"{r}_precision_gate{'_element_pairs' if ep else ''}": gates[r, ep] for r, ep in _VARIANTS},
              **{f"{r}_gated_recall{'_element_pairs' if ep else ''}": recall[r, ep] for r, ep in _VARIANTS},
              "element_pairs_choice": element_pairs,
              "argmax_macro_f1": rows["argmax"]["going_yielding_macro_f1"], "prior_threshold": t_prior,
              "prior_macro_f1": rows["pair rule, prior-corrected"]["going_yielding_macro_f1"]}
    decision = InteractionDecision(fitted=finite_or_none(fitted), rule=chosen, **decision_args)
    write_meta(model_path, out, {META_KEY: decision.to_meta()})
    return {"model": model_path, "out": out, "data": datas, "decision": decision.to_meta(), "rows": rows,
            "sets": per_set}


def _rows_table(rows: Dict[str, Dict[str, object]]) -> List[str]:
    def f(x) -> str:
        return "" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.3f}"

    lines = ["| rule | threshold | GOING labelled / marked | GOING P / R / F1 | YIELDING P / R / F1 | macro F1 (G, Y) |",
             "|---|---|---|---|---|---|"]
    for name, r in rows.items():
        pc = r["per_class"]
        prf = [" / ".join(f(pc[c][k]) for k in ("precision", "recall", "f1")) for c in ("GOING", "YIELDING")]
        thr = "abstains" if "precision gate" in name and r["threshold"] is None else f(r["threshold"])
        lines.append(f"| {name} | {thr} | {r['labelled_going']} / {r['marked_going']} | {prf[0]} | {prf[1]} | "
                     f"{f(r['going_yielding_macro_f1'])} |")
    return lines


def format_report(rep: Dict[str, object]) -> str:
    fit = rep["decision"]["fitted"]
    lines = [f"interaction decision on {fit['split']} ({fit['scenes']} scenes, {fit['labelled_edges']} labelled edges; "
             f"objective: {fit['objective']})", "", "all sets pooled:", ""] + _rows_table(rep["rows"])
    for name, s in rep["sets"].items():
        lines += ["", f"{name} ({s['scenes']} scenes, {s['labelled_edges']} labelled edges):", ""]
        lines += _rows_table(s["rows"])
    d = InteractionDecision.from_meta({META_KEY: rep["decision"]})
    lines += ["", f"wrote {rep['out']} (rule {d.rule}: {d.describe()})"]
    return "\n".join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="tgn calibrate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", help="exported model (.pt from tgn export)")
    p.add_argument("--data", required=True, action="append",
                   help="validation set: a built dataset folder, a folder of imported recordings or one bag "
                        "(repeatable)")
    p.add_argument("--out", required=True, help="calibrated model to write (must differ from MODEL)")
    p.add_argument("--split", default="val", help="split to fit on (validation; never the test split)")
    p.add_argument("--max-scenes", type=int, default=0, help="0 = all scenes of a dataset's split")
    p.add_argument("--rule", default="best", choices=RULE_CHOICES,
                   help="rule to store: the best of the three on the sets (default), or this one")
    p.add_argument("--objective", default="precision", choices=OBJECTIVES,
                   help="precision (default): the lowest gate precise enough on every set; f1: the pooled macro F1")
    p.add_argument("--min-precision", type=float, default=MIN_PRECISION,
                   help="GOING / YIELDING precision every set must reach (--objective precision)")
    p.add_argument("--labels", default="both", choices=LABEL_CHOICES,
                   help="which autolabels of the recordings are validation sets: v1, v2 or both (default; "
                        "a dataset's sets are its own labels)")
    p.add_argument("--precision-confidence", type=float, default=DEFAULT_CONFIDENCE,
                   help="the confidence with which every set's precision must reach --min-precision (the lower "
                        "end of its Wilson interval; default 0.95; 0 = the point estimate)")
    p.add_argument("--element-pairs", default="auto", choices=ELEMENT_PAIR_CHOICES,
                   help="publish only pairs of vehicles with a traffic element neighbour each: auto (default: "
                        "where it keeps the higher recall), on, off (--objective precision)")
    p.add_argument("--batch-scenes", type=int, default=16)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--report", default="", help="also write the report as JSON here")
    args = p.parse_args(argv)
    if os.path.abspath(args.out) == os.path.abspath(args.model):
        print("tgn calibrate: --out must differ from MODEL (the input model is kept)", file=sys.stderr)
        return 2
    for d in args.data:
        if not os.path.exists(d):
            print(f"tgn calibrate: {d!r} does not exist (a dataset folder, a recordings folder or a bag)",
                  file=sys.stderr)
            return 2
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        rep = calibrate(args.model, args.data, args.out, args.split, args.max_scenes, args.batch_scenes, args.rule,
                        args.objective, args.min_precision, args.labels, args.element_pairs,
                        args.precision_confidence)
    except (ModelLoadError, ValueError) as exc:
        print(f"tgn calibrate: {exc}", file=sys.stderr)
        return 2
    print(format_report(rep))
    if args.report:
        os.makedirs(os.path.dirname(os.path.abspath(args.report)), exist_ok=True)
        with open(args.report, "w") as f:
            json.dump(finite_or_none(rep), f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
