"""``tgn fit-cv-blend``: fit a model's speed-dependent blend with constant velocity on validation recordings.

    tgn fit-cv-blend MODEL --data RECORDINGS [--data RECORDINGS ...] --out MODEL_OUT [--split val]
                     [--step 0.05] [--min-samples 20] [--report REPORT.json]

Each ``--data`` is a folder of imported recordings (``tgn import``: the bags whose
``<bag>.info.json`` split is ``--split``), one validation set.  Every recording runs through the
node's inference path twice (``evaluation.runner.predict_record``, with the node's default
kinematic fallback): once with the model's own paths and once with constant velocity from the
node's current velocity estimate (a blend of weight 0), so that the blend of any weight is
c + w (m - c) of the two (the blend is linear, and so is the step from the node frame to the map
frame).

The knots are the middles of the speed bands of ``tgn_ros.evaluation.speed_bands`` (0.5, 2, 4.5,
8, 12.5, 17.5 m/s; ``cv_blend.knots_for_bands``); their weights (grid ``--step`` in [0, 1]) are
chosen by coordinate descent from all-ones to minimise the mean, over every (set, speed band) with
at least ``--min-samples`` scored samples, of the band's ADE divided by constant velocity's ADE on
the same samples (the ``tgn real-eval`` baseline): every band of every set counts the same, so a
band behind constant velocity costs as much as one of the same size ahead of it.  The bands of the
score are those of ``tgn real-eval`` (the speed from the true positions); the blend reads the
node's speed estimate (module ``tgn_ros.model.cv_blend``).

MODEL_OUT is MODEL with ``meta.json["cv_blend"]`` added (replaced if MODEL had one); the weights are
unchanged.  Printed (and with ``--report`` written as JSON): per set and band, samples, ADE / FDE of
constant velocity, the model and the blend.  Fit on validation only; score the test splits once
afterwards.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

import numpy as np
import torch

from msg_adapters.scenario import read_scenario

from ..evaluation.ground_truth import GroundTruth
from ..evaluation.replay_metrics import REFERENCE
from ..evaluation.runner import load_any_model, predict_record
from ..evaluation.samples import collect_samples, concat
from ..evaluation.speed_bands import BAND_LABELS, SPEED_BANDS, sample_errors, speed_band
from ..metrics import finite_or_none
from ..model.cv_blend import META_KEY, CVBlend, knots_for_bands
from ..model.export import ModelLoadError, write_meta
from .real_eval import find_bags


@dataclass
class BlendSet:
    """One validation set's scored samples (S of them): ``gt`` / ``model`` / ``cv_node`` / ``cv``
    (S, T, 2) map frame -- the truth, the model's paths, constant velocity from the node's speed
    estimate and the baseline's constant velocity from the true positions; ``node_speed`` (S,) the
    node's current speed estimate (what the blend reads), ``band`` (S,) the index of the sample's
    ``SPEED_BANDS`` band by its true speed (what the score reads)."""

    name: str
    gt: np.ndarray
    model: np.ndarray
    cv_node: np.ndarray
    cv: np.ndarray
    node_speed: np.ndarray
    band: np.ndarray

    def blended(self, blend: CVBlend) -> np.ndarray:
        """(S, T, 2) the blend's paths."""
        w = blend.weight(self.node_speed)[:, None, None]
        return self.cv_node + w * (self.model - self.cv_node)


def recording_set(name: str, data: str, split: str, lm) -> BlendSet:
    """The ``BlendSet`` of the ``split`` recordings under ``data`` (module docstring); ValueError
    when there are none or none has a scored sample."""
    bags = find_bags(data, split)
    if not bags:
        raise ValueError(f"{data}: no recordings with split {split!r} (tgn import)")
    return bag_set(name, bags, lm)


def bag_set(name: str, bags: Sequence[str], lm) -> BlendSet:
    """The ``BlendSet`` of the recordings ``bags`` (each with its side map) through model ``lm``;
    ValueError when none has a scored sample."""
    zero = CVBlend((0.0,), (0.0,))
    parts = []
    for bag in bags:
        rec = read_scenario(bag)
        gt = GroundTruth.from_events(rec.events, rec.true_lights)
        elems = np.array([e.position for e in rec.map_data.elements]).reshape(-1, 2)
        with torch.inference_mode():
            own = predict_record(rec, lm, cv_blend=False)
            flat = predict_record(rec, lm, cv_blend=zero)
        s = collect_samples(own, gt, "model", elems, recording=os.path.relpath(bag))
        c = collect_samples(flat, gt, "cv_node", elems, recording=os.path.relpath(bag))
        if s.actor_ids != c.actor_ids or not np.array_equal(s.scene, c.scene):
            raise ValueError(f"{bag}: the two passes predicted different actors")
        s.pred["cv_node"] = c.pred["cv_node"]
        parts.append(s.select(np.flatnonzero(s.scored & c.scored)))
    s = concat(parts)
    if not len(s):
        raise ValueError(f"{name}: no scored samples in its recordings")
    cv_node = np.asarray(s.pred["cv_node"], np.float64)
    dt = lm.pipeline_config.history.dt
    node_speed = np.linalg.norm(cv_node[:, 1] - cv_node[:, 0], axis=-1) / dt
    return BlendSet(name, np.asarray(s.gt, np.float64), np.asarray(s.pred["model"], np.float64), cv_node,
                    np.asarray(s.pred[REFERENCE], np.float64), node_speed, speed_band(s.speed))


def _ade(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(S,) mean displacement error over the horizon of pred, gt (S, T, 2) (``speed_bands.sample_errors``)."""
    return sample_errors(pred, gt)[0].mean(axis=1)


def band_scores(sets: Sequence[BlendSet], blend: CVBlend, min_samples: int) -> Dict[str, float]:
    """"set / band" -> ratio of the blend's ADE to constant velocity's, for the (set, band) cells
    with at least ``min_samples`` samples."""
    out = {}
    for st in sets:
        err, ref = _ade(st.blended(blend), st.gt), _ade(st.cv, st.gt)
        for k, label in enumerate(BAND_LABELS):
            sel = st.band == k
            if sel.sum() >= min_samples and ref[sel].mean() > 0:
                out[f"{st.name} / {label}"] = float(err[sel].mean() / ref[sel].mean())
    return out


def objective(sets: Sequence[BlendSet], blend: CVBlend, min_samples: int) -> float:
    """Mean of ``band_scores`` (lower is better)."""
    r = band_scores(sets, blend, min_samples)
    return float(np.mean(list(r.values()))) if r else float("inf")


def fit_blend(sets: Sequence[BlendSet], step: float = 0.05, min_samples: int = 20, rounds: int = 4) -> CVBlend:
    """Knot weights by coordinate descent on the grid 0, step, ..., 1 from all-ones (module
    docstring); a tie keeps the larger weight (more of the model)."""
    knots = knots_for_bands([lo for lo, _ in SPEED_BANDS])
    grid = np.round(np.arange(0.0, 1.0 + step / 2, step), 6)[::-1]
    weights = [1.0] * len(knots)
    best = objective(sets, CVBlend(knots, tuple(weights)), min_samples)
    for _ in range(rounds):
        changed = False
        for k in range(len(knots)):
            for g in grid:
                trial = list(weights)
                trial[k] = float(g)
                score = objective(sets, CVBlend(knots, tuple(trial)), min_samples)
                if score < best - 1e-9:
                    best, weights, changed = score, trial, True
        if not changed:
            break
    return CVBlend(knots, tuple(weights))


def fit_into(model_path: str, sets: Sequence[BlendSet], out: str, step: float = 0.05, min_samples: int = 20,
             split: str = "val") -> CVBlend:
    """Fit the blend on ``sets`` (``fit_blend``) and write ``out``: the model at ``model_path`` with
    it in ``meta.json["cv_blend"]``, ``fitted`` saying on what and how well; returns it.
    ValueError when no (set, speed band) has ``min_samples`` samples (nothing to fit on)."""
    if not band_scores(sets, CVBlend((0.0,), (1.0,)), min_samples):
        raise ValueError(f"no speed band of {', '.join(s.name for s in sets)} has {min_samples} scored samples "
                         f"({', '.join(str(len(s.gt)) for s in sets)} in all): too few to fit a blend on")
    blend = fit_blend(sets, step, min_samples)
    fitted = {"split": split, "sets": [s.name for s in sets], "samples": [int(len(s.gt)) for s in sets],
              "objective": "mean over (set, speed band) of ADE / constant-velocity ADE",
              "min_samples": min_samples, "step": step,
              "score_model": objective(sets, CVBlend((0.0,), (1.0,)), min_samples),
              "score_blend": objective(sets, blend, min_samples),
              "band_scores": band_scores(sets, blend, min_samples)}
    blend = CVBlend(blend.speeds, blend.weights, finite_or_none(fitted))
    write_meta(model_path, out, {META_KEY: blend.to_meta()})
    return blend


def set_rows(sets: Sequence[BlendSet], blend: CVBlend) -> List[Dict[str, object]]:
    """Per set and band (and all speeds): samples, ADE / FDE of constant velocity, model, blend."""
    rows = []
    for st in sets:
        paths = {"cv": st.cv, "model": st.model, "blend": st.blended(blend)}
        for k, label in list(enumerate(BAND_LABELS)) + [(-1, "all speeds")]:
            sel = (st.band == k) if k >= 0 else np.ones(len(st.band), bool)
            if not sel.any():
                continue
            row: Dict[str, object] = {"set": st.name, "band": label, "n": int(sel.sum())}
            for name, p in paths.items():
                err = sample_errors(p[sel], st.gt[sel])[0]
                row[f"{name}_ade"] = float(err.mean(axis=1).mean())
                row[f"{name}_fde"] = float(err[:, -1].mean())
            rows.append(row)
    return rows


def format_rows(rows: Sequence[Dict[str, object]]) -> List[str]:
    lines = ["| set | speed (m/s) | n | CV ADE / FDE | model ADE / FDE (vs CV) | blend ADE / FDE (vs CV) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        def cell(name: str) -> str:
            return (f"{r[f'{name}_ade']:.2f} / {r[f'{name}_fde']:.2f} "
                    f"({100 * (r[f'{name}_ade'] / r['cv_ade'] - 1):+.1f} %)")
        lines.append(f"| {r['set']} | {r['band']} | {r['n']} | {r['cv_ade']:.2f} / {r['cv_fde']:.2f} | "
                     f"{cell('model')} | {cell('blend')} |")
    return lines


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="tgn fit-cv-blend", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model", help="exported model (TorchScript .pt)")
    p.add_argument("--data", action="append", required=True, help="folder of imported recordings (repeatable)")
    p.add_argument("--out", required=True, help="model to write with the blend (must differ from MODEL)")
    p.add_argument("--split", default="val")
    p.add_argument("--step", type=float, default=0.05, help="grid step of the knot weights")
    p.add_argument("--min-samples", type=int, default=20, help="fewest samples for a (set, band) to count")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--report", default=None, help="write the report as JSON here")
    args = p.parse_args(argv)
    if os.path.abspath(args.out) == os.path.abspath(args.model):
        print("tgn fit-cv-blend: --out must differ from MODEL (the input model is kept)", file=sys.stderr)
        return 2
    if not (0.0 < args.step <= 1.0):
        print(f"tgn fit-cv-blend: --step must be in (0, 1], got {args.step}", file=sys.stderr)
        return 2
    torch.set_num_threads(max(1, args.threads))
    try:
        lm = load_any_model(args.model)
        sets = [recording_set(os.path.basename(os.path.normpath(d)), d, args.split, lm) for d in args.data]
        blend = fit_into(args.model, sets, args.out, args.step, args.min_samples, args.split)
    except (ModelLoadError, ValueError, OSError) as exc:
        print(f"tgn fit-cv-blend: {exc}", file=sys.stderr)
        return 1
    rows = set_rows(sets, blend)
    print(f"cv_blend: {blend.describe()}")
    print(f"score (mean ADE / CV over the set-band cells): model {blend.fitted['score_model']:.3f}, "
          f"blend {blend.fitted['score_blend']:.3f}")
    print("\n".join(format_rows(rows)))
    print(f"wrote {args.out}")
    if args.report:
        with open(args.report, "w", encoding="utf-8") as f:
            json.dump({"model": args.model, "out": args.out, "cv_blend": blend.to_meta(), "rows": rows}, f, indent=1)
    return 0
