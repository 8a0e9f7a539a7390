"""``tgn``: one command with subcommands for the offline jobs.

Each subcommand lives in its own module exposing ``main(argv: list[str]) -> int``; they are
imported lazily so ``tgn --help`` is fast and a job's heavy imports stay with it.
"""
from __future__ import annotations

import importlib
import sys
from typing import List, Optional

SUBCOMMANDS = {
    "import": ("tgn_ros.jobs.import_data", "import real maps and recordings (Lanelet2, INTERACTION CSV, CommonRoad)"),
    "simulate": ("tgn_ros.jobs.simulate", "run SUMO scenarios and record them as MCAP bags"),
    "build-dataset": ("tgn_ros.jobs.build_dataset", "turn bags into sharded training samples"),
    "train": ("tgn_ros.jobs.train", "train TrafficGraphNet / ablations / baselines"),
    "evaluate": ("tgn_ros.jobs.evaluate", "evaluate models on held-out networks"),
    "calibrate": ("tgn_ros.jobs.calibrate", "fit an exported model's interaction decision rule on validation data"),
    "fit-cv-blend": ("tgn_ros.jobs.fit_cv_blend", "fit an exported model's blend with constant velocity on validation recordings"),
    "ablations": ("tgn_ros.jobs.ablations", "train + evaluate every Table 3 row and baseline on one budget"),
    "export": ("tgn_ros.jobs.export", "export a checkpoint to TorchScript"),
    "real-eval": ("tgn_ros.jobs.real_eval", "score models against kinematic baselines on imported real recordings"),
    "adapt": ("tgn_ros.jobs.adapt", "fine-tune the model on a site's own recordings and score it on held-out ones"),
    "replay": ("tgn_ros.jobs.replay", "replay an MCAP bag through the node"),
    "whatif": ("tgn_ros.jobs.whatif", "counterfactual predictions (force interactions / lights)"),
    "demo": ("tgn_ros.jobs.demo", "replay the shipped demo bag through the node: predictions, metrics, picture"),
    "demo-scene": ("tgn_ros.jobs.demo_scene", "run the pipeline on a small built-in scene"),
    "bench-graph": ("tgn_ros.bench.graph", "benchmark GraphBatch building"),
    "bench-node": ("tgn_ros.bench.node", "benchmark the node's prediction cycle and replay speed"),
    "bench-latency": ("tgn_ros.bench.latency", "end-to-end latency of the node over DDS, quiet and with one core busy"),
    "bench-input-limit": ("tgn_ros.bench.input_limit", "benchmark cycles while oversized objects messages arrive"),
    "soak": ("tgn_ros.bench.soak", "RSS of the node over a long real-time replay (memory growth)"),
}


def _usage() -> str:
    lines = ["usage: tgn <command> [options]", "", "commands:"]
    for name, (_, text) in SUBCOMMANDS.items():
        lines.append(f"  {name:<14} {text}")
    return "\n".join(lines)


def main(argv: Optional[List[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        print(f"tgn: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(SUBCOMMANDS[name][0])
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
