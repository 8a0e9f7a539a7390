"""``tgn export``: checkpoint -> TorchScript model file (with meta.json), or a random-init model.

    tgn export CHECKPOINT --out model.pt
    tgn export --random-init --config tgn --out model.pt [--seed 0] [--resolution 0.5]
               [--pipeline-config pipeline.json] [--set edge_hidden=32 ...]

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
from ..model.config import PRESETS, ModelConfig, pipeline_for, preset
from ..model.export import ModelLoadError, export_model, load_model, model_from_checkpoint
from ..model.registry import build_model


def _parse_set(items: List[str]) -> dict:
    defaults = ModelConfig()
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects FIELD=VALUE, got {item!r}")
        key, text = item.split("=", 1)
        if not hasattr(defaults, key):
            raise ValueError(f"--set: unknown ModelConfig field {key!r}")
        kind = type(getattr(defaults, key))
        if kind is bool:
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"--set {key}: expected true/false, got {text!r}")
            out[key] = text.lower() in ("true", "1")
        elif kind is tuple:
            out[key] = tuple(float(v) for v in text.split(","))
        else:
            out[key] = kind(text)
    return out


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="tgn export", description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", nargs="?", help="training checkpoint (tgn_ros.model.export.save_checkpoint)")
    ap.add_argument("--out", required=True, help="output TorchScript file (.pt)")
    ap.add_argument("--random-init", action="store_true", help="export an untrained, seeded model")
    ap.add_argument("--config", default="tgn", help="model preset for --random-init (default tgn)")
    ap.add_argument("--seed", type=int, default=0, help="seed for --random-init (default 0)")
    ap.add_argument("--resolution", type=float, default=None,
                    help="raster m/px for --random-init (default: the pipeline's, 0.2 = 200x200)")
    ap.add_argument("--pipeline-config", default=None, help="PipelineConfig JSON for --random-init")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a ModelConfig field for --random-init (repeatable)")
    ap.add_argument("--manifest-hash", default="", help="training data manifest hash to record (--random-init)")
    args = ap.parse_args(argv)
    try:
        if args.random_init:
            if args.checkpoint:
                raise ValueError("give either CHECKPOINT or --random-init, not both")
            if args.config not in PRESETS:
                raise ValueError(f"unknown --config {args.config!r}; known: {', '.join(sorted(PRESETS))}")
            base = preset(args.config, **_parse_set(args.set))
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
        else:
            if not args.checkpoint:
                raise ValueError("CHECKPOINT is required unless --random-init is given")
            model, ckpt = model_from_checkpoint(args.checkpoint)
            cfg, pipe = ckpt["model_config"], ckpt["pipeline_config"]
            extra = dict(ckpt.get("extra") or {})
            extra.update({"manifest_hash": ckpt["manifest_hash"], "random_init": False,
                          "checkpoint": str(args.checkpoint)})
            for key in ("epoch", "step"):
                if key in ckpt:
                    extra[key] = ckpt[key]
        out = export_model(model, cfg, pipe, args.out, extra_meta=extra)
        loaded = load_model(out)  # round-trip check: what we wrote must load
    except (ValueError, OSError, ModelLoadError) as exc:
        print(f"tgn export: error: {exc}", file=sys.stderr)
        return 2
    c = loaded.model_config
    print(f"wrote {out} ({c.model_kind}, decoder={c.decoder}, raster {c.raster_channels}x{c.raster_height}"
          f"x{c.raster_width}, history {c.history}, horizon {c.horizon})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
