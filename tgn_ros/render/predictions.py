"""Pictures of node predictions: one cycle as a PNG, a replay as an animated GIF.

``render_predictions_png(map_data, predictions, out_png, truth=None, actors_now=None, title="")``
draws, in the map frame:

* the map: lane boundaries (painted markings dark, kerbs grey, footpaths light), centrelines
  faint dotted, turn regions lightly filled;
* actors as oriented boxes with their ids, at ``actors_now[id] = (x, y, yaw)`` or
  ``(x, y, yaw, length, width)`` (default size 4.5 x 1.8 m); without ``actors_now`` an actor sits
  at its first predicted position minus one step of predicted velocity, oriented along it;
* predicted paths (orange, from the current position through the ``(A, T, 2)`` predictions;
  an actor with several paths, a K-mode model's, ``Predictions.paths_of``, also its others,
  thinner, their opacity from the confidence: ``predictions.path_alpha``) and true future paths (blue, ``truth[id] = (T, 2)``; NaN rows = unknown, left out);
* interaction arrows of the actor -> actor edges, src -> dst, coloured by the predicted label:
  GOING green ("src goes before dst"), YIELDING red ("src yields to dst"); IGNORING edges and
  edges with a traffic element are not drawn (interactions are labelled between actors only);
  when both directions of a pair are drawn they bend apart (more than 40 arrows: straight, light);
* traffic lights as discs coloured by their inferred state (``Predictions.light_states``); a
  light that was hidden in the input (``light_inferred``) is a ring in that colour with a ``?``
  ("inferred"); map lights that are not in the graph are small grey dots; stop signs are red
  octagons, yield signs white triangles;
* the view zoomed to the actors (their current positions and paths, 15 m margin, at least 40 m
  across).

``render_replay_gif(frames, out_gif, fps=2, map_data=m)``: one picture per ``RenderFrame`` (all on the view of
their union), written with Pillow (a matplotlib dependency).  Returns False without writing when
Pillow is not installed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from ..predictions import Predictions, path_alpha
from ..scene.map_format import MapData
from ..types import ElementKind, Interaction, LightState
from .backend import pyplot

# matplotlib.patches / .lines: imported inside the drawing functions (heavy; see .backend)

ELEMENT_PREFIX = "element:"
DEFAULT_SIZE = (4.5, 1.8)
MARGIN = 15.0
MIN_EXTENT = 40.0
PRED_COLOUR = "tab:orange"
TRUE_COLOUR = "tab:blue"
EDGE_COLOURS = {Interaction.GOING: "tab:green", Interaction.YIELDING: "tab:red"}
LIGHT_COLOURS = {LightState.RED: "red", LightState.YELLOW: "gold", LightState.GREEN: "limegreen",
                 LightState.UNKNOWN: "0.6"}


@dataclass
class RenderFrame:
    """One picture: the arguments of ``render_predictions_png`` minus the map and file."""

    predictions: Predictions
    truth: Optional[Dict[str, np.ndarray]] = None
    actors_now: Optional[Dict[str, tuple]] = None
    title: str = ""
    time_origin: Optional[float] = None


@dataclass
class _Scene:
    """Per-picture geometry derived from the inputs (map-frame, metres)."""

    poses: Dict[str, Tuple[float, float, float, float, float]] = field(default_factory=dict)  # x y yaw l w
    points: List[np.ndarray] = field(default_factory=list)  # everything the view should contain


def _actor_poses(pred: Predictions, actors_now: Optional[Mapping[str, tuple]]) -> Dict[str, tuple]:
    out = {}
    pos = np.asarray(pred.positions, float)
    vel = np.asarray(pred.velocities, float)
    for a, aid in enumerate(pred.actor_ids):
        given = (actors_now or {}).get(aid)
        if given is not None:
            x, y, yaw = (float(v) for v in given[:3])
            length, width = (float(given[3]), float(given[4])) if len(given) >= 5 else DEFAULT_SIZE
        elif pos.ndim == 3 and pos.shape[1]:
            v = vel[a, 0] if vel.ndim == 3 and vel.shape[1] else np.zeros(2)
            x, y = pos[a, 0] - v * float(pred.dt)
            d = pos[a, 0] - np.array([x, y])
            yaw = math.atan2(d[1], d[0]) if np.hypot(*d) > 1e-6 else 0.0
            length, width = DEFAULT_SIZE
        else:
            continue
        out[str(aid)] = (float(x), float(y), float(yaw), length, width)
    return out


def _scene(pred: Predictions, truth, actors_now) -> _Scene:
    sc = _Scene(poses=_actor_poses(pred, actors_now))
    if sc.poses:
        sc.points.append(np.array([p[:2] for p in sc.poses.values()]))
    pos = np.asarray(pred.positions, float)
    if pos.ndim == 3 and pos.size:
        sc.points.append(pos.reshape(-1, 2))
    for tid, path in (truth or {}).items():
        if str(tid) in sc.poses:
            p = np.asarray(path, float).reshape(-1, 2)
            sc.points.append(p[np.isfinite(p).all(axis=1)])
    return sc


def view_box(points: Sequence[np.ndarray], map_data: Optional[MapData] = None,
             margin: float = MARGIN, min_extent: float = MIN_EXTENT) -> Tuple[float, float, float, float]:
    """Square (xmin, xmax, ymin, ymax) around ``points`` (+ ``margin``, >= ``min_extent`` across);
    the map's bounds when there are no points."""
    pts = [np.asarray(p, float).reshape(-1, 2) for p in points if len(p)]
    pts = [p[np.isfinite(p).all(axis=1)] for p in pts]
    pts = [p for p in pts if len(p)]
    if pts:
        allp = np.concatenate(pts)
        lo, hi = allp.min(axis=0) - margin, allp.max(axis=0) + margin
    elif map_data is not None and (map_data.lanes or map_data.elements):
        b = map_data.bounds()
        lo, hi = np.array(b[:2]), np.array(b[2:])
    else:
        lo, hi = np.zeros(2), np.zeros(2)
    c = (lo + hi) / 2
    half = max(float((hi - lo).max()) / 2, min_extent / 2)
    return (c[0] - half, c[0] + half, c[1] - half, c[1] + half)


def _draw_map(ax, m: MapData) -> None:
    from matplotlib.patches import Polygon  # heavy (see .backend)

    for r in m.turn_regions:
        ax.add_patch(Polygon(np.asarray(r.polygon, float), closed=True, facecolor="0.93", edgecolor="none", zorder=0))
    for lane in m.lanes:
        kerb = "0.55" if lane.allows_vehicles else "0.8"
        for line, marker in ((lane.left_boundary, lane.left_is_marker), (lane.right_boundary, lane.right_is_marker)):
            ax.plot(*np.asarray(line, float).T, color="0.35" if marker else kerb, lw=0.7 if marker else 0.9,
                    ls=(0, (4, 3)) if marker else "-", zorder=1)
        ax.plot(*np.asarray(lane.centerline, float).T, color="0.8", lw=0.5, ls=":", zorder=1)


def _box(x: float, y: float, yaw: float, length: float, width: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    corners = np.array([[length / 2, width / 2], [length / 2, -width / 2], [-length / 2, -width / 2],
                        [-length / 2, width / 2]])
    return corners @ np.array([[c, s], [-s, c]]) + np.array([x, y])


def _draw_dynamic(ax, m: MapData, pred: Predictions, truth, sc: _Scene) -> List[object]:
    """Draw one cycle's actors, paths, arrows and elements; returns the artists (to remove later)."""
    from matplotlib.patches import FancyArrowPatch, Polygon  # heavy (see .backend)

    arts: List[object] = []
    pos = np.asarray(pred.positions, float)
    for tid, path in (truth or {}).items():
        tid = str(tid)
        if tid not in sc.poses:
            continue
        p = np.asarray(path, float).reshape(-1, 2)
        p = np.vstack([np.array(sc.poses[tid][:2])[None], p])
        arts += ax.plot(p[:, 0], p[:, 1], color=TRUE_COLOUR, lw=1.6, alpha=0.85, zorder=3)
    for a, aid in enumerate(pred.actor_ids):
        pose = sc.poses.get(str(aid))
        if pose is None:
            continue
        if pos.ndim == 3 and pos.shape[1]:
            p = np.vstack([np.array(pose[:2])[None], pos[a]])
            arts += ax.plot(p[:, 0], p[:, 1], color=PRED_COLOUR, lw=1.6, ls="--", zorder=4)
            arts += ax.plot(pos[a, :, 0], pos[a, :, 1], ".", color=PRED_COLOUR, ms=2.5, zorder=4)
            if pred.mode_positions is not None or aid in pred.path_sets:  # the other paths, by confidence
                paths, conf = pred.paths_of(a)
                for k in range(1, len(conf)):
                    q = np.vstack([np.array(pose[:2])[None], np.asarray(paths[k], float)])
                    arts += ax.plot(q[:, 0], q[:, 1], color=PRED_COLOUR, lw=1.0, ls="--",
                                    alpha=float(path_alpha(conf[k])), zorder=4)
        arts.append(ax.add_patch(Polygon(_box(*pose), closed=True, facecolor="0.25", edgecolor="k", lw=0.6,
                                         alpha=0.9, zorder=5)))
        arts.append(ax.text(pose[0], pose[1] + max(pose[4], 1.8) * 0.9 + 0.6, str(aid), fontsize=6.5, ha="center",
                            va="bottom", zorder=8, clip_on=True))
    labels = pred.edge_labels
    drawn = {(s, d) for e, (s, d) in enumerate(zip(pred.edge_src, pred.edge_dst))
             if int(labels[e]) != Interaction.IGNORING}
    shown = [e for e, (src, dst) in enumerate(zip(pred.edge_src, pred.edge_dst))
             if int(labels[e]) != Interaction.IGNORING and src in sc.poses and dst in sc.poses
             and not src.startswith(ELEMENT_PREFIX) and not dst.startswith(ELEMENT_PREFIX)]
    if len(shown) > 40:  # many arrows (e.g. an untrained model): one light, straight quiver
        a = np.array([sc.poses[pred.edge_src[e]][:2] for e in shown])
        b = np.array([sc.poses[pred.edge_dst[e]][:2] for e in shown])
        colours = [EDGE_COLOURS[Interaction(int(labels[e]))] for e in shown]
        arts.append(ax.quiver(a[:, 0], a[:, 1], b[:, 0] - a[:, 0], b[:, 1] - a[:, 1], color=colours, angles="xy",
                              scale_units="xy", scale=1.0, width=0.0015, headwidth=6, headlength=8, alpha=0.45,
                              zorder=6))
        shown = []
    for e in shown:
        src, dst = pred.edge_src[e], pred.edge_dst[e]
        label = Interaction(int(labels[e]))
        rad = 0.2 if (dst, src) in drawn else 0.0
        arts.append(ax.add_patch(FancyArrowPatch(sc.poses[src][:2], sc.poses[dst][:2], arrowstyle="-|>",
                                                 mutation_scale=10, color=EDGE_COLOURS[label], lw=1.3, alpha=0.9,
                                                 shrinkA=4, shrinkB=4, connectionstyle=f"arc3,rad={rad}",
                                                 zorder=6)))
    states = {int(l): (LightState(int(s)), bool(inf))
              for l, s, inf in zip(pred.light_ids, pred.light_states, pred.light_inferred)}
    for el in m.elements:
        x, y = (float(v) for v in el.position[:2])
        if el.kind == ElementKind.STOP_SIGN:
            arts += ax.plot(x, y, marker="8", color="firebrick", ms=9, mec="white", mew=0.8, zorder=7)
        elif el.kind == ElementKind.YIELD_SIGN:
            arts += ax.plot(x, y, marker="v", color="white", ms=8, mec="red", mew=1.2, zorder=7)
        elif int(el.id) in states:
            state, inferred = states[int(el.id)]
            colour = LIGHT_COLOURS[state]
            if inferred:
                arts += ax.plot(x, y, "o", ms=9, mfc="white", mec=colour, mew=2.2, zorder=7)
                arts.append(ax.text(x, y, "?", fontsize=6.5, ha="center", va="center", zorder=8, weight="bold",
                                    clip_on=True))
            else:
                arts += ax.plot(x, y, "o", ms=8, color=colour, mec="k", mew=0.5, zorder=7)
        else:
            arts += ax.plot(x, y, "o", ms=3.5, color="0.7", zorder=7)
    return arts


def _legend(ax, m: Optional[MapData] = None) -> None:
    from matplotlib.lines import Line2D  # heavy (see .backend)

    h = [Line2D([], [], color=PRED_COLOUR, ls="--", lw=1.6, label="predicted path (most likely)"),
         Line2D([], [], color=PRED_COLOUR, ls="--", lw=1.0, alpha=0.4, label="other paths (opacity = confidence)"),
         Line2D([], [], color=TRUE_COLOUR, lw=1.6, label="true future"),
         Line2D([], [], color=EDGE_COLOURS[Interaction.GOING], lw=1.3, marker=">", label="i -> j GOING (i first)"),
         Line2D([], [], color=EDGE_COLOURS[Interaction.YIELDING], lw=1.3, marker=">",
                label="i -> j YIELDING (i yields)"),
         Line2D([], [], ls="", marker="o", ms=8, color="limegreen", mec="k", mew=0.5, label="light (input state)"),
         Line2D([], [], ls="", marker="o", ms=8, mfc="white", mec="red", mew=2.0, label="light inferred (hidden)")]
    kinds = {e.kind for e in m.elements} if m is not None else set()
    if ElementKind.STOP_SIGN in kinds:
        h.append(Line2D([], [], ls="", marker="8", ms=8, color="firebrick", mec="white", mew=0.8, label="stop sign"))
    if ElementKind.YIELD_SIGN in kinds:
        h.append(Line2D([], [], ls="", marker="v", ms=8, color="white", mec="red", mew=1.2, label="yield sign"))
    ax.legend(handles=h, loc="upper right", fontsize=6.5, framealpha=0.85)


def _figure(size_px: Tuple[int, int], dpi: int):
    fig = pyplot().figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    ax = fig.add_axes([0.06, 0.05, 0.92, 0.88])
    ax.set_aspect("equal", adjustable="box")
    ax.tick_params(labelsize=7)
    return fig, ax


def _title(pred: Predictions, title: str, time_origin: Optional[float] = None) -> str:
    labels = pred.edge_labels
    n_int = int(sum(1 for e, (s, d) in enumerate(zip(pred.edge_src, pred.edge_dst))
                    if int(labels[e]) != Interaction.IGNORING and not s.startswith(ELEMENT_PREFIX)
                    and not d.startswith(ELEMENT_PREFIX)))
    when = f"t = {pred.stamp - time_origin:.1f} s" if time_origin is not None else f"stamp {pred.stamp:.2f} s"
    sub = (f"{when}: {len(pred.actor_ids)} actors, {n_int} GOING/YIELDING edges, "
           f"{len(pred.light_ids)} lights ({int(sum(pred.light_inferred))} inferred)")
    return f"{title}\n{sub}" if title else sub


def render_predictions_png(map_data: MapData, predictions: Predictions, out_png: str,
                           truth: Optional[Dict[str, np.ndarray]] = None,
                           actors_now: Optional[Dict[str, tuple]] = None, title: str = "",
                           size_px: Tuple[int, int] = (900, 900), dpi: int = 100,
                           time_origin: Optional[float] = None) -> str:
    """Draw one cycle (see the module docstring) into ``out_png`` (``size_px`` pixels); -> out_png.

    ``time_origin``: the subtitle shows ``t = stamp - time_origin`` (else the raw stamp).
    """
    plt = pyplot()
    fig, ax = _figure(size_px, dpi)
    try:
        sc = _scene(predictions, truth, actors_now)
        _draw_map(ax, map_data)
        _draw_dynamic(ax, map_data, predictions, truth, sc)
        x0, x1, y0, y1 = view_box(sc.points, map_data)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_xlabel("x (m)", fontsize=7)
        ax.set_ylabel("y (m)", fontsize=7)
        _legend(ax, map_data)
        ax.set_title(_title(predictions, title, time_origin), fontsize=8)
        fig.savefig(out_png, dpi=dpi)
    finally:
        plt.close(fig)
    return out_png


def pillow_available() -> bool:
    try:
        import PIL.Image  # noqa: F401  (the check itself: Pillow is optional)
    except ImportError:
        return False
    return True


def render_replay_gif(frames: Sequence[RenderFrame], out_gif: str, fps: float = 2.0, *, map_data: MapData,
                      size_px: Tuple[int, int] = (640, 640), dpi: int = 80) -> bool:
    """Animated GIF of ``frames`` (``RenderFrame``; drawn like ``render_predictions_png``) on one
    fixed view (the union of the frames' views) and the one ``map_data``.  Returns False, writing
    nothing, when Pillow is missing or there are no frames."""
    if fps <= 0:
        raise ValueError(f"render_replay_gif: fps must be > 0, got {fps}")
    if not frames or not pillow_available():
        return False
    from PIL import Image  # optional dependency (pillow_available)

    plt = pyplot()

    scenes = [_scene(f.predictions, f.truth, f.actors_now) for f in frames]
    x0, x1, y0, y1 = view_box([p for sc in scenes for p in sc.points], map_data)
    fig, ax = _figure(size_px, dpi)
    images = []
    try:
        _draw_map(ax, map_data)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        _legend(ax, map_data)
        ax.set_title(" \n ", fontsize=8)
        fig.canvas.draw()  # the static part once; each frame restores it and draws its own artists
        background = fig.canvas.copy_from_bbox(fig.bbox)
        for f, sc in zip(frames, scenes):
            fig.canvas.restore_region(background)
            arts = _draw_dynamic(ax, map_data, f.predictions, f.truth, sc)
            ax.set_title(_title(f.predictions, f.title, f.time_origin), fontsize=8)
            for a in sorted(arts, key=lambda a: a.get_zorder()):
                ax.draw_artist(a)
            fig.draw_artist(ax.title)
            rgba = np.asarray(fig.canvas.buffer_rgba())
            images.append(Image.fromarray(rgba[..., :3].copy()).quantize(colors=128))
            for a in arts:
                a.remove()
    finally:
        plt.close(fig)
    images[0].save(out_gif, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
    return True

