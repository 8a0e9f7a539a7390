"""``tgn calibrate``: fit the interaction decision rule of an exported model on validation data.

    tgn calibrate MODEL --data DATASET --out MODEL_OUT [--split val] [--max-scenes 0]
                  [--rule best|pair_margin|predicted_paths] [--batch-scenes 16] [--threads 0]
                  [--report REPORT.json]

Runs the model on the split (``tgn evaluate``'s ``evaluate_model``, the same inference and the same
labelled pairs: the model's graph plus the labelled pairs its edge limits removed, counted as
IGNORING) and scores the two rules of ``tgn_ros.interactions.interaction_decision`` on every labelled actor
edge: the pair rule, whose threshold on the pair margin is fitted there to maximise the GOING /
YIELDING macro F1, and the ``predicted_paths`` rule (the autolabeler v2 on the model's predicted
paths; nothing to fit).  ``--rule best`` (default) stores the one with the higher macro F1 on the
split; ``pair_margin`` / ``predicted_paths`` store that one.  MODEL_OUT is MODEL with
``meta.json["interaction_decision"]`` added (replaced if MODEL had one); the weights are
unchanged.  The node, ``tgn replay`` / ``tgn demo`` and ``tgn evaluate`` then label interactions
with the rule (one decision per actor pair).

Printed (and with ``--report`` written as JSON): GOING / YIELDING precision / recall / F1 on the
split for the argmax, the pair rule at threshold 0, the prior-corrected threshold (undoing the
training class weights), the fitted threshold and the predicted-paths rule.  Fit on the
validation split only; score the test split once afterwards with ``tgn evaluate``.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
from typing import Dict, List, Optional

import numpy as np
import torch

from ..config import PipelineConfig
from ..evaluation.batch_metrics import Accumulator
from ..training.dataset import GraphDataset
from ..interactions.interaction_decision import (META_KEY, PAIR_RULE, PATHS_RULE, InteractionDecision, fit_threshold, labels_at,
                                    prior_threshold)
from ..metrics import classification_report, finite_or_none
from ..model.export import ModelLoadError, load_model, write_meta
from ..types import INTERACTION_NAMES
from .evaluate import EvalModel, evaluate_model, same_pipeline


def _report(y_true: np.ndarray, y_pred: np.ndarray) -> Dict[str, object]:
    r = classification_report(y_true, y_pred, INTERACTION_NAMES)
    pc = r["per_class"]
    f1 = [pc[n]["f1"] for n in ("GOING", "YIELDING")]
    r["going_yielding_macro_f1"] = float(np.nanmean(f1)) if any(math.isfinite(x) for x in f1) else math.nan
    return r


def _manifest_digest(data: str) -> str:
    with open(os.path.join(data, "manifest.json"), "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()[:16]


RULE_CHOICES = ("best", PAIR_RULE, PATHS_RULE)


def calibrate(model_path: str, data: str, out: str, split: str = "val", max_scenes: int = 0,
              batch_scenes: int = 16, rule: str = "best") -> Dict[str, object]:
    """Fit, write ``out``; returns the report (see the module docstring).  ValueError when the
    model has no interaction head, the dataset does not fit the model or has no GOING / YIELDING
    labels on the split, or ``rule`` is not one of ``RULE_CHOICES``."""
    if rule not in RULE_CHOICES:
        raise ValueError(f"rule must be one of {RULE_CHOICES}, got {rule!r}")
    lm = load_model(model_path)
    cfg = lm.model_config
    if not (cfg.model_kind == "tgn" and cfg.typed_interactions):
        raise ValueError(f"{model_path}: the model has no interaction head (model_kind={cfg.model_kind}, "
                         f"interaction_prediction={cfg.interaction_prediction}, "
                         f"interaction_types={cfg.interaction_types})")
    with open(os.path.join(data, "manifest.json")) as f:
        pipe = PipelineConfig.from_dict(json.load(f)["params"]["pipeline_config"])
    if not same_pipeline(pipe, lm.pipeline_config):
        raise ValueError(f"dataset {data!r} was built with another pipeline (raster / history) than {model_path}")
    ds = GraphDataset(data, split, graph=lm.pipeline_config.graph)
    if not len(ds):
        raise ValueError(f"dataset {data!r} has no {split!r} scenes")
    m = EvalModel("model", lm.module, cfg, lm.pipeline_config, model_path, decision=None)
    # the accumulator's own decisions are the predicted-paths rule's; the margins are the pair rule's
    acc = Accumulator(cfg.horizon, decision=InteractionDecision(rule=PATHS_RULE), collect_margins=True, dt=cfg.dt)
    evaluate_model(m, ds, batch_scenes, max_scenes, accumulator=acc)
    margin = np.concatenate(acc.margins) if acc.margins else np.zeros(0)
    direction = np.concatenate(acc.directions) if acc.directions else np.zeros(0, np.int64)
    labels = np.concatenate(acc.margin_labels) if acc.margin_labels else np.zeros(0, np.int64)
    missed = acc.missed.copy()
    thr, f1 = fit_threshold(margin, direction, labels, missed)
    missed_true = np.repeat(np.arange(3), missed)
    y_true = np.concatenate([labels, missed_true])

    def rule_at(t: float) -> Dict[str, object]:
        return _report(y_true, np.concatenate([labels_at(margin, direction, t), np.zeros_like(missed_true)]))

    argmax_pred = np.concatenate(acc.argmax_pred) if acc.argmax_pred else np.zeros(0, np.int64)
    argmax = _report(y_true, np.concatenate([argmax_pred, np.zeros_like(missed_true)]))
    paths = _report(np.concatenate(acc.inter_true) if acc.inter_true else np.zeros(0, np.int64),
                    np.concatenate(acc.inter_pred) if acc.inter_pred else np.zeros(0, np.int64))
    t_prior = prior_threshold(cfg.interaction_weights)
    rows = {"argmax": {"threshold": None, **argmax}, "pair rule, threshold 0": {"threshold": 0.0, **rule_at(0.0)},
            "pair rule, prior-corrected": {"threshold": t_prior, **rule_at(t_prior)},
            "pair rule, fitted": {"threshold": thr, **rule_at(thr)},
            "predicted paths (autolabeler v2)": {"threshold": None, **paths}}
    f1_paths = paths["going_yielding_macro_f1"]
    if rule == "best":
        chosen = PATHS_RULE if math.isfinite(f1_paths) and f1_paths > f1 else PAIR_RULE
    else:
        chosen = rule
    n = min(len(ds), max_scenes) if max_scenes else len(ds)
    fitted = {"split": split, "dataset_manifest_sha256": _manifest_digest(data),
              "scenes": int(n), "labelled_edges": int(len(y_true)),
              "objective": "GOING / YIELDING macro F1", "chosen_by": rule,
              "macro_f1": f1 if chosen == PAIR_RULE else f1_paths,
              "pair_margin_threshold": thr, "pair_margin_macro_f1": f1, "predicted_paths_macro_f1": f1_paths,
              "argmax_macro_f1": argmax["going_yielding_macro_f1"], "prior_threshold": t_prior,
              "prior_macro_f1": rows["pair rule, prior-corrected"]["going_yielding_macro_f1"]}
    decision = InteractionDecision(threshold=thr if chosen == PAIR_RULE else 0.0, fitted=finite_or_none(fitted),
                                   rule=chosen)
    write_meta(model_path, out, {META_KEY: decision.to_meta()})
    return {"model": model_path, "out": out, "data": data, "decision": decision.to_meta(), "rows": rows}


def format_report(rep: Dict[str, object]) -> str:
    def f(x) -> str:
        return "" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.3f}"

    fit = rep["decision"]["fitted"]
    lines = [f"interaction decision on {fit['split']} ({fit['scenes']} scenes, {fit['labelled_edges']} labelled edges)",
             "", "| rule | threshold | GOING P / R / F1 | YIELDING P / R / F1 | macro F1 (G, Y) |",
             "|---|---|---|---|---|"]
    for name, r in rep["rows"].items():
        pc = r["per_class"]
        prf = [" / ".join(f(pc[c][k]) for k in ("precision", "recall", "f1")) for c in ("GOING", "YIELDING")]
        lines.append(f"| {name} | {f(r['threshold'])} | {prf[0]} | {prf[1]} | {f(r['going_yielding_macro_f1'])} |")
    d = InteractionDecision.from_meta({META_KEY: rep["decision"]})
    lines += ["", f"wrote {rep['out']} (rule {d.rule}: {d.describe()})"]
    return "\n".join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="tgn calibrate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", help="exported model (.pt from tgn export)")
    p.add_argument("--data", required=True, help="built dataset folder")
    p.add_argument("--out", required=True, help="calibrated model to write (must differ from MODEL)")
    p.add_argument("--split", default="val", help="split to fit on (validation; never the test split)")
    p.add_argument("--max-scenes", type=int, default=0, help="0 = all scenes of the split")
    p.add_argument("--rule", default="best", choices=RULE_CHOICES,
                   help="rule to store: the better of the two on the split (default), or this one")
    p.add_argument("--batch-scenes", type=int, default=16)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--report", default="", help="also write the report as JSON here")
    args = p.parse_args(argv)
    if os.path.abspath(args.out) == os.path.abspath(args.model):
        print("tgn calibrate: --out must differ from MODEL (the input model is kept)", file=sys.stderr)
        return 2
    if not os.path.isfile(os.path.join(args.data, "manifest.json")):
        print(f"tgn calibrate: dataset {args.data!r} has no manifest.json", file=sys.stderr)
        return 2
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        rep = calibrate(args.model, args.data, args.out, args.split, args.max_scenes, args.batch_scenes, args.rule)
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
