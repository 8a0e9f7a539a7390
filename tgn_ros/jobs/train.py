"""``tgn train``: train TrafficGraphNet, a Table 3 ablation or a baseline on a built dataset.

    tgn train --data work_data/dataset --preset tgn --out runs/tgn [--epochs 8]
              [--batch-scenes 16] [--lr 1e-3] [--seed 0] [--workers 2] [--max-minutes M]

* Config: ``TrainConfig`` (explicit, typed) + the preset's ``ModelConfig`` fitted to the
  dataset's ``PipelineConfig``; both are saved in every checkpoint and in ``train_config.json``.
  Interaction / light class weights come from the training split's label counts (paper A).
* Deterministic from ``--seed``: the batch order of epoch k is a permutation seeded by
  (seed, k); the model is initialised from the seed.
* Checkpoints: ``last.pt`` every ``--ckpt-minutes`` and at each epoch end (with optimizer state,
  epoch and step inside the epoch), ``best.pt`` on the best validation ADE.  Running the same
  command again resumes from ``last.pt`` (``--max-minutes`` stops cleanly so a time-limited
  session can continue next time); a finished run says so and exits.
* Fine-tuning: ``--init MODEL`` starts from an exported model (``tgn export``) or a checkpoint,
  with its model config and weights (the dataset must use the same raster and history); the
  preset then only names the run.  ``--init-set "FIELD=VALUE[;...]"`` changes that model config
  first (e.g. ``decoder=mlp``: another decoder on the trained encoder); the tensors whose name and
  shape the new model has are loaded, the others start as built (their count is printed).
  ``--encoder-lr-scale S``: the encoder (map CNN and state embeddings) learns at S x ``--lr``
  (``param_groups``; fine-tuning with S < 1 moves what the model sees less than what it predicts).
* Augmentations (``tgn_ros.training.augment``, off by default): ``--element-drop-prob`` scenes without
  traffic elements, ``--state-noise-pos`` / ``--state-noise-vel`` tracker noise,
  ``--state-drop-prob`` gaps in the past; drawn from (seed, epoch, step), so a run is repeatable.
* Teacher forcing (``--teacher-forcing P``, off by default; typed RecurrentGraphDecoder only):
  on a share of the training batches the decoder gets the autolabels one-hot instead of the
  model's own edge probabilities (edges labelled -1, e.g. unlabelled v2 pairs and edges to traffic
  elements, keep the model's probabilities: an eval-mode, gradient-free forward of the same batch,
  so BatchNorm statistics are not updated twice), through ``decode(..., edge_probs)``.  Schedule
  (``--teacher-forcing-schedule``): ``linear`` (default) = share P in the first epoch decaying
  linearly to 0 in the last, ``constant`` = P in every epoch.  Whether a batch is teacher-forced is
  drawn from (seed, epoch, step), so a resumed run draws the same.  With ``--teacher-forcing`` the
  epoch log has a ``train_teacher_forced`` column (the share of forced batches).
* Several futures: ``--modes K`` (K > 1) trains a K-mode model (``ModelConfig.modes``, winner-takes-all
  loss: ``tgn_ros.model.losses``).  With ``--init`` of a single-path model the K-mode model
  starts from it (``tgn_ros.training.mode_init.modes_from_single``: every shared weight loaded,
  each mode's head a copy of the single head, mode start offsets of std ``--mode-noise`` for
  modes 1..K-1, equal mode logits: at step 0 the most likely path is the single-path model's).
  Validation (``best.pt``) ranks by the most likely path's ADE; the epoch log adds ``val_min_ade``.
  ``--freeze-base`` (a shared or anchored rollout): only the modes' output layers and the mode
  scorer train, everything else (BatchNorm statistics included) keeps the ``--init`` model's
  weights (``mode_init.freeze_to_modes``): with ``--init-set mode_rollout=anchored`` mode 0 stays
  the single-path model's path and the other K - 1 modes learn the futures it misses.
* ``--detach-edge-probs``: sets ``ModelConfig.detach_edge_probs`` (stop-gradient from the
  trajectory loss into the interaction head) for a new run.
* Progress: tqdm with loss parts and the last validation ADE; ``log.csv`` per epoch.
* Scale-out: launched by ``torchrun --nproc_per_node K -m tgn_ros.cli train ...`` each rank
  trains on its share of every epoch's permutation under DistributedDataParallel (gloo on CPU,
  nccl on GPUs); rank 0 validates and writes checkpoints.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from typing import Dict, List, Optional

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from ..config import PipelineConfig
from ..geometry import node_to_map_points
from ..metrics import ade_fde, min_ade_fde
from ..model.config import parse_overrides, preset
from ..model.export import ModelLoadError, load_checkpoint, load_model, save_checkpoint
from ..model.losses import class_weights_from_counts, loss_from_batch
from ..model.registry import build_model
from ..model.teacher_forcing import TEACHER_FORCING_SCHEDULES, teacher_forced_outputs, teacher_forcing_share
from ..scene.graph_batch import collate as collate_batch
from ..training.augment import drop_elements, drop_states, jitter_states
from ..training.dataset import GraphDataset, manifest_hash, parse_repeat
from ..training.mode_init import freeze_to_modes, frozen_norms_eval, modes_from_single
from ..types import NodeType


@dataclass(frozen=True)
class TrainConfig:
    data: str
    out: str
    preset: str = "tgn"
    epochs: int = 8
    batch_scenes: int = 16
    lr: float = 1e-3
    weight_decay: float = 0.0
    grad_clip: float = 5.0
    seed: int = 0
    workers: int = 2
    ckpt_minutes: float = 5.0
    max_minutes: float = 0.0        # 0 = no limit
    max_train_samples: int = 0      # 0 = all
    max_val_samples: int = 2000
    threads: int = 0                # torch intra-op threads (0 = torch default)
    hidden: int = 0                 # 0 = preset's width; else override hidden/edge_hidden
    edge_hidden: int = 0            # 0 = preset's (or ``hidden`` when that is set)
    hidden_light_labels: bool = False  # paper: light loss only on lights known in the input
    light_mask_prob: float = 0.3    # share of visible lights shown as UNKNOWN (label kept), see mask_lights
    class_weight_power: float = 1.0  # class weights ~ frequency^-power (1 = inverse frequency, paper)
    actor_edge_radius: float = -1.0  # GraphSpec actor-edge limits for the model (-1 = the dataset's)
    max_actor_neighbors: int = -1
    init: str = ""                  # start from this exported model / checkpoint (its model config, weights)
    init_set: str = ""              # "FIELD=VALUE[;...]": --init's model config changed; matching weights kept
    element_drop_prob: float = 0.0  # share of scenes shown without traffic elements (tgn_ros.training.augment)
    state_noise_pos: float = 0.0    # m: max std of tracker position noise on past actor states
    state_noise_vel: float = 0.0    # m/s: max std of velocity noise on past actor states
    state_drop_prob: float = 0.0    # share of observed past actor states shown as gaps
    keep_epochs: bool = False       # also keep epoch_<k>.pt after each epoch (model selection on other data)
    detach_edge_probs: bool = False  # ModelConfig.detach_edge_probs: no trajectory gradient into f_ip
    teacher_forcing: float = 0.0    # share of batches whose decoder gets the autolabels one-hot (first epoch)
    teacher_forcing_schedule: str = "linear"  # "linear": decays to 0 by the last epoch; "constant"
    modes: int = 0                  # K futures per actor (ModelConfig.modes); 0 = the preset's / --init model's
    mode_noise: float = 0.05        # std of the mode start offsets when --init is a single-path model
    repeat: str = ""                # "GLOB=K[;GLOB=K]": training scenes of scenarios named GLOB drawn K times per epoch
    encoder_lr_scale: float = 1.0   # the encoder's learning rate = lr x this (fine-tuning: < 1 keeps it closer)
    freeze_base: bool = False       # only the modes' output layers and the mode scorer train (mode_init.freeze_to_modes)

    def __post_init__(self) -> None:
        if not 0.0 <= self.teacher_forcing <= 1.0:
            raise ValueError(f"TrainConfig.teacher_forcing must be in [0, 1], got {self.teacher_forcing}")
        if self.teacher_forcing_schedule not in TEACHER_FORCING_SCHEDULES:
            raise ValueError(f"TrainConfig.teacher_forcing_schedule must be one of {TEACHER_FORCING_SCHEDULES}, "
                             f"got {self.teacher_forcing_schedule!r}")
        if self.modes < 0 or self.mode_noise < 0:
            raise ValueError(f"TrainConfig.modes and mode_noise must be >= 0, got {self.modes}, {self.mode_noise}")
        parse_repeat(self.repeat)  # ValueError naming a bad item before any data is read


def param_groups(model: torch.nn.Module, lr: float, encoder_lr_scale: float = 1.0) -> List[Dict[str, object]]:
    """The optimizer's parameter groups of the trainable parameters: one at ``lr``, or with
    ``encoder_lr_scale`` != 1 the encoder's (``model.encoder``) at ``lr * encoder_lr_scale`` and
    the rest at ``lr``.  ValueError for a scale that is not finite and > 0."""
    if not (encoder_lr_scale > 0 and math.isfinite(encoder_lr_scale)):
        raise ValueError(f"encoder_lr_scale must be finite and > 0, got {encoder_lr_scale}")
    named = [(n, p) for n, p in model.named_parameters() if p.requires_grad]
    if encoder_lr_scale == 1.0:
        return [{"params": [p for _, p in named], "lr": lr}]
    enc = [p for n, p in named if n.startswith("encoder.")]
    rest = [p for n, p in named if not n.startswith("encoder.")]
    return [g for g in ({"params": enc, "lr": lr * encoder_lr_scale}, {"params": rest, "lr": lr}) if g["params"]]


def train_pipeline(cfg: "TrainConfig", manifest: Dict[str, object]):
    """The dataset's ``PipelineConfig`` with the actor-edge limits of ``cfg`` (saved with the model)."""
    d = PipelineConfig.from_dict(manifest["params"]["pipeline_config"]).to_dict()
    if cfg.actor_edge_radius >= 0:
        d["graph"]["actor_edge_radius"] = float(cfg.actor_edge_radius)
    if cfg.max_actor_neighbors >= 0:
        d["graph"]["max_actor_neighbors"] = int(cfg.max_actor_neighbors)
    return PipelineConfig.from_dict(d)


def _dist_info():
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    return world, rank


def _batches(n: int, batch: int, seed: int, epoch: int, world: int, rank: int) -> List[np.ndarray]:
    perm = np.random.default_rng([seed, epoch]).permutation(n)
    per = (n // world) if world > 1 else n
    mine = perm[rank * per:(rank + 1) * per] if world > 1 else perm
    return [mine[i:i + batch] for i in range(0, len(mine), batch)]


def init_weights(path: str):
    """(ModelConfig, state dict) of an exported model or a training checkpoint."""
    try:
        ckpt = load_checkpoint(path)
        return ckpt["model_config"], ckpt["model_state"]
    except ModelLoadError as ckpt_err:
        try:
            lm = load_model(path)
        except ModelLoadError:
            raise SystemExit(f"tgn train: --init {path}: {ckpt_err}") from None
        # a scripted module also lists the non-persistent buffers (derived from the config)
        wanted = set(build_model(lm.model_config).state_dict())
        return lm.model_config, {k: v.clone() for k, v in lm.module.state_dict().items() if k in wanted}


def load_matching(model: torch.nn.Module, state: Dict[str, torch.Tensor]) -> List[str]:
    """Load the tensors of ``state`` whose name and shape ``model`` has (``--init-set``: a model
    config changed from the ``--init`` model's); returns the names left as built, sorted."""
    own = model.state_dict()
    use = {k: v for k, v in state.items() if k in own and tuple(own[k].shape) == tuple(v.shape)}
    model.load_state_dict(use, strict=False)
    return sorted(k for k in own if k not in use)


def mask_lights(batch, rng: np.random.Generator, prob: float) -> int:
    """Show a random share of the visible, labelled lights as UNKNOWN lights (in place).

    Their label (the state they showed) stays, so the light head learns to infer a state from
    the rest of the graph -- what it must do at run time for hidden lights -- from input data
    alone (no hidden-light ground truth needed).  Returns how many were masked.
    """
    if prob <= 0 or batch.light_labels is None or batch.num_nodes == 0:
        return 0
    types = np.argmax(batch.node_types, axis=1)
    visible = np.isin(types, (NodeType.RED_LIGHT, NodeType.GREEN_LIGHT, NodeType.YELLOW_LIGHT)) & (batch.light_labels >= 0)
    sel = visible & (rng.random(batch.num_nodes) < prob)
    if sel.any():
        batch.node_types = batch.node_types.copy()
        batch.node_types[sel] = 0.0
        batch.node_types[sel, NodeType.UNKNOWN_LIGHT] = 1.0
    return int(sel.sum())


def evaluate_ade(model, dataset, batch_scenes: int = 16, collate=None) -> Dict[str, float]:
    """Mean ADE / FDE (m, map frame) of the (most likely) path over actors with a full future, in
    ``dataset``; a K-mode model adds ``min_ade`` (the best of its K paths, ``min_ade_fde``)."""
    collate = collate or collate_batch
    errs_a, errs_f, count = 0.0, 0.0, 0
    min_sum, min_count = 0.0, 0
    model.eval()
    with torch.inference_mode():
        for i in range(0, len(dataset), batch_scenes):
            b = collate([dataset[j] for j in range(i, min(i + batch_scenes, len(dataset)))])
            out = model(**b.to_tensors())
            act = np.flatnonzero(b.is_actor)
            if not len(act):
                continue
            poses = b.node_poses[act].astype(np.float64)
            pred = node_to_map_points(out["traj"][act, :, :2].numpy().astype(np.float64), poses[:, :2], poses[:, 2])
            gt = node_to_map_points(b.future[act, :, :2].astype(np.float64), poses[:, :2], poses[:, 2])
            a, f, n = ade_fde(pred, gt, b.future_mask[act])
            if n:
                errs_a += a * n
                errs_f += f * n
                count += n
            if "mode_traj" in out:
                full = b.future_mask[act].all(axis=1)
                mt = out["mode_traj"][act][full, :, :, :2].numpy().astype(np.float64)  # (A', K, T, 2)
                k = mt.shape[1]
                rep = np.repeat(poses[full], k, axis=0)
                paths = node_to_map_points(mt.reshape(-1, mt.shape[2], 2), rep[:, :2], rep[:, 2]).reshape(mt.shape)
                m_ade = min_ade_fde(paths, gt[full])[0]
                m_ade = m_ade[np.isfinite(m_ade)]
                min_sum += float(m_ade.sum())
                min_count += len(m_ade)
    model.train()
    out_d = {"ade": errs_a / count if count else math.nan, "fde": errs_f / count if count else math.nan,
             "count": count}
    if min_count:
        out_d["min_ade"] = min_sum / min_count
    return out_d


def train(cfg: TrainConfig, progress: bool = True) -> Dict[str, object]:
    world, rank = _dist_info()
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    os.makedirs(cfg.out, exist_ok=True)
    manifest_path = os.path.join(cfg.data, "manifest.json")
    if not os.path.isfile(manifest_path):
        raise SystemExit(f"tgn train: dataset {cfg.data!r} has no manifest.json (run `tgn build-dataset` first)")
    with open(manifest_path) as f:
        pipe = train_pipeline(cfg, json.load(f))
    train_ds = GraphDataset(cfg.data, "train", max_samples=cfg.max_train_samples or None, graph=pipe.graph,
                            repeat=parse_repeat(cfg.repeat))
    val_ds = GraphDataset(cfg.data, "val", max_samples=cfg.max_val_samples or None, graph=pipe.graph)
    if not len(train_ds):
        raise SystemExit(f"tgn train: dataset {cfg.data!r} has no training samples")
    mhash = manifest_hash(train_ds.manifest)
    last = os.path.join(cfg.out, "last.pt")
    start_epoch, start_step, best = 0, 0, math.inf
    torch.manual_seed(cfg.seed)
    if os.path.isfile(last):
        ckpt = load_checkpoint(last)
        mcfg = ckpt["model_config"]
        extra = ckpt.get("extra", {})
        if extra.get("train_config", {}).get("preset") not in (None, cfg.preset):
            raise SystemExit(f"tgn train: {last} was trained with preset {extra['train_config']['preset']!r}, "
                             f"not {cfg.preset!r}; use another --out")
        saved = ckpt["pipeline_config"]
        if saved.graph != pipe.graph:
            raise SystemExit(f"tgn train: {last} was trained on graphs with {saved.graph}, this command asks for "
                             f"{pipe.graph}; give the same --actor-edge-radius / --max-actor-neighbors or use another --out")
        power = extra.get("train_config", {}).get("class_weight_power", 1.0)
        if float(power) != float(cfg.class_weight_power):
            raise SystemExit(f"tgn train: {last} was trained with --class-weight-power {power}, not "
                             f"{cfg.class_weight_power}; use the same or another --out")
        if cfg.modes and cfg.modes != mcfg.modes:
            raise SystemExit(f"tgn train: {last} has {mcfg.modes} modes, not --modes {cfg.modes}; use another --out")
        frozen = bool(extra.get("train_config", {}).get("freeze_base", False))
        if frozen != cfg.freeze_base:
            raise SystemExit(f"tgn train: {last} was trained {'with' if frozen else 'without'} --freeze-base; "
                             "use the same or another --out")
        scale = extra.get("train_config", {}).get("encoder_lr_scale", 1.0)
        if float(scale) != float(cfg.encoder_lr_scale):
            raise SystemExit(f"tgn train: {last} was trained with --encoder-lr-scale {scale}, not "
                             f"{cfg.encoder_lr_scale}; use the same or another --out")
        model = build_model(mcfg)
        model.load_state_dict(ckpt["model_state"])
        start_epoch, start_step = int(ckpt.get("epoch", 0)), int(ckpt.get("step", 0))
        best = float(extra.get("best_val_ade", math.inf))
        last_val_ade = float(extra.get("last_val_ade", math.nan))
        resumed = True
    else:
        counts = train_ds.label_counts()
        power = cfg.class_weight_power
        overrides = {"interaction_weights": class_weights_from_counts(counts["interactions"], power),
                     "light_weights": class_weights_from_counts(counts["lights"], power)}
        if cfg.hidden:
            overrides.update(hidden=cfg.hidden, edge_hidden=cfg.hidden)
        if cfg.edge_hidden:
            overrides.update(edge_hidden=cfg.edge_hidden)
        if cfg.detach_edge_probs:
            overrides.update(detach_edge_probs=True)
        if cfg.modes:
            overrides.update(modes=cfg.modes)
        if cfg.init:
            mcfg, state = init_weights(cfg.init)
            if mcfg.raster_channels != pipe.raster.channels or mcfg.raster_height != pipe.raster.height \
                    or mcfg.history != pipe.history.history:
                raise SystemExit(f"tgn train: --init {cfg.init} expects rasters {mcfg.raster_channels}x"
                                 f"{mcfg.raster_height}x{mcfg.raster_width} and history {mcfg.history}; the dataset "
                                 f"{cfg.data!r} has {pipe.raster.channels}x{pipe.raster.height}x{pipe.raster.width}, "
                                 f"{pipe.history.history}")
            if cfg.init_set:
                try:
                    mcfg = mcfg.replace(**parse_overrides([t for t in cfg.init_set.split(";") if t.strip()]))
                except ValueError as exc:
                    raise SystemExit(f"tgn train: --init-set: {exc}") from None
            if cfg.detach_edge_probs:
                mcfg = mcfg.replace(detach_edge_probs=True)
            from_single = False
            if cfg.modes and cfg.modes != mcfg.modes:
                if mcfg.modes != 1:
                    raise SystemExit(f"tgn train: --init {cfg.init} has {mcfg.modes} modes; --modes {cfg.modes} "
                                     "starts from a single-path model only")
                from_single = cfg.modes > 1
                try:
                    mcfg = mcfg.replace(modes=cfg.modes)
                except ValueError as exc:
                    raise SystemExit(f"tgn train: --modes: {exc}") from None
            model = build_model(mcfg)
            if from_single:
                fresh = modes_from_single(model, state, cfg.mode_noise, cfg.seed)
                if rank == 0:
                    print(f"tgn train: --modes {cfg.modes} from the single-path {cfg.init}: {len(fresh)} of "
                          f"{len(model.state_dict())} tensors newly initialised ({', '.join(fresh[:8])}"
                          f"{', ...' if len(fresh) > 8 else ''}), mode offsets std {cfg.mode_noise}")
            elif cfg.init_set:
                fresh = load_matching(model, state)
                if rank == 0:
                    print(f"tgn train: --init-set {cfg.init_set}: {len(fresh)} of {len(model.state_dict())} tensors "
                          f"newly initialised ({', '.join(fresh[:8])}{', ...' if len(fresh) > 8 else ''})")
            else:
                model.load_state_dict(state)
        else:
            mcfg = preset(cfg.preset, pipe, **overrides)
            model = build_model(mcfg)
        ckpt = None
        last_val_ade = math.nan
        resumed = False
    if cfg.teacher_forcing > 0:
        if not mcfg.decoder_reads_edge_probs:
            raise SystemExit(f"tgn train: --teacher-forcing needs a typed RecurrentGraphDecoder (preset "
                             f"{cfg.preset!r} does not read edge probabilities)")
        if world > 1:
            raise SystemExit("tgn train: --teacher-forcing runs on one process (no torchrun)")
    if cfg.freeze_base:
        try:
            kept = freeze_to_modes(model)
        except ValueError as exc:
            raise SystemExit(f"tgn train: --freeze-base: {exc}") from None
        if rank == 0 and not resumed:
            print(f"tgn train: --freeze-base: {len(kept)} tensors train ({', '.join(kept)})")
    trainable = [p for p in model.parameters() if p.requires_grad]
    if not trainable:  # constant velocity: nothing to learn, export-ready as is
        if rank == 0:
            save_checkpoint(last, model, mcfg, pipe, mhash, epoch=cfg.epochs, step=0,
                            extra={"train_config": dataclasses.asdict(cfg), "best_val_ade": math.nan, "done": True})
            save_checkpoint(os.path.join(cfg.out, "best.pt"), model, mcfg, pipe, mhash, epoch=cfg.epochs,
                            extra={"train_config": dataclasses.asdict(cfg)})
        return {"done": True, "epochs": cfg.epochs, "note": "no trainable parameters"}
    opt = torch.optim.Adam(param_groups(model, cfg.lr, cfg.encoder_lr_scale), lr=cfg.lr,
                           weight_decay=cfg.weight_decay)
    if ckpt is not None and "optimizer_state" in ckpt:
        opt.load_state_dict(ckpt["optimizer_state"])
    ddp_model = model
    if world > 1:
        ddp_model = torch.nn.parallel.DistributedDataParallel(model, find_unused_parameters=True)
    if rank == 0:
        with open(os.path.join(cfg.out, "train_config.json"), "w") as f:
            json.dump({"train": dataclasses.asdict(cfg), "model": mcfg.to_dict(), "pipeline": pipe.to_dict(),
                       "manifest_hash": mhash, "train_samples": len(train_ds), "val_samples": len(val_ds),
                       "world_size": world}, f, indent=1)
    if start_epoch >= cfg.epochs:
        if rank == 0:
            print(f"tgn train: {cfg.out} already finished {cfg.epochs} epochs (best val ADE {best:.3f} m)")
        return {"done": True, "epochs": start_epoch, "best_val_ade": best, "resumed": resumed}

    t_start = time.monotonic()
    last_ckpt = t_start
    val = {"ade": last_val_ade}  # the progress bar shows the latest validation ADE, also after a resume
    stopped = False

    def checkpoint(epoch: int, step: int) -> None:
        if rank == 0:
            save_checkpoint(last, model, mcfg, pipe, mhash, optimizer=opt, epoch=epoch, step=step,
                            extra={"train_config": dataclasses.asdict(cfg), "best_val_ade": best,
                                   "last_val_ade": float(val["ade"])})

    log_path = os.path.join(cfg.out, "log.csv")
    for epoch in range(start_epoch, cfg.epochs):
        model.train()  # (evaluate_ade leaves it so too) but the frozen BatchNorm layers keep their statistics
        frozen_norms_eval(model)
        batches = _batches(len(train_ds), cfg.batch_scenes, cfg.seed, epoch, world, rank)
        skip = start_step if epoch == start_epoch else 0
        loader = torch.utils.data.DataLoader(
            train_ds, batch_sampler=batches[skip:], num_workers=cfg.workers, collate_fn=collate_batch,
            persistent_workers=False)
        bar = tqdm(total=len(batches), initial=skip, desc=f"{cfg.preset} epoch {epoch + 1}/{cfg.epochs}",
                   disable=not progress or rank != 0, unit="batch", dynamic_ncols=True)
        sums: Dict[str, float] = {}
        nsum = 0
        step = skip
        tf_share = teacher_forcing_share(cfg.teacher_forcing, cfg.teacher_forcing_schedule, epoch, cfg.epochs)
        for batch in loader:
            if mcfg.model_kind == "tgn" and mcfg.elements_as_nodes:
                mask_lights(batch, np.random.default_rng([cfg.seed, epoch, step, rank]), cfg.light_mask_prob)
            aug = np.random.default_rng([cfg.seed, epoch, step, rank, 1])
            if mcfg.elements_as_nodes:
                batch = drop_elements(batch, aug, cfg.element_drop_prob)
            jitter_states(batch, aug, cfg.state_noise_pos, cfg.state_noise_vel)
            drop_states(batch, aug, cfg.state_drop_prob)
            forced = tf_share > 0 and batch.num_edges > 0 \
                and np.random.default_rng([cfg.seed, epoch, step, rank, 2]).random() < tf_share
            if forced:
                outputs = teacher_forced_outputs(model, batch.to_tensors(), batch.edge_labels)
            else:
                outputs = ddp_model(**batch.to_tensors())
            loss, parts = loss_from_batch(outputs, batch, mcfg, hidden_light_labels=cfg.hidden_light_labels)
            if cfg.teacher_forcing > 0:
                parts["teacher_forced"] = float(forced)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(trainable, cfg.grad_clip)
            opt.step()
            step += 1
            nsum += 1
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + float(v)
            bar.update(1)
            bar.set_postfix({k: f"{v / nsum:.3f}" for k, v in sums.items()} | {"val_ade": f"{val['ade']:.3f}"})
            now = time.monotonic()
            if now - last_ckpt > cfg.ckpt_minutes * 60:
                checkpoint(epoch, step)
                last_ckpt = now
            if cfg.max_minutes and now - t_start > cfg.max_minutes * 60:
                stopped = True
                break
        bar.close()
        if stopped:
            checkpoint(epoch, step)
            if rank == 0:
                print(f"tgn train: stopped after {cfg.max_minutes} min at epoch {epoch + 1} step {step}/"
                      f"{len(batches)}; run the same command again to resume")
            break
        if rank == 0:
            val = evaluate_ade(model, val_ds, cfg.batch_scenes) if len(val_ds) else {"ade": math.nan, "fde": math.nan}
            improved = val["ade"] < best
            if improved:
                best = val["ade"]
                save_checkpoint(os.path.join(cfg.out, "best.pt"), model, mcfg, pipe, mhash, epoch=epoch + 1,
                                extra={"train_config": dataclasses.asdict(cfg), "val": val})
            new = not os.path.isfile(log_path)
            with open(log_path, "a", newline="") as f:
                w = csv.writer(f)
                if new:
                    w.writerow(["epoch", "steps", "seconds"] + [f"train_{k}" for k in sorted(sums)] + ["val_ade", "val_fde"]
                               + (["val_min_ade"] if mcfg.modes > 1 else []))
                w.writerow([epoch + 1, step, round(time.monotonic() - t_start, 1)]
                           + [round(sums[k] / max(nsum, 1), 5) for k in sorted(sums)]
                           + [round(val["ade"], 4), round(val.get("fde", math.nan), 4)]
                           + ([round(val.get("min_ade", math.nan), 4)] if mcfg.modes > 1 else []))
            if cfg.keep_epochs:
                save_checkpoint(os.path.join(cfg.out, f"epoch_{epoch + 1}.pt"), model, mcfg, pipe, mhash,
                                epoch=epoch + 1, extra={"train_config": dataclasses.asdict(cfg), "val": val})
            print(f"epoch {epoch + 1}: train loss {sums.get('total', 0) / max(nsum, 1):.4f}, val ADE {val['ade']:.3f} m, "
                  f"FDE {val.get('fde', math.nan):.3f} m{' (best)' if improved else ''}")
        checkpoint(epoch + 1, 0)
        last_ckpt = time.monotonic()
        if world > 1:
            dist.barrier()
    if world > 1 and dist.is_initialized():
        dist.destroy_process_group()
    return {"done": not stopped, "best_val_ade": best, "resumed": resumed}


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="tgn train", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    fields = {f.name: f for f in dataclasses.fields(TrainConfig)}
    for name, f in fields.items():
        flag = "--" + name.replace("_", "-")
        if name in ("data", "out"):
            p.add_argument(flag, required=True)
        elif f.type in ("bool", bool):
            p.add_argument(flag, action="store_true", default=f.default)
        else:
            typ = {"int": int, "float": float, "str": str}.get(str(f.type), str)
            p.add_argument(flag, type=typ, default=f.default)
    args = vars(p.parse_args(argv))
    cfg = TrainConfig(**args)
    result = train(cfg)
    return 0 if result.get("done") or result.get("best_val_ade") is not None else 1


if __name__ == "__main__":
    sys.exit(main())
