"""Interactions read off the predicted paths: the ``predicted_paths`` decision rule of
``tgn_ros.interactions.interaction_decision``.

Every actor's path is its current position followed by its predicted positions (the model's
horizon, T steps of dt); the interaction autolabeler v2 (``tgn_ros.interactions.autolabel_v2.
label_interactions_v2``, the rules and parameters the v2 training labels use, with the actors'
current yaws and sizes) labels each actor -> actor edge on these paths: i GOING / j YIELDING when
the predicted paths cross with i arriving first inside the gap window, or j is predicted to wait
before i's path while i passes; IGNORING otherwise.  The pairs the rules leave unlabelled (arrival
gaps in the ambiguous band, ties, both actors waiting for each other, self-edges) are IGNORING,
and so are edges with a traffic-element endpoint.  The labels of the two directions of a pair are
each other's converse by construction (the rules decide per unordered pair).

The published labels therefore say what the published paths imply: an arrow from i to j means
that the paths the node predicts have i pass the conflict point first and j give way.

Shapes: K actors, T predicted steps, E edges.  No ROS or torch imports.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..types import Interaction
from .autolabel_v2 import label_interactions_v2

DEFAULT_SIZE = (4.5, 1.8)  # (length, width) m of an actor without a usable size
_IGN = int(Interaction.IGNORING)


class PathInputs(NamedTuple):
    """What the ``predicted_paths`` rule reads besides the edges.

    * ``src_rows`` / ``dst_rows`` (E,) int64: each edge's endpoints as rows of the arrays below,
      -1 for a traffic element
    * ``current`` (K, 3) float64 map-frame x, y, yaw of every actor now
    * ``positions`` (K, T, 2) float64 predicted map-frame positions at now + (k + 1) * dt
    * ``sizes`` (K, 2) (length, width) m, or None (``DEFAULT_SIZE`` for every actor)
    * ``dt`` (s) between predicted steps
    """

    src_rows: np.ndarray
    dst_rows: np.ndarray
    current: np.ndarray
    positions: np.ndarray
    sizes: object
    dt: float


def path_interactions(inputs: PathInputs) -> np.ndarray:
    """(E,) int64 ``Interaction`` per edge (module docstring)."""
    src = np.asarray(inputs.src_rows, np.int64).reshape(-1)
    dst = np.asarray(inputs.dst_rows, np.int64).reshape(-1)
    if src.shape != dst.shape:
        raise ValueError(f"path_interactions: {len(src)} sources and {len(dst)} destinations")
    out = np.full(src.shape, _IGN, np.int64)
    cur = np.asarray(inputs.current, np.float64).reshape(-1, 3)
    pos = np.asarray(inputs.positions, np.float64)
    k_n = cur.shape[0]
    if pos.ndim != 3 or pos.shape[0] != k_n or pos.shape[2] != 2:
        raise ValueError(f"path_interactions: positions must be ({k_n}, T, 2), got {pos.shape}")
    actor_edge = (src >= 0) & (dst >= 0) & (src < k_n) & (dst < k_n)
    if not actor_edge.any() or pos.shape[1] == 0:
        return out
    if inputs.sizes is None:
        sizes = np.tile(DEFAULT_SIZE, (k_n, 1)).astype(np.float64)
    else:
        sizes = np.asarray(inputs.sizes, np.float64).reshape(k_n, 2)
        usable = np.isfinite(sizes) & (sizes > 0)
        sizes = np.where(usable, sizes, np.asarray(DEFAULT_SIZE, np.float64)[None, :])
    paths = np.concatenate([cur[:, None, :2], pos], axis=1)  # (K, 1 + T, 2)
    mask = np.all(np.isfinite(paths), axis=2)
    yaw = cur[:, 2]
    edges = np.stack([src[actor_edge], dst[actor_edge]])
    labels = label_interactions_v2(np.where(mask[:, :, None], paths, 0.0), mask, sizes, edges,
                                   dt=float(inputs.dt), headings=yaw if np.isfinite(yaw).all() else None,
                                   horizon=pos.shape[1] * float(inputs.dt))
    out[actor_edge] = np.where(labels >= 0, labels, _IGN)
    return out
