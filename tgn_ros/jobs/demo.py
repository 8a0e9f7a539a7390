"""``tgn demo``: the shipped demo bag through the node, with metrics and pictures.

    tgn demo [--out work_data/demo] [--model M] [--bag B] [--map MAP] [--no-gif] [--no-progress]

Defaults are package data (they work on a fresh clone after ``make venv``): the model
``tgn_ros/data/model.pt``, the bag ``tgn_ros/data/demo.mcap`` and its map
``tgn_ros/data/demo_map.json.gz``.  With ``--bag`` and no ``--map`` the map is the bag's side
map (as ``tgn replay`` finds it), else the shipped one.  A missing file: exit 2, naming it.

What it does -- the code of ``tgn replay --metrics``, in this process:

1. ``tgn_ros.jobs.replay.replay``: the bag's inputs through a ``TgnNode`` on simulated time,
   deterministic cycles every 0.5 s; every output topic written to ``OUT/demo_predictions.mcap``;
2. ``evaluation.ground_truth.GroundTruth.from_bag`` / ``evaluation.replay_metrics``: ADE / FDE at 6 s,
   collision rate, interaction accuracy against the autolabeler on the true paths, accuracy of
   the lights hidden in the input, constant velocity and the map-based baseline (most likely path,
   best of paths) on the demo map beside the model -> ``OUT/metrics.json``, ``OUT/metrics.md``, printed;
3. ``OUT/demo.png`` (``tgn_ros.render``): the cycle with the most GOING / YIELDING actor-actor
   edges (ties: most actors) among those whose 6 s true future lies inside the bag, with the
   true futures from the bag; ``OUT/demo.gif`` over the replayed cycles (at most
   ``--gif-frames``, evenly spaced; skipped with ``--no-gif`` or without Pillow).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Dict, List, Optional, Tuple

import numpy as np
from tqdm import tqdm

from .. import paths
from ..evaluation.ground_truth import GroundTruth
from ..evaluation.replay_metrics import compute_metrics, metrics_table, write_metrics
from ..render.predictions import RenderFrame, pillow_available, render_predictions_png, render_replay_gif
from ..replay.inputs import read_info, resolve_map
from ..scene.map_format import MapFormatError, load_map
from .replay import replay_command

DEFAULT_OUT = os.path.join("work_data", "demo")
PREDICTIONS_BAG = "demo_predictions.mcap"


class DemoError(RuntimeError):
    """A demo input is missing or unusable; the message names it."""


def resolve_inputs(model: str, bag: str, map_path: str) -> Tuple[str, str, str, Dict[str, object]]:
    """(model, bag, map, scenario info) after defaults; raises ``DemoError`` naming a missing file."""
    def need(path: str, what: str, default: bool, hint: str) -> str:
        if not os.path.isfile(path):
            kind = "shipped default " if default else ""
            raise DemoError(f"{kind}{what} {path!r} does not exist" + (f" ({hint})" if default else ""))
        return path

    model = need(model or paths.package_data_path(paths.DEFAULT_MODEL), "model", not model,
                 "pass --model, e.g. one made by `tgn export --random-init --config tgn_fast --resolution 1.0 --out m.pt`")
    bag = need(bag or paths.package_data_path(paths.DEFAULT_DEMO_BAG), "demo bag", not bag,
               "pass --bag, e.g. work_data/sim_demo/test/demo.mcap from `tgn simulate`")
    info = read_info(bag)
    if not map_path:
        map_path = resolve_map(bag, None, info) if bag != paths.package_data_path(paths.DEFAULT_DEMO_BAG) else ""
        default_map = not map_path
        map_path = map_path or paths.package_data_path(paths.DEFAULT_MAP)
    else:
        default_map = False
    map_path = need(map_path, "map", default_map, "pass --map")
    return model, bag, map_path, info


# ----------------------------------------------------------------------------- picture inputs
def interaction_count(pred) -> int:
    """GOING / YIELDING edges between two actors in one cycle's Predictions."""
    labels = pred.edge_labels
    return int(sum(1 for e, (s, d) in enumerate(zip(pred.edge_src, pred.edge_dst))
                   if int(labels[e]) != 0 and not s.startswith("element:") and not d.startswith("element:")))


def pick_cycle(predictions: list, last_truth_stamp: float) -> int:
    """Index of the representative cycle: most GOING/YIELDING actor edges, then most actors, then
    earliest; among cycles whose full horizon ends by ``last_truth_stamp`` when there are any.
    -1 when there are no cycles with actors."""
    best, best_key = -1, None
    for full_only in (True, False):
        for i, p in enumerate(predictions):
            if not p.actor_ids:
                continue
            horizon = p.positions.shape[1] if p.positions.ndim == 3 else 0
            if full_only and p.stamp + p.dt * horizon > last_truth_stamp + 1e-6:
                continue
            key = (interaction_count(p), len(p.actor_ids), -i)
            if best_key is None or key > best_key:
                best, best_key = i, key
        if best >= 0:
            return best
    return best


def truth_for(pred, gt) -> Tuple[Dict[str, np.ndarray], Dict[str, tuple]]:
    """True futures (id -> (T, 2), NaN where the bag has no position) and current poses
    (id -> (x, y, yaw, length, width)) of the predicted actors, from the bag's tracks."""
    horizon = pred.positions.shape[1] if pred.positions.ndim == 3 else 0
    times = pred.stamp + pred.dt * np.arange(1, horizon + 1)
    truth, now = {}, {}
    for tid in pred.actor_ids:
        fut, ok = gt.positions_at(tid, times)
        fut = np.where(ok[:, None], fut, np.nan)
        truth[tid] = fut
        cur, cok = gt.positions_at(tid, np.array([pred.stamp]))
        st = gt.state_at(tid, pred.stamp)
        if cok[0] and st is not None:
            now[tid] = (float(cur[0, 0]), float(cur[0, 1]), st[0], st[1], st[2])
    return truth, now


def last_truth_stamp(gt) -> float:
    ends = [float(tr[0][-1]) for tr in gt.tracks.values() if len(tr[0])]
    return max(ends) if ends else -math.inf


# ----------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tgn demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default=DEFAULT_OUT, help=f"output folder ({DEFAULT_OUT})")
    p.add_argument("--model", default="", help="exported model (default: tgn_ros/data/model.pt)")
    p.add_argument("--bag", default="", help="input bag (default: tgn_ros/data/demo.mcap)")
    p.add_argument("--map", default="", help="map file (default: the bag's side map, else tgn_ros/data/demo_map.json.gz)")
    p.add_argument("--no-gif", action="store_true", help="skip OUT/demo.gif")
    p.add_argument("--gif-frames", type=int, default=120, help="at most this many GIF frames (120)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def main(argv: Optional[List[str]] = None) -> int:
    args = _parser().parse_args(argv)
    try:
        model, bag, map_path, info = resolve_inputs(args.model, args.bag, args.map)
    except DemoError as exc:
        print(f"tgn demo: error: {exc}", file=sys.stderr)
        return 2
    if args.gif_frames < 1:
        print("tgn demo: error: --gif-frames must be >= 1", file=sys.stderr)
        return 2
    out_dir = args.out
    os.makedirs(out_dir, exist_ok=True)
    out_bag = os.path.join(out_dir, PREDICTIONS_BAG)
    if os.path.abspath(out_bag) == os.path.abspath(bag):
        print(f"tgn demo: error: the output {out_bag} would overwrite the input bag", file=sys.stderr)
        return 2
    params: Dict[str, object] = {"model_path": model, "map_path": map_path}
    if info.get("ego_track_id") is not None:
        params["ego_id"] = str(info["ego_track_id"])
    print(f"demo: {bag} (map {map_path}) through the node with {model}", file=sys.stderr)
    res, rc = replay_command("tgn demo", bag, out_bag, params, keep_predictions=True, progress=not args.no_progress)
    if res is None:
        return rc

    try:
        m_data = load_map(map_path)
    except MapFormatError as exc:  # the node loaded it a moment ago; only a race could get here
        print(f"tgn demo: error: {exc}", file=sys.stderr)
        return 2
    gt = GroundTruth.from_bag(bag, "map", m_data.light_ids())
    dt = res.predictions[0].dt if res.predictions else 0.5
    metrics = compute_metrics(res.predictions, gt, dt, map_data=m_data)  # with the map-based baseline
    metrics.update(bag=bag, model=model, map=map_path, input_error=res.error or gt.error or None, realtime=False)
    jpath, mpath = write_metrics(metrics, out_dir)
    rows = metrics_table(metrics)
    width = max(len(k) for k, _ in rows)
    print("\nmetrics:")
    for k, v in rows:
        print(f"  {k:<{width}}  {v}")

    png = gif = None
    idx = pick_cycle(res.predictions, last_truth_stamp(gt))
    if idx >= 0:
        pred = res.predictions[idx]
        truth, now = truth_for(pred, gt)
        png = render_predictions_png(
            m_data, pred, os.path.join(out_dir, "demo.png"), truth=truth, actors_now=now,
            title=f"tgn demo: {os.path.basename(bag)}, cycle {idx + 1}/{len(res.predictions)}",
            time_origin=res.predictions[0].stamp)
    else:
        print("demo: no cycle with actors: no demo.png", file=sys.stderr)
    if args.no_gif:
        pass
    elif not pillow_available():
        print("demo: Pillow is not installed: no demo.gif", file=sys.stderr)
    elif res.predictions:
        n = len(res.predictions)
        picks = np.unique(np.linspace(0, n - 1, min(n, args.gif_frames)).round().astype(int))
        frames = []
        for i in tqdm(picks, desc="demo.gif", unit="frame", disable=args.no_progress):
            p = res.predictions[int(i)]
            truth, now = truth_for(p, gt)
            frames.append(RenderFrame(p, truth, now, title=f"tgn demo: {os.path.basename(bag)}",
                                      time_origin=res.predictions[0].stamp))
        path = os.path.join(out_dir, "demo.gif")
        if render_replay_gif(frames, path, fps=2, map_data=m_data):
            gif = path
    print("\ndemo outputs:")
    print(f"  predictions bag  {out_bag}")
    print(f"  metrics          {mpath}, {jpath}")
    if png:
        print(f"  picture          {png}")
    if gif:
        print(f"  animation        {gif}")
    if res.error:
        print(f"tgn demo: error: input bag damaged, replayed up to the damage: {res.error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
