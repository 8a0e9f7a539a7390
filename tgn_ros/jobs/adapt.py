"""``tgn adapt``: fine-tune a model on a site's own recordings and prove it on held-out ones.

    tgn adapt DATA --out DIR [--init MODEL] [--map MAP] [--val NAME ...] [--test NAME ...] [--exclude NAME ...]
              [--split-rule spread|info] [--mix DATASET ...] [--mix-share 0.3] [--epochs 6] [--patience 2]
              [--lr 3e-4] [--stride 0.5] [--seed 0] [--workers 2] [--ray off|auto|on] [--threads 0]
              [--stop-after STAGE]

DATA: a folder of input bags with their maps (``tgn import`` or ``tgn simulate`` output; the
recorded object tracks are the ground truth), or a TAF-BW dataset folder (imported first into
``DIR/recordings``).  The stages, each the project's own (nothing re-implemented here):

1. ``check``: every recording read and checked (``tgn_ros.adaptation.recordings``: ground truth,
   long enough for one 8 s sample, on ``--map``); every problem is an error naming the recording,
   before anything is built or trained;
2. ``split``: by recording (``tgn_ros.adaptation.split``: ``--val`` / ``--test`` names, else
   the documented ``spread`` rule, or the infos' own split with ``--split-rule info``);
3. ``dataset``: the train and val recordings through ``tgn build-dataset``'s ``build`` with the
   initial model's pipeline (``--workers`` local processes, or Ray tasks with ``--ray auto``),
   then ``--mix`` datasets' training shards mixed in (``tgn_ros.adaptation.mix``);
4. ``train``: ``tgn train --init MODEL`` one epoch at a time, the recipe of
   ``tgn_ros.adaptation.recipe`` (the shipped fine-tuning's learning rate and augmentations),
   stopped early on the val recordings; the epoch (0 = the initial model) with the lowest val
   ADE is kept.  ``DIR/train_command.txt`` holds the same training as one ``tgn train``
   command (to run under ``torchrun`` after ``--stop-after dataset``; rerunning ``tgn adapt``
   then goes on from its checkpoints);
5. ``export``: TorchScript with the metadata of what it was adapted on (``meta.json``'s
   ``extra.adaptation``), ``calibrate``: ``tgn calibrate`` on the val recordings (``DIR/model.pt``),
   ``blend``: ``tgn fit-cv-blend`` on the val recordings (the model's speed-dependent blend with
   constant velocity, ``tgn_ros.model.cv_blend``; the initial model's where the val recordings are
   too few to fit one), ``onnx``: ``tgn export --format onnx``'s export and check (``DIR/model.onnx``);
6. ``evaluate``: ``tgn real-eval``'s runner and tables on the test recordings, the adapted and
   the initial model beside constant velocity and ``map_based`` (``DIR/eval/``), then
   ``DIR/report.md``, ``DIR/report.json`` and the plots (``tgn_ros.adaptation.report``).

Resumable: ``DIR/stages.json`` records the finished stages; the same command again skips them
(the dataset build also skips finished bags, training resumes from its last checkpoint).  A
folder made with other settings is refused.  Deterministic from ``--seed`` (the split does not
depend on it).  The node and ``tgn replay`` take ``DIR/model.pt`` (or ``DIR/model.onnx``) as
``model_path``.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import shutil
import sys
import time
from typing import Dict, List, Optional

import torch

from ..adaptation.mix import mixed_manifest
from ..adaptation.recipe import AdaptRecipe, best_epoch, should_stop
from ..adaptation.recordings import AdaptInputError, Recording, file_digest, is_tafbw_folder, read_recordings
from ..adaptation.report import write_report
from ..adaptation.split import SPLIT_RULES, split_recordings
from ..adaptation.stages import StageLog
from ..config import GraphSpec, PipelineConfig
from ..evaluation.runner import load_any_model
from ..importers.recording import import_tafbw
from ..model.cv_blend import META_KEY as CV_BLEND_KEY
from ..model.cv_blend import CVBlend
from ..model.export import ModelLoadError, export_model, write_meta
from ..model.kinematic_fallback import FallbackSpec
from ..model.onnx_export import eager_from_file, export_onnx
from ..model.onnx_runtime import load_onnx_model
from ..model.registry import build_model
from ..paths import DEFAULT_MODEL, package_data_path
from ..training.dataset import GraphDataset
from ..training.parallel import RAY_CHOICES, RayUnavailable, resolve_engine
from .build_dataset import build, select_bags
from .calibrate import calibrate
from .export import ONNX_CHECK_TOL, check_onnx
from .fit_cv_blend import bag_set, fit_into
from .real_eval import evaluate_bags, write_real_eval
from .train import TrainConfig, evaluate_ade, init_weights, train, train_pipeline

STAGES = ("import", "check", "dataset", "train", "export", "calibrate", "blend", "onnx", "evaluate")
# the stages that read the model file, in order: one that runs makes the ones after it run again
MODEL_STAGES = ("export", "calibrate", "blend", "onnx", "evaluate")
PRESET_NAME = "adapt"  # the training run's name (tgn train --preset; --init gives the model)


def _say(text: str) -> None:
    print(f"tgn adapt: {text}", file=sys.stderr, flush=True)


def dataset_pipeline(pipe: PipelineConfig) -> PipelineConfig:
    """The initial model's pipeline with all actor pairs in the stored graphs (the model's edge
    limits are applied when training, as ``tgn train --actor-edge-radius`` does), so ``--mix``
    datasets built by ``tgn build-dataset`` fit."""
    g = pipe.graph
    return PipelineConfig(pipe.history, pipe.raster,
                          GraphSpec(element_actor_radius=g.element_actor_radius, ego_radius=g.ego_radius,
                                    max_actors=g.max_actors, vehicle_classes=tuple(g.vehicle_classes)))


def train_config(out: str, init: str, recipe: AdaptRecipe, pipe: PipelineConfig, seed: int, threads: int,
                 loader_workers: int, epochs: int) -> TrainConfig:
    """The ``tgn train`` configuration of the train stage (``epochs``: train up to this epoch)."""
    return TrainConfig(data=os.path.join(out, "train_data"), out=os.path.join(out, "train"), preset=PRESET_NAME,
                       epochs=epochs, batch_scenes=recipe.batch_scenes, lr=recipe.lr,
                       encoder_lr_scale=recipe.encoder_lr_scale, seed=seed,
                       workers=loader_workers, threads=threads, init=init, max_val_samples=recipe.max_val_samples,
                       element_drop_prob=recipe.element_drop_prob, state_noise_pos=recipe.state_noise_pos,
                       state_noise_vel=recipe.state_noise_vel, state_drop_prob=recipe.state_drop_prob,
                       class_weight_power=recipe.class_weight_power,
                       actor_edge_radius=float(pipe.graph.actor_edge_radius),
                       max_actor_neighbors=int(pipe.graph.max_actor_neighbors))


def _finish_model_stage(stages: StageLog, name: str, seconds: float, **facts) -> None:
    """Record model stage ``name`` and drop the ones after it (``MODEL_STAGES``): they read what it
    has just written (e.g. an ONNX file exported before the blend stage ran)."""
    stages.finish(name, seconds, **facts)
    stages.forget(*MODEL_STAGES[MODEL_STAGES.index(name) + 1:])


def train_command(cfg: TrainConfig) -> str:
    """``cfg`` as one ``tgn train`` command line (the fields that differ from the defaults)."""
    parts = ["tgn", "train"]
    for f in dataclasses.fields(TrainConfig):
        v = getattr(cfg, f.name)
        if f.name in ("data", "out") or v != f.default:
            flag = "--" + f.name.replace("_", "-")
            parts += [flag] if isinstance(v, bool) else [flag, str(v)]
    return " ".join(parts)


def _val_history(cfg: TrainConfig, val0: Dict[str, float]) -> List[Dict[str, float]]:
    """[epoch 0 (the initial model), epoch 1, ...] validation ADE / FDE from the run's log.csv (an
    epoch logged twice, after an interruption between its log line and its checkpoint: the last)."""
    by_epoch: Dict[int, Dict[str, float]] = {}
    path = os.path.join(cfg.out, "log.csv")
    if os.path.isfile(path):
        with open(path, newline="") as f:
            for r in csv.DictReader(f):
                by_epoch[int(r["epoch"])] = {"ade": float(r["val_ade"]), "fde": float(r["val_fde"])}
    return [dict(val0)] + [by_epoch[k] for k in sorted(by_epoch)]


def _initial_val(cfg: TrainConfig) -> Dict[str, float]:
    """Validation ADE / FDE of the initial model on the val recordings (what ``tgn train`` scores per epoch)."""
    pipe = train_pipeline(cfg, GraphDataset(cfg.data, "val").manifest)
    val_ds = GraphDataset(cfg.data, "val", max_samples=cfg.max_val_samples or None, graph=pipe.graph)
    mcfg, state = init_weights(cfg.init)
    model = build_model(mcfg)
    model.load_state_dict(state)
    v = evaluate_ade(model, val_ds, cfg.batch_scenes)
    return {"ade": float(v["ade"]), "fde": float(v["fde"])}


def _split_samples(manifest: Dict[str, object], split: Dict[str, str]) -> Dict[str, int]:
    counts = {"train": 0, "val": 0}
    for e in manifest["scenarios"]:
        counts[e["split"]] = counts.get(e["split"], 0) + int(e["samples"])
    empty = [n for n, s in split.items() if s in counts and not any(
        e["name"] == n and e["samples"] for e in manifest["scenarios"])]
    for side in ("train", "val"):
        if not counts.get(side):
            raise AdaptInputError(f"the {side} recordings gave no samples (no vehicle with a full history and "
                                  f"future): {', '.join(n for n, s in split.items() if s == side)}")
    if empty:
        _say(f"warning: no samples from {', '.join(empty)}")
    return counts


def run(args: argparse.Namespace) -> int:
    t_all = time.perf_counter()
    if args.threads:
        torch.set_num_threads(args.threads)
    out = os.path.abspath(args.out)
    init = os.path.abspath(args.init or package_data_path(DEFAULT_MODEL))
    initial_name = "shipped" if args.init is None else "initial"
    recipe = AdaptRecipe(epochs=args.epochs, patience=args.patience, lr=args.lr,
                         encoder_lr_scale=args.encoder_lr_scale, batch_scenes=args.batch_scenes,
                         stride=args.stride, element_drop_prob=args.element_drop_prob,
                         state_noise_pos=args.state_noise_pos, state_noise_vel=args.state_noise_vel,
                         state_drop_prob=args.state_drop_prob, class_weight_power=args.class_weight_power,
                         mix_share=args.mix_share, max_val_samples=args.max_val_samples)
    engine = resolve_engine(args.ray, log=_say)
    try:
        init_lm = load_any_model(init)
        init_pipe, init_meta = init_lm.pipeline_config, init_lm.meta
        del init_lm  # its configuration and metadata are what the later stages read
    except ModelLoadError as exc:
        raise AdaptInputError(f"--init {init}: {exc}") from None
    progress = not args.no_progress
    seconds: Dict[str, float] = {}

    # 1. recordings (a TAF-BW folder imported first), checks and split: before anything is built
    data = os.path.abspath(args.data)
    if not os.path.isdir(data):
        raise AdaptInputError(f"DATA {args.data}: not a folder")
    if is_tafbw_folder(data):
        rec_dir = os.path.join(out, "recordings")
        t0 = time.perf_counter()
        if not os.path.isfile(os.path.join(rec_dir, "imported.txt")):
            _say(f"[import] the TAF-BW folder {data} -> {rec_dir}")
            import_tafbw(data, rec_dir, log=lambda s: _say(f"import: {s}"))
            with open(os.path.join(rec_dir, "imported.txt"), "w", encoding="utf-8") as f:
                f.write(data + "\n")
        else:
            _say("[import] complete, skipped")
        seconds["import"] = time.perf_counter() - t0
        data = rec_dir
    t0 = time.perf_counter()
    recs = read_recordings(select_bags([data]), init_pipe, map_file=args.map, progress=progress, log=_say,
                           exclude=args.exclude, workers=args.workers, engine=engine)
    by_name: Dict[str, Recording] = {r.name: r for r in recs}
    split = split_recordings(list(by_name), args.val, args.test, args.split_rule,
                             {r.name: r.info_split for r in recs})
    seconds["check"] = time.perf_counter() - t0
    counts = {s: sum(1 for v in split.values() if v == s) for s in ("train", "val", "test")}
    _say(f"[check] {len(recs)} recordings: {counts['train']} train, {counts['val']} val, {counts['test']} test "
         f"({', '.join(n for n in sorted(split) if split[n] == 'test')} held out for the test)")
    settings = {"recordings": {n: [split[n], r.bag, r.map_sha256] for n, r in sorted(by_name.items())},
                "init": [init, file_digest(init)], "recipe": recipe.to_dict(), "seed": args.seed,
                "mix": [os.path.abspath(d) for d in args.mix], "split_rule": args.split_rule,
                "exclude": sorted(args.exclude)}
    stages = StageLog.open(out, settings)
    for k, v in seconds.items():
        stages.finish(k, v)
    if args.stop_after == "check":
        return 0

    # 2. dataset of the train and val recordings, the --mix datasets' shards mixed in
    ds_dir = os.path.join(out, "dataset")
    fit = [r.bag for n, r in sorted(by_name.items()) if split[n] != "test"]
    if stages.done("dataset"):
        _say("[dataset] complete, skipped")
    else:
        t0 = time.perf_counter()
        _say(f"[dataset] {len(fit)} recordings, {'Ray tasks' if engine == 'ray' else f'{args.workers} local workers'}")
        manifest = build(fit, ds_dir, dataset_pipeline(init_pipe), recipe.stride, args.workers, progress=progress,
                         splits={by_name[n].bag: s for n, s in split.items() if s != "test"}, engine=engine)
        samples = _split_samples(manifest, split)
        mixed = mixed_manifest(ds_dir, args.mix, recipe.mix_share, args.seed, os.path.join(out, "train_data"))
        stages.finish("dataset", time.perf_counter() - t0, samples=samples, mix=mixed["mix"])
    if args.stop_after == "dataset":
        _say(f"stopped after the dataset; the training as one command: {os.path.join(out, 'train_command.txt')}")
    cfg = train_config(out, init, recipe, init_pipe, args.seed, args.threads, args.loader_workers, recipe.epochs)
    with open(os.path.join(out, "train_command.txt"), "w", encoding="utf-8") as f:
        f.write(train_command(cfg) + "\n")
    if args.stop_after == "dataset":
        return 0

    # 3. training, one epoch at a time, stopped early on the val recordings
    if stages.done("train"):
        _say("[train] complete, skipped")
    else:
        t0 = time.perf_counter()
        facts = stages.facts("train_initial")
        if not facts:
            _say("[train] the initial model on the val recordings (epoch 0)")
            facts = _initial_val(cfg)
            stages.finish("train_initial", 0.0, **facts)
        val0 = {"ade": facts["ade"], "fde": facts["fde"]}
        history = _val_history(cfg, val0)
        while len(history) <= recipe.epochs and not should_stop([v["ade"] for v in history], recipe.patience):
            result = train(dataclasses.replace(cfg, epochs=len(history)), progress=progress)
            if not result.get("done"):
                raise AdaptInputError(f"training stopped before epoch {len(history)} ended; run the same command again")
            history = _val_history(cfg, val0)
        chosen = best_epoch([v["ade"] for v in history])
        stages.finish("train", time.perf_counter() - t0, val=history, chosen_epoch=chosen)
        _say(f"[train] epoch {chosen} chosen (val ADE {history[chosen]['ade']:.3f} m; initial model "
             f"{history[0]['ade']:.3f} m)")
    if args.stop_after == "train":
        return 0
    trained = stages.facts("train")
    chosen = int(trained["chosen_epoch"])

    # 4. export (with what it was adapted on), calibration on the val recordings, ONNX
    uncal = os.path.join(out, "model_uncalibrated.pt")
    model_pt = os.path.join(out, "model.pt")
    model_onnx = os.path.join(out, "model.onnx")
    mix_facts = stages.facts("dataset").get("mix") or {}
    adaptation = {"site": os.path.basename(os.path.normpath(args.data)), "init": os.path.basename(init),
                  "init_sha256": file_digest(init), "chosen_epoch": chosen, "seed": args.seed,
                  "val_ade": trained["val"][chosen]["ade"], "initial_val_ade": trained["val"][0]["ade"],
                  "recordings": {s: sorted(n for n, v in split.items() if v == s) for s in ("train", "val", "test")},
                  "recording_sha256": {n: file_digest(r.bag) for n, r in sorted(by_name.items())},
                  "mix": {"datasets": [os.path.basename(os.path.normpath(d)) for d in args.mix],
                          "share": mix_facts.get("share", 0.0)},
                  "recipe": recipe.to_dict(), "split_rule": args.split_rule}
    if stages.done("export"):
        _say("[export] complete, skipped")
    else:
        t0 = time.perf_counter()
        src = os.path.join(cfg.out, "best.pt") if chosen > 0 else init
        model, mcfg, pipe, meta = eager_from_file(src)
        extra = dict(meta.get("extra") or {}, manifest_hash=meta["manifest_hash"], adaptation=adaptation)
        export_model(model, mcfg, pipe, uncal, extra_meta=extra)
        _finish_model_stage(stages, "export", time.perf_counter() - t0,
                            source=os.path.relpath(src, out) if chosen else src)
    if args.stop_after == "export":
        return 0
    if stages.done("calibrate"):
        _say("[calibrate] complete, skipped")
    else:
        t0 = time.perf_counter()
        _say("[calibrate] the interaction rule on the val recordings")
        try:
            rep = calibrate(uncal, [ds_dir], model_pt, split="val")
            facts = {"calibrated": True, "rule": rep["decision"]}
        except ValueError as exc:  # e.g. no GOING / YIELDING label on the val recordings
            _say(f"warning: calibration not possible ({exc}); the model keeps its default interaction rule")
            shutil.copyfile(uncal, model_pt + ".tmp")
            os.replace(model_pt + ".tmp", model_pt)
            facts = {"calibrated": False, "reason": str(exc)}
        _finish_model_stage(stages, "calibrate", time.perf_counter() - t0, **facts)
    if args.stop_after == "calibrate":
        return 0
    if stages.done("blend"):
        _say("[blend] complete, skipped")
    else:
        t0 = time.perf_counter()
        _say("[blend] the constant-velocity blend on the val recordings")
        val_bags = [by_name[n].bag for n in sorted(split) if split[n] == "val"]
        try:
            blend = fit_into(model_pt, [bag_set("val", val_bags, load_any_model(model_pt))], model_pt + ".blend.pt")
            facts = {"blended": True, "cv_blend": blend.to_meta()}
        except ValueError as exc:  # too few val samples: the initial model's blend, if it has one
            blend = CVBlend.from_meta(init_meta)
            if blend is not None:
                write_meta(model_pt, model_pt + ".blend.pt", {CV_BLEND_KEY: blend.to_meta()})
            _say(f"warning: no blend fitted ({exc}); "
                 + (f"the initial model's is kept ({blend.describe()})" if blend else "the model's own paths are published"))
            facts = {"blended": "initial" if blend else False, "reason": str(exc),
                     "cv_blend": blend.to_meta() if blend else None}
        if blend is not None:
            os.replace(model_pt + ".blend.pt", model_pt)
        _finish_model_stage(stages, "blend", time.perf_counter() - t0, **facts)
    if args.stop_after == "blend":
        return 0
    if stages.done("onnx"):
        _say("[onnx] complete, skipped")
    else:
        t0 = time.perf_counter()
        model, mcfg, pipe, meta = eager_from_file(model_pt)
        export_onnx(model, mcfg, pipe, model_onnx, meta=meta)
        diff = check_onnx(model, mcfg, load_onnx_model(model_onnx))
        if not diff <= ONNX_CHECK_TOL:
            raise AdaptInputError(f"{model_onnx}: ONNX outputs differ from the model's by {diff:.3g}")
        _finish_model_stage(stages, "onnx", time.perf_counter() - t0, max_abs_diff=diff)
    if args.stop_after == "onnx":
        return 0

    # 5. the test recordings: the adapted and the initial model, CV and map_based, then the report
    eval_dir = os.path.join(out, "eval")
    test_bags = [by_name[n].bag for n in sorted(split) if split[n] == "test"]
    models = {"adapted": model_pt, initial_name: init}
    if stages.done("evaluate") and os.path.isfile(os.path.join(eval_dir, "eval.json")):
        _say("[evaluate] complete, skipped")
    else:
        t0 = time.perf_counter()
        _say(f"[evaluate] {len(test_bags)} test recordings")
        res = evaluate_bags(test_bags, models, progress=progress)
        write_real_eval(eval_dir, res, models, test_bags, data, "test", FallbackSpec(), False,
                        time.perf_counter() - t0)
        stages.finish("evaluate", time.perf_counter() - t0)
    with open(os.path.join(eval_dir, "eval_table.md"), encoding="utf-8") as f:
        eval_lines = f.read().splitlines()
    with open(os.path.join(eval_dir, "eval.json"), encoding="utf-8") as f:
        eval_doc = json.load(f)
    summary = {"site": adaptation["site"], "init": os.path.basename(init), "split": split,
               "split_rule": args.split_rule, "seed": args.seed, "recipe": recipe.to_dict(),
               "mix": mix_facts, "samples": stages.facts("dataset").get("samples"), "val": trained["val"],
               "chosen_epoch": chosen, "calibration": stages.facts("calibrate"),
               "recordings": {n: {"seconds": round(r.seconds, 1), "tracks": r.tracks} for n, r in sorted(by_name.items())},
               "stage_seconds": {k: v.get("seconds") for k, v in stages.stages.items() if k != "train_initial"},
               "outputs": {"torchscript": "model.pt", "onnx": "model.onnx"}}
    md = write_report(out, summary, eval_lines, eval_doc, "adapted", initial_name)
    _say(f"report: {md} ({time.perf_counter() - t_all:.0f} s this run)")
    return 0


def _parser() -> argparse.ArgumentParser:
    d = AdaptRecipe()
    p = argparse.ArgumentParser(prog="tgn adapt", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data", metavar="DATA", help="folder of input bags with their maps, or a TAF-BW dataset folder")
    p.add_argument("--out", required=True, help="run folder (resumable)")
    p.add_argument("--init", default=None, help="model to start from (default: the shipped model)")
    p.add_argument("--map", default=None, help="the site's map file: every recording must be on it")
    p.add_argument("--val", nargs="+", action="extend", default=[], metavar="NAME", help="validation recordings")
    p.add_argument("--test", nargs="+", action="extend", default=[], metavar="NAME", help="test recordings")
    p.add_argument("--exclude", nargs="+", action="extend", default=[], metavar="NAME",
                   help="leave these recordings out (names or bag stems; fnmatch patterns)")
    p.add_argument("--split-rule", choices=SPLIT_RULES, default="spread",
                   help="spread: every 5th recording by name tests, every 8th of the rest validates; "
                        "info: the split each recording's info names")
    p.add_argument("--mix", action="append", default=[], metavar="DATASET",
                   help="built dataset (tgn build-dataset) whose training scenes are mixed in (repeatable)")
    p.add_argument("--mix-share", type=float, default=d.mix_share, help="share of the training samples from --mix")
    p.add_argument("--epochs", type=int, default=d.epochs, help="at most this many epochs")
    p.add_argument("--patience", type=int, default=d.patience,
                   help="stop after this many epochs without a better val ADE (0 = never)")
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--encoder-lr-scale", type=float, default=d.encoder_lr_scale,
                   help="the encoder learns at --lr x this (1 = the same)")
    p.add_argument("--batch-scenes", type=int, default=d.batch_scenes)
    p.add_argument("--stride", type=float, default=d.stride, help="seconds between samples of a recording")
    p.add_argument("--element-drop-prob", type=float, default=d.element_drop_prob)
    p.add_argument("--state-noise-pos", type=float, default=d.state_noise_pos)
    p.add_argument("--state-noise-vel", type=float, default=d.state_noise_vel)
    p.add_argument("--state-drop-prob", type=float, default=d.state_drop_prob)
    p.add_argument("--class-weight-power", type=float, default=d.class_weight_power)
    p.add_argument("--max-val-samples", type=int, default=d.max_val_samples)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="local processes reading the recordings and building the dataset")
    p.add_argument("--ray", choices=RAY_CHOICES, default="off",
                   help="build the dataset as Ray tasks: auto = where Ray is installed, else local workers")
    p.add_argument("--loader-workers", type=int, default=1, help="training data loader processes")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch default)")
    p.add_argument("--stop-after", choices=STAGES, default=None, help="stop after this stage")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Optional[List[str]] = None) -> int:
    args = _parser().parse_args(argv)
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        print("tgn adapt: error: run tgn adapt in one process; put the training under torchrun with "
              "DIR/train_command.txt after --stop-after dataset (README)", file=sys.stderr)
        return 2
    try:
        return run(args)
    except (AdaptInputError, RayUnavailable, ValueError) as exc:
        print(f"tgn adapt: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
