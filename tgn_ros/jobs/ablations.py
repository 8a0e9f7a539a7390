"""``tgn ablations``: train every Table 3 row and every baseline on one equal budget, then compare.

    tgn ablations --data work_data/ds_full --data-er work_data/ds_full_er --out runs/ablations \
                  [--train-scenes 2000] [--epochs 2] [--edge-hidden 32] [--only NAME ...] \
                  [--shipped tgn_ros/data/model.pt] [--results results/]

Each variant is one ``tgn train`` run in ``OUT/<name>`` with the same ``TrainConfig`` (same seed,
same training scenes, same epochs) so the comparison is fair; elements-in-raster variants
(Table 3 row 2, RasterNet, SpAGNN) use ``--data-er`` (built with ``--elements-in-raster``).
Resumable: finished runs are skipped and interrupted ones continue from ``last.pt``; with
``--max-minutes`` the sweep stops cleanly after that long (run it again to go on).  At the end
``tgn evaluate`` compares every finished variant (plus constant velocity and, if given, the
shipped model trained on the full budget) on the held-out test networks.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from typing import List, Optional

from ..model.export import load_checkpoint
from . import evaluate
from .train import TrainConfig, train

# name -> (model preset, needs the elements-in-raster dataset)
VARIANTS = [
    ("row0_full", "table3_row0", False),
    ("row1_no_light_pred", "table3_row1", False),
    ("row2_elements_in_raster", "table3_row2", True),
    ("row3_no_velocity", "table3_row3", False),
    ("row4_no_velocity_no_edge_vel", "table3_row4", False),
    ("row5_no_interaction", "table3_row5", False),
    ("row5b_no_interaction_types", "table3_row5b", False),
    ("row6_rnn_decoder", "table3_row6", False),
    ("row7_rnn_no_interaction", "table3_row7", False),
    ("row8_mlp_decoder", "table3_row8", False),
    ("row9_mlp_no_interaction", "table3_row9", False),
    ("rasternet", "rasternet", True),
    ("spagnn", "spagnn", True),
]


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="tgn ablations", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True)
    p.add_argument("--data-er", required=True, help="dataset built with --elements-in-raster")
    p.add_argument("--out", required=True)
    p.add_argument("--results", default="results/ablations")
    p.add_argument("--train-scenes", type=int, default=2000)
    p.add_argument("--epochs", type=int, default=2)
    p.add_argument("--batch-scenes", type=int, default=16)
    p.add_argument("--edge-hidden", type=int, default=32)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--max-minutes", type=float, default=0.0)
    p.add_argument("--max-eval-scenes", type=int, default=0)
    p.add_argument("--actor-edge-radius", type=float, default=-1.0, help="m; -1 = the dataset's graph")
    p.add_argument("--max-actor-neighbors", type=int, default=-1, help="-1 = the dataset's graph")
    p.add_argument("--class-weight-power", type=float, default=1.0)
    p.add_argument("--only", nargs="*", default=None)
    p.add_argument("--shipped", default="", help="also evaluate this exported model (full budget)")
    p.add_argument("--no-eval", action="store_true")
    args = p.parse_args(argv)
    t0 = time.monotonic()
    finished = []
    for name, preset, er in VARIANTS:
        if args.only and name not in args.only:
            continue
        out = os.path.join(args.out, name)
        left = args.max_minutes - (time.monotonic() - t0) / 60 if args.max_minutes else 0.0
        if args.max_minutes and left <= 0.5:
            print(f"tgn ablations: time budget used; run again to continue with {name}")
            break
        cfg = TrainConfig(data=args.data_er if er else args.data, out=out, preset=preset, epochs=args.epochs,
                          batch_scenes=args.batch_scenes, seed=args.seed, workers=args.workers,
                          max_train_samples=args.train_scenes, max_val_samples=600, threads=args.threads,
                          edge_hidden=args.edge_hidden, max_minutes=max(left, 0.0),
                          actor_edge_radius=args.actor_edge_radius, max_actor_neighbors=args.max_actor_neighbors,
                          class_weight_power=args.class_weight_power)
        print(f"== {name} ({preset}{', elements in raster' if er else ''})")
        r = train(cfg)
        if not r.get("done"):
            break
        finished.append(name)
    done = [n for n, _, _ in VARIANTS if os.path.isfile(os.path.join(args.out, n, "best.pt"))
            and int(load_checkpoint(os.path.join(args.out, n, "last.pt")).get("epoch", 0)) >= args.epochs]
    if args.no_eval or not done:
        return 0
    ev = ["--data", args.data, "--data", args.data_er, "--constvel", "--out", args.results,
          "--threads", str(args.threads)]
    if args.max_eval_scenes:
        ev += ["--max-scenes", str(args.max_eval_scenes)]
    if args.shipped and os.path.isfile(args.shipped):
        ev += ["--model", f"shipped tgn_fast (full budget)={args.shipped}"]
    for n in done:
        ev += ["--model", f"{n}={os.path.join(args.out, n, 'best.pt')}"]
    return evaluate.main(ev)


if __name__ == "__main__":
    sys.exit(main())
