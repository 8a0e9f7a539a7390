"""Counterfactual panels (``tgn whatif``): base and perturbed predictions side by side, and one
panel per joint interaction assignment.

A panel (``draw_scene``) shows, in the map frame: lane boundaries, actors with ids and headings,
predicted paths, GOING (green) / YIELDING (red) arrows for actor-actor edges whose label is not
IGNORING (with its probability), light nodes coloured by their state (input, or the light head's
when hidden: hollow with '?'), other elements (stop signs, yield signs), forced / enumerated edges
and flipped lights in magenta, and optionally another prediction's paths dashed grey.
"""
from __future__ import annotations

import math
import textwrap
from typing import Dict, Sequence, Set, Tuple

import numpy as np

from ..types import Interaction
from ..whatif.counterfactual_specs import describe_assignment
from .backend import pyplot

_STATE_COLOUR = {"RED": "red", "YELLOW": "gold", "GREEN": "limegreen", "UNKNOWN": "0.5"}
_HIGHLIGHT = "magenta"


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
    import matplotlib.patheffects as pe  # heavy (see .backend)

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
    import matplotlib  # heavy (see .backend)

    cmap = matplotlib.colormaps["tab10"]
    return {a: cmap(k % 10) for k, a in enumerate(actor_ids)}


LEGEND = ("arrows i->j: GOING (green) = i goes ahead of j, YIELDING (red) = i yields to j (most likely class, "
          "IGNORING not drawn)\nlights: filled = input state, hollow '?' = inferred by the model; "
          "magenta = forced / flipped")


def render_whatif(batch, res, map_data, png: str, title: str) -> None:
    """Base and perturbed panels of a ``CounterfactualResult`` side by side in ``png``."""
    plt = pyplot()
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
    plt = pyplot()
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
