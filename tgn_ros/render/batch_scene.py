"""One scene of a dataset ``GraphBatch`` with a model's outputs (``tgn evaluate``'s ``scene_*.png``).

Drawn in the map frame: lane boundaries, every actor's true future (blue) and predicted path
(orange dashed) -- both turned from the actor's node frame into the map frame
(``tgn_ros.geometry.node_to_map_points``) --, its current position and id, red arrows for the
predicted YIELDING actor pairs (from the one who yields to the one who goes) and the traffic
elements as dots coloured by node type; a 180 m square around the actors.
"""
from __future__ import annotations

import os
from typing import Mapping, Optional

import numpy as np

from ..geometry import node_to_map_points
from ..scene.map_format import load_map
from .backend import pyplot

_ELEMENT_COLOURS = {1: "darkred", 2: "orange", 3: "red", 4: "green", 5: "gold", 6: "k"}  # by node type


def render_batch_scene(batch, out: Mapping[str, np.ndarray], map_path: Optional[str], png: str, title: str) -> None:
    """Draw the scene of ``batch`` holding its first labelled GOING / YIELDING edge (else scene
    0) into ``png``.

    ``out``: the model's outputs on ``batch`` as arrays -- ``traj`` (N, T, >=2) node frame,
    optional ``edge_probs`` (E, 3) and ``edge_labels`` (E,) (the model's decisions; default the
    argmax of ``edge_probs``); ``map_path``: map file for the lanes (None or missing: none).
    """
    plt = pyplot()
    scene = int(batch.node_scene[batch.edge_index[0, np.flatnonzero(batch.edge_labels > 0)[0]
                                                  if (batch.edge_labels > 0).any() else 0]]) \
        if batch.num_edges else 0
    rows = np.flatnonzero(batch.node_scene == scene)
    fig, ax = plt.subplots(figsize=(7, 7))
    if map_path and os.path.isfile(map_path):
        m = load_map(map_path)
        for lane in m.lanes:
            ax.plot(*lane.left_boundary.T, color="0.85", lw=0.5)
            ax.plot(*lane.right_boundary.T, color="0.85", lw=0.5)
    poses = batch.node_poses.astype(np.float64)
    act = rows[batch.is_actor[rows]]
    pred = node_to_map_points(out["traj"][act, :, :2].astype(np.float64), poses[act, :2], poses[act, 2])
    gt = node_to_map_points(batch.future[act, :, :2].astype(np.float64), poses[act, :2], poses[act, 2])
    for k, r in enumerate(act):
        mk = batch.future_mask[r]
        ax.plot(gt[k, mk, 0], gt[k, mk, 1], color="tab:blue", lw=1.2, alpha=0.8)
        ax.plot(pred[k, :, 0], pred[k, :, 1], color="tab:orange", lw=1.2, ls="--")
        ax.plot(*poses[r, :2], "s", color="k", ms=4)
        ax.text(*poses[r, :2], batch.node_ids[r], fontsize=6, clip_on=True)
    if "edge_probs" in out and batch.num_edges:
        in_scene = np.isin(batch.edge_index[0], act) & np.isin(batch.edge_index[1], act)
        labels = out["edge_labels"] if "edge_labels" in out else np.argmax(out["edge_probs"], axis=1)
        for e in np.flatnonzero(in_scene & (labels > 0)):
            i, j = batch.edge_index[:, e]
            if labels[e] == 2:  # i yields to j: arrow from the yielder to who goes
                ax.annotate("", xy=poses[j, :2], xytext=poses[i, :2],
                            arrowprops=dict(arrowstyle="->", color="tab:red", lw=1.0))
    for r in rows[~batch.is_actor[rows]]:
        t = int(np.argmax(batch.node_types[r]))
        ax.plot(*poses[r, :2], "o", color=_ELEMENT_COLOURS.get(t, "k"), ms=5)
    c = poses[act, :2].mean(0) if len(act) else np.zeros(2)
    ax.set_xlim(c[0] - 90, c[0] + 90)
    ax.set_ylim(c[1] - 90, c[1] + 90)
    ax.set_aspect("equal")
    ax.set_title(title + "\ntrue (blue) vs predicted (orange dashed); red arrow: predicted 'yields to'", fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
