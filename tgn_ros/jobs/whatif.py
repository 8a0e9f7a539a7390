"""``tgn whatif``: counterfactual predictions on a recorded bag (paper 4.4), rendered side by side.

    tgn whatif BAG --at T [--force 'A:yield:B' ...] [--light 'ID:green' ...] [--model M] [--map MAP]
               [--out whatif.png] [--enumerate K] [--max-edges 6] [--threads 1]

The bag is decoded with ``msg_adapters.scenario.read_scenario`` (the node's decoders) and its
input events with log time <= T are fed through a ``Predictor`` (the node's pipeline) built from
the model; the graph is built at T, then the model runs twice (``tgn_ros.whatif.counterfactual``):
as is, and with the interaction of each ``--force`` pair and the state of each ``--light``
replaced.  Both are drawn in one PNG (``tgn_ros.render.counterfactual_panels``: map lanes, actors
with ids, predicted paths, GOING (green) / YIELDING (red) arrows for actor-actor edges whose most
likely class is not IGNORING, light nodes coloured by their state (input, or the light head's when
hidden: hollow with '?'), forced edges and flipped lights in magenta; the perturbed panel shows
the base paths dashed grey).  A short summary (per-actor mean / final displacement of the
perturbed prediction from the base one, most moved first) goes to stdout.

* ``--at T``: seconds from the bag start (the first input message), or an absolute stamp in
  seconds when T > 1e6.  It must lie within the bag's input messages.
* ``--force 'A:yield:B'`` (A yields to B), ``'A:go:B'``, ``'A:ignore:B'``: A, B track ids of
  actors in the graph at T.  ``--light 'ID:STATE'``: map traffic-light id, STATE red / yellow /
  green / unknown.  Both repeatable.
* ``--model``: exported model (default: the shipped ``tgn_ros/data/model.pt``, as the node);
  ``--map``: map file (default: the map recorded next to the bag, as ``tgn replay``, else the
  shipped demo map).
* ``--enumerate K``: also the top-K joint interaction assignments (``joint_assignments``, given
  the --force / --light perturbation: forced pairs stay fixed) with their probability mass, printed
  and drawn as K panels in ``<out stem>_joint.png`` (``--enumerate-out``).  The masses assume the
  actor pairs are independent (an approximation; see ``tgn_ros.whatif.counterfactual``).

Exit status 2, with a one-line message and no traceback, for bad --force / --light specs, ids not
in the graph at T, T outside the bag, and unreadable bag / map / model files.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
from typing import List, Optional, Tuple

import numpy as np
import torch

from msg_adapters.bag import BagReadError
from msg_adapters.scenario import read_scenario
from tgn_ros.whatif import counterfactual as cf
from tgn_ros.whatif.counterfactual import displacement
from tgn_ros.whatif.counterfactual_specs import describe_assignment, parse_force, parse_light
from tgn_ros.replay.inputs import read_info, resolve_map
from tgn_ros.scene.driving_side import mirror_poses
from tgn_ros.scene.map_format import MapFormatError
from tgn_ros.model.export import ModelLoadError, load_model
from tgn_ros.paths import DEFAULT_MAP, DEFAULT_MODEL, package_data_path
from tgn_ros.predictor import Predictor
from tgn_ros.render.counterfactual_panels import render_joint, render_whatif
from tgn_ros.types import INTERACTION_NAMES, Interaction

ABSOLUTE_STAMP = 1e6  # --at above this is an absolute stamp (s), else seconds from the bag start


class WhatifError(RuntimeError):
    """Bad arguments or input files: the message names the cause (exit 2)."""


# ----------------------------------------------------------------------------- inputs
def default_model_path() -> str:
    return package_data_path(DEFAULT_MODEL)


def default_map_path(bag: str) -> str:
    """The map recorded with the bag (``tgn replay``'s rule), else the node's shipped map."""
    return resolve_map(bag, None, read_info(bag)) or package_data_path(DEFAULT_MAP)


def resolve_stamp(at: float, span: Tuple[float, float]) -> float:
    """``--at`` -> absolute stamp; WhatifError when outside ``span`` (the bag's input messages)."""
    if not math.isfinite(at):
        raise WhatifError(f"--at {at}: not a finite time")
    t0, t1 = span
    t = float(at) if at > ABSOLUTE_STAMP else t0 + float(at)
    if not (t0 - 1e-6 <= t <= t1 + 1e-6):
        raise WhatifError(f"--at {at:g}: stamp {t:.3f} is outside the bag (inputs from {t0:.3f} to {t1:.3f}, "
                          f"i.e. --at 0 .. {t1 - t0:.2f} s from the start)")
    return t


def build_graph(record, model, stamp: float, threads: int = 1):
    """Feed the record's events with stamp <= ``stamp`` through a Predictor; -> (batch, predictor)."""
    frame = record.map_data.frame_id or "map"
    predictor = Predictor(model, record.map_data, fixed_frame=frame, torch_threads=threads)
    ego = record.info.get("ego_track_id")
    predictor.ego_id = str(ego) if ego is not None else None
    for t, kind, items in record.events:
        if t > stamp + 1e-9:
            break
        if kind == "objects":
            predictor.add_objects(items)
        else:
            predictor.add_lights(items)
    batch, _ = predictor.build(stamp)
    if not np.asarray(batch.is_actor).any():
        raise WhatifError(f"no actors in the graph at stamp {stamp:.3f}")
    return batch, predictor


def map_frame_view(batch):
    """``batch`` with its node poses (N, 3) in the real map frame, for the pictures: a left-hand map's
    batch is of the mirrored scene (``batch.meta["mirrored"]``; the predictions come back in the map
    frame, ``tgn_ros.predictor.to_map_frame``)."""
    if not batch.meta.get("mirrored"):
        return batch
    return dataclasses.replace(batch, node_poses=mirror_poses(batch.node_poses))


# ----------------------------------------------------------------------------- summary
def summary_lines(batch, res) -> List[str]:
    out = []
    rows = {(s, d): e for e, (s, d) in enumerate(zip(res.base.edge_src, res.base.edge_dst))}

    def fmt(p):
        return " ".join(f"{n[0]} {v:.2f}" for n, v in zip(INTERACTION_NAMES, p))

    for s, kind, d in res.forces:
        line = describe_assignment({(s, d): Interaction(kind)})[0]
        base = "; ".join(f"{a}->{b}: {fmt(res.base.edge_probs[rows[(a, b)]])}" for a, b in ((s, d), (d, s))
                         if (a, b) in rows)
        out.append(f"forced: {line}  (model: {base})")
    base_lights = dict(zip(res.base.light_ids, zip(res.base.light_states, res.base.light_inferred)))
    pert_lights = dict(zip(res.perturbed.light_ids, res.perturbed.light_states))
    for lid, st in res.lights:
        was, inferred = base_lights[lid]
        out.append(f"light {lid}: {was.name}{' (inferred)' if inferred else ''} -> {st.name}")
    changed = [f"{lid} {base_lights[lid][0].name}->{st.name}" for lid, st in pert_lights.items()
               if lid in base_lights and st != base_lights[lid][0] and lid not in {l for l, _ in res.lights}]
    if changed:
        out.append("inferred light states changed: " + ", ".join(changed))
    disp = displacement(res.base, res.perturbed)
    order = sorted(disp, key=lambda a: (-disp[a][0], a))
    out.append("trajectory change, perturbed vs original (mean / final displacement over the horizon):")
    for a in order[:8]:
        out.append(f"  actor {a:>8}: {disp[a][0]:7.3f} m / {disp[a][1]:7.3f} m")
    if len(order) > 8:
        out.append(f"  ... {len(order) - 8} more")
    if disp:
        mean = float(np.mean([v[0] for v in disp.values()]))
        fin = float(np.mean([v[1] for v in disp.values()]))
        out.append(f"mean displacement change over {len(disp)} actors: {mean:.3f} m (final step {fin:.3f} m)")
    return out


# ----------------------------------------------------------------------------- main
def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="tgn whatif", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag", help="recorded MCAP bag (tgn simulate / the node's input topics)")
    ap.add_argument("--at", type=float, required=True,
                    help="time T: seconds from the bag start, or an absolute stamp (s) if > 1e6")
    ap.add_argument("--force", action="append", default=[], metavar="A:yield:B",
                    help="force an interaction: A:yield:B, A:go:B or A:ignore:B (repeatable)")
    ap.add_argument("--light", action="append", default=[], metavar="ID:STATE",
                    help="set traffic light ID to red/yellow/green/unknown (repeatable)")
    ap.add_argument("--model", default=None, help="exported model (default: the shipped tgn_ros/data/model.pt)")
    ap.add_argument("--map", default=None, help="map file (default: the bag's recorded map, else the shipped one)")
    ap.add_argument("--out", default="whatif.png", help="output PNG (default whatif.png)")
    ap.add_argument("--enumerate", type=int, default=0, metavar="K",
                    help="also the top-K joint interaction assignments (second PNG)")
    ap.add_argument("--max-edges", type=int, default=6, help="actor pairs enumerated at most (default 6)")
    ap.add_argument("--ignore-threshold", type=float, default=0.9,
                    help="pairs with P(IGNORING) at or above this are not enumerated (default 0.9)")
    ap.add_argument("--enumerate-out", default=None, help="PNG for --enumerate (default <out stem>_joint.png)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = ap.parse_args(argv)

    try:
        return _run(args)
    except WhatifError as exc:
        print(f"tgn whatif: error: {exc}", file=sys.stderr)
        return 2


def _run(args) -> int:
    if args.threads > 0:
        torch.set_num_threads(int(args.threads))
    if args.enumerate < 0:
        raise WhatifError(f"--enumerate must be >= 0, got {args.enumerate}")
    try:  # spec syntax first: fail before any file is read
        forces = [parse_force(s) for s in args.force]
        lights = [parse_light(s) for s in args.light]
    except ValueError as exc:
        raise WhatifError(str(exc)) from None
    if not os.path.isfile(args.bag):
        raise WhatifError(f"bag {args.bag}: not found")
    model_path = args.model or default_model_path()
    try:
        model = load_model(model_path)
    except ModelLoadError as exc:
        raise WhatifError(str(exc)) from None
    try:
        map_path = args.map or default_map_path(args.bag)
        record = read_scenario(args.bag, map_path)
    except BagReadError as exc:
        raise WhatifError(f"bag {args.bag}: {exc}") from None
    except (MapFormatError, OSError) as exc:
        raise WhatifError(f"map: {exc}") from None
    if not record.events:
        raise WhatifError(f"bag {args.bag}: no input messages (objects / traffic lights)")
    stamp = resolve_stamp(args.at, record.span)
    batch, predictor = build_graph(record, model, stamp, args.threads)
    frame = predictor.fixed_frame
    try:
        res = cf.counterfactual_outputs(model, batch, forces, lights, frame_id=frame)
        joint = (cf.joint_assignments(model, batch, top_k=args.enumerate, max_edges=args.max_edges,
                                      ignore_threshold=args.ignore_threshold, forces=forces, lights=lights,
                                      frame_id=frame) if args.enumerate else [])
    except ValueError as exc:
        raise WhatifError(str(exc)) from None

    n_act = int(np.asarray(batch.is_actor).sum())
    rel = stamp - record.span[0]
    head = (f"{os.path.basename(args.bag)} at t={rel:.2f} s (stamp {stamp:.3f}): {n_act} actors, "
            f"{batch.num_nodes - n_act} elements, {batch.num_edges} edges; model {model_path}")
    print("whatif " + head)
    for line in summary_lines(batch, res):
        print(line)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    render_whatif(map_frame_view(batch), res, record.map_data, args.out, head)
    print(f"wrote {args.out}")
    if joint:
        n_pairs = len({frozenset(k) for k in joint[0].assignment})
        print(f"top-{len(joint)} joint interaction assignments ({n_pairs} uncertain actor pairs enumerated, "
              f"{3 ** n_pairs} assignments; masses assume independent pairs):")
        for n, ja in enumerate(joint):
            lines = describe_assignment(ja.assignment) or ["(no uncertain pair)"]
            print(f"  #{n + 1} mass {ja.probability:.4f}: " + "; ".join(lines))
        print(f"  total mass of the top {len(joint)}: {sum(j.probability for j in joint):.4f}")
        jpath = args.enumerate_out or os.path.splitext(args.out)[0] + "_joint.png"
        render_joint(map_frame_view(batch), joint, record.map_data, jpath, head, flipped={lid for lid, _ in lights},
                     forces=forces)
        print(f"wrote {jpath}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
