"""Pictures of the dataset report (``tgn_ros.training.dataset_report``): one labelled sample with its
rasters, and example actor pairs of the v1 / v2 label comparison."""
from __future__ import annotations

import os
from typing import Dict

import numpy as np

from ..config import MAP_CHANNELS
from ..scene.graph_batch import GraphBatch
from ..scene.map_format import load_map
from .backend import pyplot

_NAMES = {-1: "unlabelled", 0: "IGNORING", 1: "GOING", 2: "YIELDING"}


def _colour_raster(r: np.ndarray) -> np.ndarray:
    """(C, H, W) uint8 -> (H, W, 3) float composite, one colour per map channel."""
    colours = np.array([[0.6, 0.6, 0.6], [1.0, 0.6, 0.0], [0.0, 0.6, 1.0], [0.3, 0.3, 0.3],
                        [1.0, 1.0, 0.0], [1.0, 0.0, 1.0], [0.0, 0.9, 0.3]] + [[1, 0, 0]] * 8)
    img = np.zeros(r.shape[1:] + (3,))
    for c in range(r.shape[0]):
        m = r[c] > 0
        img[m] = colours[min(c, len(colours) - 1)]
    return img


def render_dataset_sample(b: GraphBatch, map_path: str, out_png: str, title: str = "") -> None:
    """A labelled one-scene dataset sample (``tgn_ros.training.dataset_shards.unpack_sample``) into ``out_png``: the scene
    (lanes of ``map_path`` when it exists, true futures, GOING / YIELDING edges, elements) and
    the rasters of two actors (labelled ones first)."""
    plt = pyplot()
    m = load_map(map_path) if map_path and os.path.isfile(map_path) else None
    fig = plt.figure(figsize=(15, 6))
    ax = fig.add_subplot(1, 3, 1)
    actors = np.flatnonzero(b.is_actor)
    labelled = b.edge_index[:, b.edge_labels > 0].ravel() if b.num_edges else np.zeros(0, np.int64)
    focus = labelled if len(labelled) else actors
    centre = b.node_poses[focus, :2].mean(0) if len(focus) else np.zeros(2)
    if m is not None:
        for lane in m.lanes:
            ax.plot(*lane.left_boundary.T, color="0.8", lw=0.5)
            ax.plot(*lane.right_boundary.T, color="0.8", lw=0.5)
            ax.plot(*lane.centerline.T, color="0.9", lw=0.4, ls=":")
    cols = {0: "0.75", 1: "tab:green", 2: "tab:red"}
    if b.num_edges:
        for (i, j), lab in zip(b.edge_index.T, b.edge_labels):
            if lab <= 0:
                continue
            p, q = b.node_poses[i, :2], b.node_poses[j, :2]
            ax.annotate("", xy=q, xytext=p, arrowprops=dict(arrowstyle="->", color=cols[int(lab)], lw=1.2))
    for row in range(b.num_nodes):
        x, y, h = b.node_poses[row]
        if b.is_actor[row]:
            fut = b.future[row]
            mask = b.future_mask[row]
            # node frame -> map: x right, y forward
            fx = x + fut[:, 0] * np.sin(h) + fut[:, 1] * np.cos(h)
            fy = y - fut[:, 0] * np.cos(h) + fut[:, 1] * np.sin(h)
            ax.plot(fx[mask], fy[mask], color="tab:blue", lw=0.8, alpha=0.7)
            ax.plot(x, y, "s", color="tab:blue", ms=4)
            ax.text(x, y, b.node_ids[row], fontsize=6, clip_on=True)
        else:
            t = int(np.argmax(b.node_types[row]))
            ax.plot(x, y, "o", color={1: "darkred", 2: "orange", 3: "red", 4: "green", 5: "gold", 6: "k"}.get(t, "k"), ms=5)
    ax.set_xlim(centre[0] - 80, centre[0] + 80)
    ax.set_ylim(centre[1] - 80, centre[1] + 80)
    ax.set_aspect("equal")
    ax.set_title(title or "scene: true futures (blue), GOING (green) / YIELDING (red) edges", fontsize=9)
    shown = [r for r in dict.fromkeys(labelled.tolist()) if b.is_actor[r]][:2] or list(actors[:2])
    for k, row in enumerate(shown):
        a2 = fig.add_subplot(1, 3, 2 + k)
        a2.imshow(_colour_raster(b.rasters[row]))
        a2.set_title(f"raster of actor {b.node_ids[row]} (up = heading)", fontsize=9)
        a2.axis("off")
    fig.text(0.01, 0.01, "channels: " + ", ".join(MAP_CHANNELS), fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)


def render_label_examples(examples: Dict[str, tuple], png: str) -> None:
    """One panel per kind of ``examples`` (in its order) into ``png``: kind -> (map_data, pos
    (2, T, 2), mask (2, T), v1 label, v2 label, gap (s), where) of one actor pair; both paths,
    the current positions (dots) and the positions at 6 s (crosses)."""
    plt = pyplot()
    kinds = list(examples)
    cols = 3
    rows = (len(kinds) + cols - 1) // cols
    fig, axs = plt.subplots(rows, cols, figsize=(5 * cols, 5 * rows), squeeze=False)
    for ax in axs.ravel():
        ax.set_axis_off()
    for ax, kind in zip(axs.ravel(), kinds):
        map_data, pos, mask, l1, l2, gap, where = examples[kind]
        ax.set_axis_on()
        pts = pos[mask]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre = 0.5 * (lo + hi)
        half = 0.5 * float(np.max(hi - lo)) + 10.0
        for lane in map_data.lanes:
            for bnd in (lane.left_boundary, lane.right_boundary):
                if np.min(np.max(np.abs(bnd - centre), axis=1)) < 1.5 * half:
                    ax.plot(*bnd.T, color="0.85", lw=0.5)
        for k, colour in ((0, "tab:blue"), (1, "tab:orange")):
            p = pos[k, mask[k]]
            ax.plot(*p.T, color=colour, lw=1.5)
            ax.plot(*pos[k, 0], "o", color=colour, ms=6)
            if mask[k, 12]:
                ax.plot(*pos[k, 12], "x", color=colour, ms=7)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_aspect("equal")
        gap_text = f", gap {gap:.1f} s" if np.isfinite(gap) else ""
        ax.set_title(f"{kind}\n{where}\nblue towards orange: v1 {_NAMES[l1]}, v2 {_NAMES[l2]}{gap_text}", fontsize=7)
    fig.tight_layout()
    fig.savefig(png, dpi=90)
    plt.close(fig)
