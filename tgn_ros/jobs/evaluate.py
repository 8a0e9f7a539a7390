"""``tgn evaluate``: compare models on the held-out test networks.

    tgn evaluate --data work_data/ds_full [--data work_data/ds_full_er] \
                 --model tgn=runs/tgn/best.pt --model rasternet=runs/rasternet/best.pt ... \
                 [--constvel] [--map-based] --out results/ [--max-scenes 1500] [--split test]

Each ``--model NAME=PATH`` is a training checkpoint or an exported TorchScript file; it is run
on the dataset (among the ``--data`` folders) whose pipeline config matches the one it was
trained with (elements as nodes vs raster channels, resolution).  Metrics
(``tgn_ros.evaluation.batch_metrics`` on ``tgn_ros.metrics``, the code of ``tgn replay --metrics``):

* ADE / FDE at 6 s and collision rate over actors with a full 6 s future, and the same on the
  paper's "target" subset (future mean speed differs from past mean speed by >= 5 m/s);
* interaction accuracy, per-class precision / recall / F1 on autolabelled actor-actor pairs:
  the edges of the model's own graph (its ``GraphSpec`` actor-edge limits applied to the stored
  all-pairs graphs) plus the labelled pairs those limits removed, counted as predicted IGNORING
  (so models on different graphs are scored on the same pairs); a model whose metadata holds a
  calibrated interaction rule (``tgn calibrate``, ``tgn_ros.interactions.interaction_decision``) is scored with
  that rule's labels (the ones the node publishes), other models with the argmax;
* accuracy of inferred states of lights hidden in the input, beside the majority-class baseline
  (most frequent known light state of the validation split);
* ADE / FDE and the along- / cross-track error at 6 s by speed band (the input's current speed,
  ``tgn_ros.evaluation.speed_bands``), all actors and target, each model beside constant
  velocity (``--constvel``) on the same actors;
* ``--map-based``: the map-based baseline (Autoware's ``map_based_prediction`` on each scene's map,
  ``<bag>.map.json.gz`` beside the scene's bag; ``tgn_ros.evaluation.map_baseline``) on the same
  actors of the first ``--data`` folder, from the inputs the models see (current pose and velocity,
  the observed past positions): ``map_based`` (its most likely path) and ``map_based, best of
  paths`` (minADE / minFDE), rows beside the models;
* several futures (``tgn_ros.evaluation.multimodal``): per model (a K-mode model's modes, sorted and
  through the kinematic fallback; any other K = 1), constant velocity (K = 1) and ``map_based``
  (its paths and confidences): most likely ADE / FDE, minADE_K / minFDE_K, miss rate (no path
  within 2 m at 6 s), brier-minFDE and Autoware's ``perception_online_evaluator`` path deviation
  at 1, 2, 3 and 5 s (objects above 1 m/s); ``eval.json`` ``<model>.all.multimodal``.

A model's paths go through ``tgn_ros.model.path_checks`` as in the node: the kinematic fallback of
the flags (off by default here), then the constant-velocity blend of its metadata
(``tgn_ros.model.cv_blend``; ``--no-cv-blend``: the model's own paths).

Writes ``eval_table.md`` / ``eval_table.csv`` / ``eval.json``, ``ade_by_horizon.png``
(``tgn_ros.render.charts``) and a few rendered scenes ``scene_*.png`` (predicted vs true paths,
predicted interaction arrows; ``tgn_ros.render.batch_scene``).

``--edge-probs`` (a diagnostic; use it on the validation split) changes what models with a typed
RecurrentGraphDecoder get as edge probabilities (an override through ``decode``): ``oracle`` = the
autolabelled interaction of every labelled edge of the model's graph, one-hot (the model's own
probabilities on the other edges); ``hard`` = the one-hot of the model's own most likely class on
every edge (the control: one-hot inputs the decoder never saw in training, without new
information; "most likely" = the model's own decision, its calibrated rule when it has one).
The trajectory columns show what the decoder makes of them; the interaction columns stay those
of the model's own predictions.  Other models run unchanged.

``--resume``: each model's metrics are also kept in ``OUT/cache/`` under a key of everything they
depend on (model file bytes, dataset manifest, split, scene limit, precision in effect, edge probs, the
source of tgn_ros / msg_adapters and the torch version); a
later run with ``--resume`` reuses them instead of running that model again (its scene renders are
not redrawn), so a comparison can grow one model at a time as trainings finish.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import hashlib
import json
import math
import os
import sys
from typing import Dict, List, Optional, Tuple

import numpy as np
import torch
from tqdm import tqdm

from ..config import PipelineConfig
from msg_adapters.scenario import map_path_for

from ..evaluation.batch_metrics import Accumulator, batch_edge_labels, map_based_positions
from ..evaluation.map_baseline import MAP_BASED, MAP_BASED_BEST, map_predictor
from ..evaluation.multimodal import multimodal_rows
from ..evaluation.speed_bands import band_table
from ..interactions.interaction_decision import InteractionDecision
from ..metrics import finite_or_none
from ..model.config import preset
from ..model.device import module_device, resolve_device
from ..model.export import ModelLoadError, load_model, model_from_checkpoint
from ..model.cv_blend import CVBlend
from ..model.kinematic_fallback import FallbackSpec
from ..model.onnx_runtime import load_onnx_model
from ..model.path_checks import checked_paths
from ..model.precision import PRECISIONS, set_map_encoder_precision
from ..model.registry import build_model
from ..predictor import run_model
from ..render.batch_scene import render_batch_scene
from ..render.charts import horizon_curves
from ..scene.graph_batch import collate
from ..scene.map_format import MapFormatError, load_map
from ..training.dataset import GraphDataset
from ..types import LIGHT_CLASS_NAMES

EDGE_PROBS = ("predicted", "oracle", "hard")  # --edge-probs (module docstring)


class EvalModel:
    """A model to evaluate: a torch module (eager or scripted) with its configs."""

    def __init__(self, name: str, module, model_cfg, pipeline_cfg: PipelineConfig, path: str,
                 decision: Optional[InteractionDecision] = None, cv_blend: Optional[CVBlend] = None):
        self.name, self.module, self.model_cfg, self.pipeline_cfg, self.path = name, module, model_cfg, pipeline_cfg, path
        self.precision = "float32"  # map encoder precision in effect (tgn_ros.model.precision)
        self.decision = decision  # calibrated interaction rule from the metadata, None = argmax
        self.cv_blend = cv_blend  # constant-velocity blend from the metadata (tgn_ros.model.cv_blend), None = none


def load_eval_model(name: str, path: str, device: torch.device = torch.device("cpu")) -> EvalModel:
    """A training checkpoint or an exported model at ``path``, its weights on ``device``; an
    ``.onnx`` file runs in ONNX Runtime on the CPU (``--edge-probs predicted`` only)."""
    if path.endswith(".onnx"):
        if device.type != "cpu":
            raise ModelLoadError(f"{path}: ONNX Runtime runs on the CPU only (--device cpu)")
        lm = load_onnx_model(path)
        return EvalModel(name, lm.module, lm.model_config, lm.pipeline_config, path,
                         InteractionDecision.from_meta(lm.meta), CVBlend.from_meta(lm.meta))
    try:
        module, ckpt = model_from_checkpoint(path)
        return EvalModel(name, module.to(device), ckpt["model_config"], ckpt["pipeline_config"], path)
    except ModelLoadError as first:
        try:
            lm = load_model(path, map_location=str(device))
        except ModelLoadError:
            raise first from None
        return EvalModel(name, lm.module, lm.model_config, lm.pipeline_config, path,
                         InteractionDecision.from_meta(lm.meta), CVBlend.from_meta(lm.meta))


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """sha256 of every ``.py`` file of the tgn_ros and msg_adapters packages (evaluation, metrics,
    dataset and model code), with the torch version: part of the ``--resume`` key."""
    h = hashlib.sha256(torch.__version__.encode())
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    for pkg in ("tgn_ros", "msg_adapters"):
        for dirpath, dirnames, filenames in sorted(os.walk(os.path.join(root, pkg))):
            dirnames.sort()
            for name in sorted(filenames):
                if name.endswith(".py"):
                    path = os.path.join(dirpath, name)
                    h.update(os.path.relpath(path, root).encode())
                    with open(path, "rb") as f:
                        h.update(f.read())
    return h.hexdigest()


def cache_key(m: EvalModel, dataset_dir: str, split: str, max_scenes: int, precision: str,
              edge_probs: str = "predicted", fallback: FallbackSpec = FallbackSpec(max_accel=0.0, max_lateral_accel=0.0, off_map=False)
              ) -> str:
    """Hex digest of everything a model's metrics depend on (see the module docstring);
    ``precision`` = the map-encoder precision in effect."""
    h = hashlib.sha256(code_digest().encode())
    if m.path:
        with open(m.path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
    with open(os.path.join(dataset_dir, "manifest.json"), "rb") as f:
        h.update(f.read())
    h.update(json.dumps([m.name, m.model_cfg.to_dict() if hasattr(m.model_cfg, "to_dict") else str(m.model_cfg),
                         m.pipeline_cfg.to_dict(), split, int(max_scenes), precision]
                        + ([] if edge_probs == "predicted" else [edge_probs])
                        + ([] if m.cv_blend is not None else ["no cv_blend"])
                        + ([] if not fallback.active else [dataclasses.asdict(fallback)]),
                        sort_keys=True, default=str).encode())
    return h.hexdigest()[:20]


def constvel_model(pipeline_cfg: PipelineConfig) -> EvalModel:
    cfg = preset("constvel", pipeline_cfg)
    return EvalModel(CONSTVEL, build_model(cfg).eval(), cfg, pipeline_cfg, "")


def same_pipeline(a: PipelineConfig, b: PipelineConfig) -> bool:
    return a.raster == b.raster and a.history == b.history


def oracle_edge_probs(predicted: np.ndarray, edge_labels: np.ndarray) -> np.ndarray:
    """(E, 3) edge probabilities: one-hot autolabels where ``edge_labels`` (E,) >= 0, else ``predicted``."""
    probs = np.array(predicted, np.float32, copy=True)
    lab = edge_labels >= 0
    probs[lab] = np.eye(3, dtype=np.float32)[edge_labels[lab]]
    return probs


def hard_edge_probs(predicted: np.ndarray, labels: Optional[np.ndarray] = None) -> np.ndarray:
    """(E, 3) one-hot of ``labels`` (E,) (the model's decisions), or of the most likely class of
    ``predicted`` (E, 3) when None, on every edge."""
    if not len(predicted):
        return np.zeros((0, 3), np.float32)
    return np.eye(3, dtype=np.float32)[np.argmax(predicted, axis=1) if labels is None else labels]


def evaluate_model(m: EvalModel, dataset, batch_scenes: int, max_scenes: int,
              edge_probs: str = "predicted", accumulator: Optional[Accumulator] = None,
              fallback: FallbackSpec = FallbackSpec(max_accel=0.0, max_lateral_accel=0.0, off_map=False)
              ) -> Tuple[Dict[str, object], list]:
    """Metrics of one model over the first ``max_scenes`` scenes (0 = all); ``edge_probs``
    "oracle" / "hard": what the typed decoder gets instead of its own probabilities (module docstring).
    ``accumulator``: the ``Accumulator`` to fill (e.g. one collecting margins), default a new one
    with the model's decision rule."""
    acc = accumulator if accumulator is not None else Accumulator(m.model_cfg.horizon, m.decision, dt=m.model_cfg.dt)
    device = module_device(m.module)  # where load_eval_model put the weights (--device)
    kept = []
    n = min(len(dataset), max_scenes) if max_scenes else len(dataset)
    has_i = m.model_cfg.model_kind == "tgn" and m.model_cfg.typed_interactions
    has_l = m.model_cfg.model_kind == "tgn" and m.model_cfg.light_prediction and m.model_cfg.elements_as_nodes
    if edge_probs not in EDGE_PROBS:
        raise ValueError(f"edge_probs must be one of {EDGE_PROBS}, got {edge_probs!r}")
    override = edge_probs != "predicted" and m.model_cfg.decoder_reads_edge_probs
    with torch.inference_mode():
        for i in tqdm(range(0, n, batch_scenes), desc=f"evaluate {m.name}", unit="batch"):
            items = [dataset[j] for j in range(i, min(i + batch_scenes, n))]
            dropped = sum((it.meta.get("dropped_edge_labels", np.zeros(3, np.int64)) for it in items),
                          np.zeros(3, np.int64))
            b = collate(items)
            tensors = b.to_tensors()
            out = {k: v.numpy() for k, v in run_model(m.module, tensors, device=device).items()}
            if override and b.num_edges:
                probs = torch.from_numpy(oracle_edge_probs(out["edge_probs"], b.edge_labels)
                                         if edge_probs == "oracle" else
                                         hard_edge_probs(out["edge_probs"],
                                                         batch_edge_labels(b, out, m.decision, m.model_cfg.dt)))
                forced = run_model(m.module, tensors, edge_probs=probs, device=device)
                for key in ("traj", "mode_traj", "mode_logits"):  # interaction / light columns: the model's own
                    if key in forced:
                        out[key] = forced[key].numpy()
            if m.model_cfg.model_kind != "constvel":
                out, _ = checked_paths(out, b.past_states, b.rasters, b.is_actor, b.edge_index, m.model_cfg.dt,
                                       fallback, m.cv_blend)
            acc.add(b, out, has_i, has_l, dropped)
            if len(kept) < 3 and b.num_edges and (b.edge_labels > 0).any():
                first = int(b.node_scene[b.edge_index[0, int(np.argmax(b.edge_labels > 0))]])
                kept.append((b, dict(out, edge_labels=batch_edge_labels(b, out, m.decision, m.model_cfg.dt)),
                             dataset.scene_names[i + first]))
    r = acc.result()
    if "interactions" in r:
        r["interaction_rule"] = m.decision.describe() if m.decision else "argmax"
    return r, kept


def map_based_results(ds, batch_scenes: int, max_scenes: int, horizon: int, dt: float
                      ) -> Tuple[Dict[str, object], Dict[str, object]]:
    """(``MAP_BASED``, ``MAP_BASED_BEST``) metrics over the first ``max_scenes`` scenes (0 = all) of
    ``ds``, one predictor per map file (module docstring); raises ``MapFormatError`` for a scene
    without a readable map."""
    bags = {e["name"]: e["bag"] for e in ds.manifest["scenarios"]}
    predictors: Dict[str, object] = {}

    def predictor(scene_name: str):
        path = map_path_for(bags[scene_name]) if scene_name in bags else ""
        if path not in predictors:
            if not os.path.isfile(path):
                raise MapFormatError(f"scene {scene_name!r}: no map {path!r} beside its bag (--map-based)")
            predictors[path] = map_predictor(load_map(path), horizon, dt)
        return predictors[path]

    most, best = Accumulator(horizon, dt=dt), Accumulator(horizon, dt=dt)
    n = min(len(ds), max_scenes) if max_scenes else len(ds)
    for i in tqdm(range(0, n, batch_scenes), desc=f"evaluate {MAP_BASED}", unit="batch"):
        b = collate([ds[j] for j in range(i, min(i + batch_scenes, n))])
        ml, paths, conf = map_based_positions(b, [predictor(ds.scene_names[j])
                                                  for j in range(i, min(i + batch_scenes, n))], dt)
        most.add_positions(b, ml)
        best.add_positions(b, ml, paths, confidences=conf)
    return most.result(), best.result()


def majority_light_baseline(val_ds, test_hidden: np.ndarray) -> Tuple[str, float]:
    counts = val_ds.label_counts()["lights"] if len(val_ds) else np.ones(3)
    k = int(np.argmax(counts))
    acc = float(np.mean(test_hidden == k)) if len(test_hidden) else math.nan
    return LIGHT_CLASS_NAMES[k], acc


CONSTVEL = "constant velocity"  # the --constvel model's name


def band_rows(results: Dict[str, Dict[str, object]]) -> List[str]:
    """Markdown lines of the by-speed-band table (``speed_bands.band_table``) of ``results``' models
    (those with bands), constant velocity beside each; [] when none has bands."""
    by_subset: Dict[str, Dict[str, Dict[str, object]]] = {}
    for subset in ("all", "target"):
        for name, r in results.items():
            bands = (r.get(subset) or {}).get("bands")
            for band, summary in (bands or {}).items():
                by_subset.setdefault(subset, {}).setdefault(band, {})[name] = summary
    return band_table(by_subset, "speed at t (m/s)", reference=CONSTVEL) if by_subset else []


_SPLIT_WORDS = {"test": "held-out test networks", "val": "validation networks", "train": "training networks"}


def write_outputs(results: Dict[str, Dict[str, object]], out_dir: str, baseline: Tuple[str, float],
                  split: str = "test", edge_probs: str = "predicted") -> str:
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "eval.json"), "w") as f:
        json.dump(finite_or_none({"results": results, "hidden_light_majority_baseline": list(baseline),
                                  "split": split, "edge_probs": edge_probs}), f, indent=1)
    cols = ["model", "ADE", "FDE", "CR %", "target ADE", "target FDE", "target CR %", "actors", "target actors",
            "interaction acc", "GOING P / R / F1", "YIELDING P / R / F1", "hidden-light acc"]

    def fmt(x, p=3):
        return "" if x is None or (isinstance(x, float) and not math.isfinite(x)) else (f"{x:.{p}f}" if isinstance(x, float) else str(x))

    def prf(c):
        return "" if not c else " / ".join(fmt(c.get(k), 2) for k in ("precision", "recall", "f1"))

    rows = []
    for name, r in results.items():
        inter = r.get("interactions") or {}
        pc = inter.get("per_class", {})
        rows.append([name, fmt(r["all"]["ade"]), fmt(r["all"]["fde"]), fmt(100 * r["all"]["cr"], 2) if math.isfinite(r["all"]["cr"]) else "",
                     fmt(r["target"]["ade"]), fmt(r["target"]["fde"]),
                     fmt(100 * r["target"]["cr"], 2) if math.isfinite(r["target"]["cr"]) else "",
                     str(r["all"]["count"]), str(r["target"]["count"]),
                     fmt(inter.get("accuracy")), prf(pc.get("GOING")), prf(pc.get("YIELDING")),
                     fmt((r.get("hidden_lights") or {}).get("accuracy"))])
    with open(os.path.join(out_dir, "eval_table.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        w.writerows(rows)
    md = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)] + ["| " + " | ".join(r) + " |" for r in rows]
    md += ["", f"Hidden-light majority-class baseline (most frequent known state in val: {baseline[0]}): "
           f"accuracy {fmt(baseline[1])} on the same hidden lights.", "",
           f"ADE/FDE in metres over actors with a full 6 s future on the {_SPLIT_WORDS.get(split, split + ' split')}; "
           "CR = share of those actors whose predicted trajectory overlaps another actor's in space-time; target = "
           "future mean speed differs from past mean speed by >= 5 m/s."
           + ("".join(f" {name}: interaction labels from its calibrated rule ({r['interaction_rule']})."
                      for name, r in results.items() if str(r.get("interaction_rule", "")).startswith("calibrated")))
           + ("" if edge_probs == "predicted" else
              f" Typed RecurrentGraphDecoders got `--edge-probs {edge_probs}` edge probabilities (the interaction "
              "columns are the models' own predictions)."),
           "", "![ADE by horizon](ade_by_horizon.png)"]
    bands = band_rows(results)
    if bands:
        md += ["", "By speed band: the speed at t is the input's current velocity (the one constant velocity "
               "extrapolates), lower edge included; CV = constant velocity on the same actors (with `--constvel`); "
               "along-track = the error at 6 s along the true direction of travel there (negative: short of the "
               "true position), cross-track = across it (positive: left of the true path).", ""] + bands
    several = {name: r["all"].get("multimodal") for name, r in results.items() if name != MAP_BASED}
    if MAP_BASED_BEST in several:  # map_based with every path and its confidence
        several = {(MAP_BASED if name == MAP_BASED_BEST else name): v for name, v in several.items()}
    if any(several.values()):
        md += ["", "Several futures (actors with a full 6 s future): K paths per actor with confidences (a "
               "single-path model and constant velocity K = 1); ADE / FDE of the most likely path, minADE_K / "
               "minFDE_K the best of the K, miss rate = no path within 2 m of the truth at 6 s, brier-minFDE = "
               "minFDE + (1 - its confidence)^2, deviation = Autoware perception_online_evaluator's: per actor "
               "faster than 1 m/s the path with the smallest mean error up to 1, 2, 3, 5 s.", ""]
        md += multimodal_rows(several)
    path = os.path.join(out_dir, "eval_table.md")
    with open(path, "w") as f:
        f.write("\n".join(md) + "\n")
    horizon_curves(os.path.join(out_dir, "ade_by_horizon.png"),
                   {name: r["all"]["ade_by_horizon"] for name, r in results.items()})
    return path


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="tgn evaluate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", action="append", required=True, help="built dataset folder(s)")
    p.add_argument("--model", action="append", default=[], help="NAME=PATH (checkpoint or exported .pt)")
    p.add_argument("--constvel", action="store_true", help="add the constant-velocity baseline")
    p.add_argument("--map-based", action="store_true",
                   help="add the map-based baseline (Autoware's map_based_prediction on each scene's map: its "
                        "most likely path and the best of its paths)")
    p.add_argument("--out", required=True)
    p.add_argument("--split", default="test")
    p.add_argument("--max-scenes", type=int, default=0, help="0 = all scenes of the split")
    p.add_argument("--batch-scenes", type=int, default=16)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--device", default="cpu",
                   help="where the models run: cpu, cuda, cuda:N or auto (tgn_ros.model.device; the metrics "
                        "and the constant-velocity baseline stay on the CPU)")
    p.add_argument("--resume", action="store_true",
                   help="reuse per-model metrics cached in OUT/cache by an earlier run (same model file, data, split)")
    p.add_argument("--map-encoder-precision", choices=PRECISIONS, default="float32",
                   help="CNN precision of every model (tgn_ros.model.precision; float32 = the reference, "
                        "the node defaults to auto)")
    p.add_argument("--max-predicted-accel", type=float, default=FallbackSpec.max_accel,
                   help="kinematic fallback envelope (m/s^2, 0 = off; default: the node's "
                        "max_predicted_accel), tgn_ros.model.kinematic_fallback")
    p.add_argument("--max-lateral-accel", type=float, default=FallbackSpec.max_lateral_accel,
                   help="m/s^2: paths turning harder than this fall back to constant velocity (0 = off; default: "
                        "the node's max_lateral_accel)")
    p.add_argument("--off-map-fallback", action="store_true",
                   help="constant velocity where the raster shows no vehicle lane (the node's off_map_fallback)")
    p.add_argument("--standing-speed", type=float, default=FallbackSpec.standing_speed,
                   help="m/s: standing actors without an element in their graph keep standing (0 = off; default: "
                        "the node's standing_speed), tgn_ros.model.kinematic_fallback")
    p.add_argument("--no-cv-blend", action="store_true",
                   help="the models' own paths, without the constant-velocity blend of their metadata "
                        "(tgn_ros.model.cv_blend; the node's cv_blend false)")
    p.add_argument("--edge-probs", choices=EDGE_PROBS, default="predicted",
                   help="oracle: the typed decoder gets the autolabelled interactions, hard: the one-hot of its "
                        "own (a diagnostic for the validation split; module docstring)")
    args = p.parse_args(argv)
    try:
        device = resolve_device(args.device)
    except ValueError as exc:
        print(f"tgn evaluate: --device: {exc}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    if args.threads:
        torch.set_num_threads(args.threads)
    datasets = []
    for d in args.data:
        with open(os.path.join(d, "manifest.json")) as f:
            pipe = PipelineConfig.from_dict(json.load(f)["params"]["pipeline_config"])
        datasets.append((d, pipe))
    models: List[EvalModel] = []
    if args.constvel:
        models.append(constvel_model(datasets[0][1]))
    for spec in args.model:
        if "=" not in spec:
            print(f"tgn evaluate: --model expects NAME=PATH, got {spec!r}", file=sys.stderr)
            return 2
        name, path = spec.split("=", 1)
        if path.endswith(".onnx") and args.edge_probs != "predicted":
            print(f"tgn evaluate: {name}: --edge-probs {args.edge_probs} needs the model's decode, which "
                  "ONNX files do not hold (use the TorchScript file)", file=sys.stderr)
            return 2
        models.append(load_eval_model(name, path, device))
        if args.no_cv_blend:
            models[-1].cv_blend = None
        used = set_map_encoder_precision(models[-1].module, args.map_encoder_precision)
        models[-1].precision = used
        if used != "float32":
            print(f"tgn evaluate: {name}: map encoder in {used}", file=sys.stderr)
    loaded: Dict[str, object] = {}
    results: Dict[str, Dict[str, object]] = {}
    hidden_truth = np.zeros(0, np.int64)
    for m in models:
        match = [d for d, pipe in datasets if same_pipeline(pipe, m.pipeline_cfg)]
        if not match:
            print(f"tgn evaluate: no --data folder matches the pipeline of {m.name} ({m.path})", file=sys.stderr)
            return 2
        g = m.pipeline_cfg.graph
        ds = None
        for d in match:  # the first dataset that can serve the model's actor-edge limits
            key = (d, g.actor_edge_radius, g.max_actor_neighbors)
            try:
                if key not in loaded:
                    loaded[key] = GraphDataset(d, args.split, graph=g)
            except ValueError as exc:
                print(f"tgn evaluate: {m.name}: {exc}", file=sys.stderr)
                continue
            ds = loaded[key]
            break
        if ds is None:
            return 2
        fallback = FallbackSpec(max_accel=args.max_predicted_accel, max_lateral_accel=args.max_lateral_accel,
                                off_map=args.off_map_fallback, standing_speed=args.standing_speed)
        key = cache_key(m, d, args.split, args.max_scenes, m.precision, args.edge_probs, fallback)
        cached = os.path.join(args.out, "cache", f"{key}.json")
        if args.resume and os.path.isfile(cached):
            with open(cached, encoding="utf-8") as f:
                r, kept = json.load(f), []
            print(f"tgn evaluate: {m.name}: metrics from {cached}", file=sys.stderr)
        else:
            r, kept = evaluate_model(m, ds, args.batch_scenes, args.max_scenes, args.edge_probs, fallback=fallback)
            os.makedirs(os.path.dirname(cached), exist_ok=True)
            with open(cached + ".tmp", "w", encoding="utf-8") as f:
                json.dump(r, f, default=lambda o: o.tolist())  # numpy scalars / arrays; NaN kept
            os.replace(cached + ".tmp", cached)
        results[m.name] = r
        print(f"{m.name}: ADE {r['all']['ade']:.3f} FDE {r['all']['fde']:.3f} CR {100 * r['all']['cr']:.2f} % "
              f"| target ADE {r['target']['ade']:.3f}")
        if "hidden_lights" in r and not len(hidden_truth):
            keep = []
            n = min(len(ds), args.max_scenes) if args.max_scenes else len(ds)
            for j in range(n):
                b = ds[j]
                keep.append(b.light_labels[b.light_hidden & (b.light_labels >= 0)])
            hidden_truth = np.concatenate(keep) if keep else hidden_truth
        if kept and m.model_cfg.model_kind == "tgn":
            bags = {e["name"]: e["bag"] for e in ds.manifest["scenarios"]}
            safe = "".join(ch if ch.isalnum() else "_" for ch in m.name)
            for k, (b, out, scene_name) in enumerate(kept):
                map_path = os.path.splitext(bags[scene_name])[0] + ".map.json.gz" if scene_name in bags else None
                mode = "" if args.edge_probs == "predicted" or not m.model_cfg.decoder_reads_edge_probs else \
                    f" [decoder: {args.edge_probs} edge probs]"
                render_batch_scene(b, out, map_path, os.path.join(args.out, f"scene_{safe}_{k}.png"),
                                  f"{m.name}{mode}: {scene_name}")
    if args.map_based:
        g = models[0].pipeline_cfg.graph if models else None
        key = (datasets[0][0], g.actor_edge_radius, g.max_actor_neighbors) if g is not None else None
        ds0 = loaded.get(key) if key is not None else None
        ds0 = ds0 if ds0 is not None else GraphDataset(datasets[0][0], args.split)
        horizon, dt = (models[0].model_cfg.horizon, models[0].model_cfg.dt) if models else (12, 0.5)
        try:
            results[MAP_BASED], results[MAP_BASED_BEST] = map_based_results(ds0, args.batch_scenes, args.max_scenes,
                                                                            horizon, dt)
        except MapFormatError as exc:
            print(f"tgn evaluate: {exc}", file=sys.stderr)
            return 2
        for name in (MAP_BASED, MAP_BASED_BEST):
            r = results[name]
            print(f"{name}: ADE {r['all']['ade']:.3f} FDE {r['all']['fde']:.3f} | target ADE {r['target']['ade']:.3f}")
    val = GraphDataset(datasets[0][0], "val", max_samples=3000)
    baseline = majority_light_baseline(val, hidden_truth)
    path = write_outputs(results, args.out, baseline, args.split, args.edge_probs)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
