"""``tgn export``: checkpoint or model file -> TorchScript (with meta.json) or ONNX model file.

    tgn export CHECKPOINT --out model.pt
    tgn export CHECKPOINT_OR_MODEL --format onnx --out model.onnx
    tgn export CHECKPOINT_OR_MODEL --set anchor_logit=3 --out model.pt   # config fields that keep the weights
    tgn export --random-init --config tgn --out model.pt [--seed 0] [--resolution 0.5]
               [--pipeline-config pipeline.json] [--set edge_hidden=32 ...] [--format onnx]

The input is a training checkpoint or a model file exported before (its weights are loaded into
the eager model built from its ``meta.json``; e.g. the shipped ``tgn_ros/data/model.pt``).
``--format onnx`` writes an ONNX model for ``inference_backend: onnx``
(``tgn_ros.model.onnx_export``: dynamic node / edge counts, the same metadata in the ONNX
file's metadata_props), loads it with ONNX Runtime and checks its outputs against the eager
model's on two small graphs (max |difference| <= ``ONNX_CHECK_TOL``).

``--random-init`` exports a seeded, untrained model of a preset (``tgn_ros.model.config.PRESETS``)
so the node can be tested before training exists.  Its pipeline config is the default one fitted
to the preset (elements rasterized for the baselines / Table 3 row 2), at ``--resolution`` m/px,
or the JSON given by ``--pipeline-config``; the model is then sized to that pipeline.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import List, Optional

import torch

from ..config import PipelineConfig, RasterSpec
from ..model.config import PRESETS, parse_overrides, pipeline_for, preset
from ..model.export import ModelLoadError, export_model, load_model
from ..model.onnx_export import eager_from_file, example_inputs, export_onnx, output_names
from ..model.onnx_runtime import load_onnx_model
from ..model.registry import build_model
from ..predictor import run_model

ONNX_CHECK_TOL = 1e-4
FORMATS = ("torchscript", "onnx")


def check_onnx(model, cfg, loaded) -> float:
    """Max |eager - ONNX| over the ONNX outputs (``onnx_export.output_names``; not the eager
    model's training-only ones, e.g. a shared K-mode rollout's ``base_traj``) on two small graphs
    (5 nodes with edges; one node, no edges)."""
    worst = 0.0
    for n_actors, n_elements in ((3, 2), (1, 0)):
        x = example_inputs(cfg, n_actors, n_elements, seed=1)
        with torch.no_grad():
            ref = model.eval()(**x)
        got = run_model(loaded, x)
        for k in output_names(cfg):
            v = ref[k]
            if v.numel():
                worst = max(worst, float((v - got[k]).abs().max()))
    return worst


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="tgn export", description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", nargs="?", metavar="CHECKPOINT_OR_MODEL",
                    help="training checkpoint (tgn_ros.model.export.save_checkpoint) or exported model file")
    ap.add_argument("--out", required=True, help="output file (.pt for TorchScript, .onnx for ONNX)")
    ap.add_argument("--format", choices=FORMATS, default="torchscript",
                    help="torchscript (default; the node's default backend) or onnx")
    ap.add_argument("--random-init", action="store_true", help="export an untrained, seeded model")
    ap.add_argument("--config", default="tgn", help="model preset for --random-init (default tgn)")
    ap.add_argument("--seed", type=int, default=0, help="seed for --random-init (default 0)")
    ap.add_argument("--resolution", type=float, default=None,
                    help="raster m/px for --random-init (default: the pipeline's, 0.2 = 200x200)")
    ap.add_argument("--pipeline-config", default=None, help="PipelineConfig JSON for --random-init")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a ModelConfig field (repeatable); with CHECKPOINT_OR_MODEL only fields that keep the tensors")
    ap.add_argument("--manifest-hash", default="", help="training data manifest hash to record (--random-init)")
    args = ap.parse_args(argv)
    try:
        if args.random_init:
            if args.checkpoint:
                raise ValueError("give either CHECKPOINT or --random-init, not both")
            if args.config not in PRESETS:
                raise ValueError(f"unknown --config {args.config!r}; known: {', '.join(sorted(PRESETS))}")
            base = preset(args.config, **parse_overrides(args.set))
            if args.pipeline_config:
                text = Path(args.pipeline_config).read_text()
                try:
                    pipe = PipelineConfig.from_dict(json.loads(text))
                except (ValueError, TypeError) as exc:
                    raise ValueError(f"{args.pipeline_config}: bad pipeline config: {exc}") from None
            else:
                pipe = pipeline_for(base)
            if args.resolution is not None:
                r = pipe.raster
                pipe = PipelineConfig(pipe.history, RasterSpec(resolution=args.resolution, ahead=r.ahead,
                                                               behind=r.behind, side=r.side,
                                                               elements_in_raster=r.elements_in_raster,
                                                               line_width_m=r.line_width_m), pipe.graph)
            cfg = base.with_pipeline(pipe)
            torch.manual_seed(args.seed)
            model = build_model(cfg)
            extra = {"manifest_hash": args.manifest_hash, "random_init": True, "seed": args.seed,
                     "preset": args.config}
            meta = None
        else:
            if not args.checkpoint:
                raise ValueError("CHECKPOINT_OR_MODEL is required unless --random-init is given")
            model, cfg, pipe, meta = eager_from_file(args.checkpoint)
            extra = dict(meta.get("extra") or {}, manifest_hash=meta["manifest_hash"])
            if args.set:  # config fields that keep the weights (e.g. anchor_logit): the same tensors, strictly
                cfg = cfg.replace(**parse_overrides(args.set))
                state = model.state_dict()
                model = build_model(cfg)
                try:
                    model.load_state_dict(state)
                except RuntimeError as exc:
                    raise ValueError(f"--set {' '.join(args.set)} changes the model's tensors: {exc}") from None
                model.eval()
        if args.format == "onnx":
            out = export_onnx(model, cfg, pipe, args.out, extra_meta=extra, meta=meta)
            loaded = load_onnx_model(out)  # round-trip check: what we wrote must load and match
            diff = check_onnx(model, cfg, loaded)
            if not diff <= ONNX_CHECK_TOL:
                raise ValueError(f"{out}: ONNX outputs differ from the model's by {diff:.3g} "
                                 f"(> {ONNX_CHECK_TOL:g})")
        else:
            out = export_model(model, cfg, pipe, args.out, extra_meta=extra)
            loaded = load_model(out)  # round-trip check: what we wrote must load
    except (ValueError, OSError, ModelLoadError) as exc:
        print(f"tgn export: error: {exc}", file=sys.stderr)
        return 2
    c = loaded.model_config
    print(f"wrote {out} ({args.format}, {c.model_kind}, decoder={c.decoder}, raster {c.raster_channels}x{c.raster_height}"
          f"x{c.raster_width}, history {c.history}, horizon {c.horizon})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
