"""``tgn whatif``: counterfactual predictions on a recorded bag (paper 4.4), rendered side by side.

    tgn whatif BAG --at T [--force 'A:yield:B' ...] [--light 'ID:green' ...] [--model M] [--map MAP]
               [--out whatif.png] [--enumerate K] [--max-edges 6] [--threads 1]

The bag is decoded with ``msg_adapters.scenario.read_scenario`` (the node's decoders) and its
input events with log time <= T are fed through a ``Predictor`` (the node's pipeline) built from
the model; the graph is built at T, then the model runs twice (``tgn_ros.counterfactual``):
as is, and with the interaction of each ``--force`` pair and the state of each ``--light``
replaced.  Both are drawn in one PNG (map lanes, actors with ids, predicted paths, GOING (green)
/ YIELDING (red) arrows for actor-actor edges whose most likely class is not IGNORING, light nodes
coloured by their state (input, or the light head's when hidden: hollow with '?'), forced edges and
flipped lights in magenta; the perturbed panel shows the base paths dashed grey).  A short summary
(per-actor mean / final displacement of the perturbed prediction from the base one, most moved
first) goes to stdout.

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
  actor pairs are independent (an approximation; see ``tgn_ros.counterfactual``).

Exit status 2, with a one-line message and no traceback, for bad --force / --light specs, ids not
in the graph at T, T outside the bag, and unreadable bag / map / model files.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import textwrap
from typing import Dict, List, Optional, Sequence, Set, Tuple

import numpy as np
import torch

from msg_adapters.bag import BagReadError
from msg_adapters.scenario import read_scenario
from tgn_ros import counterfactual as cf
from tgn_ros.counterfactual import describe_assignment, displacement
from tgn_ros.jobs.replay import read_info, resolve_map
from tgn_ros.map_format import MapFormatError
from tgn_ros.model.export import ModelLoadError, load_model
from tgn_ros.paths import DEFAULT_MAP, DEFAULT_MODEL, package_data_path
from tgn_ros.predictor import Predictor
from tgn_ros.types import INTERACTION_NAMES, Interaction

# matplotlib: imported in the drawing functions only (a heavy import; the Agg backend is chosen first)

ABSOLUTE_STAMP = 1e6  # --at above this is an absolute stamp (s), else seconds from the bag start

_STATE_COLOUR = {"RED": "red", "YELLOW": "gold", "GREEN": "limegreen", "UNKNOWN": "0.5"}
_HIGHLIGHT = "magenta"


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


# ----------------------------------------------------------------------------- drawing
def _rows(batch) -> Dict[str, int]:
    return {nid: k for k, nid in enumerate(batch.node_ids)}


def scene_extent(batch, preds: Sequence, margin: float = 12.0, minimum: float = 35.0):
    """(cx, cy, half) square view around the actors' current and predicted positions."""
    rows = np.flatnonzero(batch.is_actor)
    pts = [np.asarray(batch.node_poses, np.float64)[rows, :2]]
    pts += [p.positions.reshape(-1, 2) for p in preds if len(p.actor_ids)]
    pts = np.concatenate(pts, axis=0)
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(0), pts.max(0)
    c = (lo + hi) / 2
    half = max(minimum, float((hi - lo).max()) / 2 + margin)
    return float(c[0]), float(c[1]), half


def draw_scene(ax, batch, pred, map_data, title: str, extent, colours: Dict[str, object],
               highlight_edges: Set[Tuple[str, str]] = frozenset(), highlight_lights: Set[int] = frozenset(),
               ghost=None, highlight_label: str = "forced") -> None:
    """One panel: lanes, elements, actors, predicted paths, interaction arrows.

    ``highlight_edges``: directed (src, dst) id pairs drawn bold with a magenta halo;
    ``highlight_lights``: light ids ringed magenta; ``ghost``: Predictions drawn dashed grey.
    """
    import matplotlib.patheffects as pe

    cx, cy, half = extent
    for lane in map_data.lanes:
        for line in (lane.left_boundary, lane.right_boundary):
            ax.plot(line[:, 0], line[:, 1], color="0.82", lw=0.6, zorder=1)
    poses = np.asarray(batch.node_poses, np.float64)
    rows = _rows(batch)
    # traffic elements
    light_state = {lid: (st, inf) for lid, st, inf in zip(pred.light_ids, pred.light_states, pred.light_inferred)}
    types = np.argmax(np.asarray(batch.node_types), axis=1)
    for k in np.flatnonzero(~np.asarray(batch.is_actor)):
        x, y = poses[k, :2]
        eid = int(batch.element_ids[k])
        if eid in light_state:
            st, inferred = light_state[eid]
            col = _STATE_COLOUR[st.name]
            ax.plot(x, y, "o", ms=8, zorder=4, mfc="white" if inferred else col, mec=col, mew=2.0)
            ax.text(x + 1.2, y + 1.2, f"L{eid}{'?' if inferred else ''}", fontsize=6, color="0.2", zorder=6,
                    clip_on=True)
        else:
            marker, col = ("8", "darkred") if int(types[k]) == 1 else ("v", "darkorange")
            ax.plot(x, y, marker, ms=7, color=col, zorder=4)
            ax.text(x + 1.2, y + 1.2, f"E{eid}", fontsize=6, color="0.3", zorder=6, clip_on=True)
        if eid in highlight_lights:
            ax.plot(x, y, "o", ms=17, mfc="none", mec=_HIGHLIGHT, mew=2.2, zorder=5)
    # ghost (base) paths
    if ghost is not None:
        for a, path in zip(ghost.actor_ids, ghost.positions):
            if a in rows:
                p = np.vstack([poses[rows[a], :2], path])
                ax.plot(p[:, 0], p[:, 1], ls="--", color="0.55", lw=1.0, zorder=2)
    # actors and predicted paths
    for a, path in zip(pred.actor_ids, pred.positions):
        k = rows[a]
        col = colours.get(a, "tab:blue")
        p = np.vstack([poses[k, :2], path])
        ax.plot(p[:, 0], p[:, 1], "-", color=col, lw=1.6, zorder=3)
        ax.plot(path[:, 0], path[:, 1], ".", color=col, ms=3, zorder=3)
        x, y, yaw = poses[k]
        ax.plot(x, y, "s", color=col, ms=7, mec="k", zorder=6)
        ax.plot([x, x + 3 * math.cos(yaw)], [y, y + 3 * math.sin(yaw)], color="k", lw=1.0, zorder=6)
        ax.text(x + 1.5, y - 2.5, a, fontsize=8, weight="bold", zorder=7, clip_on=True,
                path_effects=[pe.withStroke(linewidth=2.5, foreground="white")])
    # interaction arrows (actor-actor edges only; the autolabeler's semantics)
    actors = set(pred.actor_ids)
    labels = pred.edge_labels
    for e, (s, d) in enumerate(zip(pred.edge_src, pred.edge_dst)):
        if s not in actors or d not in actors:
            continue
        lab = int(labels[e])
        forced = (s, d) in highlight_edges
        if lab == 0:
            continue
        col = "green" if lab == 1 else "red"
        name = "GOING" if lab == 1 else "YIELDING"
        p0, p1 = poses[rows[s], :2], poses[rows[d], :2]
        effects = [pe.withStroke(linewidth=4.5, foreground=_HIGHLIGHT, alpha=0.6)] if forced else None
        ax.annotate("", xy=p1, xytext=p0, zorder=5,
                    arrowprops=dict(arrowstyle="-|>", color=col, lw=2.2 if forced else 1.0, alpha=0.9,
                                    shrinkA=5, shrinkB=5, connectionstyle="arc3,rad=0.18",
                                    path_effects=effects))
        mid = (p0 + p1) / 2
        normal = np.array([p1[1] - p0[1], p0[0] - p1[0]])
        normal = normal / (np.linalg.norm(normal) + 1e-9)
        q = mid + normal * 0.09 * np.linalg.norm(p1 - p0)
        ax.text(q[0], q[1], f"{name} {pred.edge_probs[e, lab]:.2f}{f' ({highlight_label})' if forced else ''}",
                fontsize=5.5, color=col, ha="center", zorder=7, clip_on=True,
                path_effects=[pe.withStroke(linewidth=2, foreground="white")])
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)
    ax.set_title(title, fontsize=8)


def _colours(actor_ids: Sequence[str]) -> Dict[str, object]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {a: cmap(k % 10) for k, a in enumerate(actor_ids)}


LEGEND = ("arrows i->j: GOING (green) = i goes ahead of j, YIELDING (red) = i yields to j (most likely class, "
          "IGNORING not drawn)\nlights: filled = input state, hollow '?' = inferred by the model; "
          "magenta = forced / flipped")


def render_whatif(batch, res, map_data, png: str, title: str) -> None:
    """Base and perturbed panels of a ``CounterfactualResult`` side by side in ``png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    forced: Set[Tuple[str, str]] = set()
    assignment = {}
    for s, kind, d in res.forces:
        forced |= {(s, d), (d, s)}
        assignment[(s, d)] = Interaction(kind)
    flipped = {lid for lid, _ in res.lights}
    colours = _colours(res.base.actor_ids)
    extent = scene_extent(batch, [res.base, res.perturbed])
    fig, axes = plt.subplots(1, 2, figsize=(13, 7.2), layout="constrained")
    draw_scene(axes[0], batch, res.base, map_data, "original prediction", extent, colours,
               highlight_lights=flipped)
    what = describe_assignment(assignment) + [f"light {lid} -> {st.name}" for lid, st in res.lights]
    draw_scene(axes[1], batch, res.perturbed, map_data,
               "perturbed: " + textwrap.fill("; ".join(what) if what else "(nothing forced)", 90)
               + "\n(dashed grey: original paths)",
               extent, colours, highlight_edges=forced, highlight_lights=flipped, ghost=res.base)
    fig.suptitle(title + "\n" + LEGEND, fontsize=8)
    fig.savefig(png, dpi=110)
    plt.close(fig)


def render_joint(batch, joint, map_data, png: str, title: str, flipped: Set[int] = frozenset(),
                 forces: Sequence = ()) -> None:
    """One panel per joint assignment (enumerated and forced pairs highlighted) in ``png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = len(joint)
    cols = min(k, 3)
    nrows = int(math.ceil(k / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(5.2 * cols, 6.0 * nrows + 0.8), squeeze=False,
                             layout="constrained")
    forced = {(s, d) for s, _, d in forces} | {(d, s) for s, _, d in forces}
    colours = _colours(joint[0].predictions.actor_ids)
    extent = scene_extent(batch, [j.predictions for j in joint])
    for n, ja in enumerate(joint):
        ax = axes[n // cols][n % cols]
        lines = describe_assignment(ja.assignment) or ["(no uncertain pair: the model's prediction)"]
        draw_scene(ax, batch, ja.predictions, map_data, f"#{n + 1}  mass {ja.probability:.3f}\n" + "\n".join(lines),
                   extent, colours, highlight_edges=set(ja.assignment) | forced, highlight_lights=flipped,
                   highlight_label="set")
    for n in range(k, nrows * cols):
        axes[n // cols][n % cols].axis("off")
    fig.suptitle(title + "\nmagenta: enumerated (and --force) pairs, set one-hot; masses assume independent pairs "
                 "(an approximation)\n" + LEGEND, fontsize=8)
    fig.savefig(png, dpi=100)
    plt.close(fig)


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
        forces = [cf.parse_force(s) for s in args.force]
        lights = [cf.parse_light(s) for s in args.light]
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
    render_whatif(batch, res, record.map_data, args.out, head)
    print(f"wrote {args.out}")
    if joint:
        n_pairs = len({frozenset(k) for k in joint[0].assignment})
        print(f"top-{len(joint)} joint interaction assignments ({n_pairs} uncertain actor pairs enumerated, "
              f"{3 ** n_pairs} assignments; masses assume independent pairs):")
        for n, ja in enumerate(joint):
            lines = cf.describe_assignment(ja.assignment) or ["(no uncertain pair)"]
            print(f"  #{n + 1} mass {ja.probability:.4f}: " + "; ".join(lines))
        print(f"  total mass of the top {len(joint)}: {sum(j.probability for j in joint):.4f}")
        jpath = args.enumerate_out or os.path.splitext(args.out)[0] + "_joint.png"
        render_joint(batch, joint, record.map_data, jpath, head, flipped={lid for lid, _ in lights}, forces=forces)
        print(f"wrote {jpath}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
