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

from typing import NamedTuple, Optional, Tuple

import numpy as np

from ..types import Interaction
from .autolabel_v2 import label_interactions_v2

DEFAULT_SIZE = (4.5, 1.8)  # (length, width) m of an actor without a usable size
MIN_MODE_PAIR_PROB = 0.01  # mode pairs less likely than this are not labelled (``mode_interactions``)
_IGN, _GO, _YLD = int(Interaction.IGNORING), int(Interaction.GOING), int(Interaction.YIELDING)


class PathInputs(NamedTuple):
    """What the ``predicted_paths`` rule reads besides the edges.

    * ``src_rows`` / ``dst_rows`` (E,) int64: each edge's endpoints as rows of the arrays below,
      -1 for a traffic element
    * ``current`` (K, 3) float64 map-frame x, y, yaw of every actor now
    * ``positions`` (K, T, 2) float64 predicted map-frame positions at now + (k + 1) * dt
    * ``sizes`` (K, 2) (length, width) m, or None (``DEFAULT_SIZE`` for every actor)
    * ``dt`` (s) between predicted steps
    * ``mode_positions`` (K, M, T, 2) float64 every actor's M modes (most likely first, ``positions``
      the first; NaN where a mode is no path) and ``mode_probs`` (K, M) their probabilities, or
      None (a single-path model: ``positions`` is each actor's one mode); the ``predicted_modes``
      rule reads them (``mode_interactions``)
    """

    src_rows: np.ndarray
    dst_rows: np.ndarray
    current: np.ndarray
    positions: np.ndarray
    sizes: object
    dt: float
    mode_positions: Optional[np.ndarray] = None
    mode_probs: Optional[np.ndarray] = None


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


def mode_interactions(inputs: PathInputs, min_pair_prob: float = MIN_MODE_PAIR_PROB) -> Tuple[np.ndarray, np.ndarray]:
    """The mode-weighted probabilities (``p_going``, ``p_yielding``), each (E,) float64, that an
    edge's source goes before / yields to its destination, from every pair of the two actors' modes.

    The modes are ``inputs.mode_positions`` (K, M, T, 2) with ``inputs.mode_probs`` (K, M) (rows
    summing to 1; a mode of probability 0 is no path); without them each actor's one path
    ``inputs.positions`` is its only mode.  For an actor -> actor edge (i, j): the autolabeler v2 labels
    the pair on every mode pair (a, b) as ``path_interactions`` labels it on one path each, and

        p_going[e]    = sum over (a, b) of p_i(a) p_j(b) [i GOING j on (a, b)]
        p_yielding[e] = sum over (a, b) of p_i(a) p_j(b) [i YIELDING j on (a, b)]

    (unlabelled mode pairs count for neither; so do mode pairs of joint probability p_i(a) p_j(b)
    below ``min_pair_prob``, which bounds the cost: at most 1 / ``min_pair_prob`` pairs per edge
    are labelled, and what they leave out is below that probability each).  The reverse edge's
    two values are these swapped, so a decision made from them is consistent.  Edges with a traffic-element endpoint, self-edges
    and endpoints without finite modes: 0 and 0.
    """
    src = np.asarray(inputs.src_rows, np.int64).reshape(-1)
    dst = np.asarray(inputs.dst_rows, np.int64).reshape(-1)
    if src.shape != dst.shape:
        raise ValueError(f"mode_interactions: {len(src)} sources and {len(dst)} destinations")
    k_n = np.asarray(inputs.current).reshape(-1, 3).shape[0]
    if inputs.mode_positions is None:  # one path per actor: its only mode
        modes, probs = np.asarray(inputs.positions, np.float64)[:, None], np.ones((k_n, 1))
    else:
        modes = np.asarray(inputs.mode_positions, np.float64)
        probs = np.asarray(inputs.mode_probs, np.float64)
    if modes.ndim != 4 or modes.shape[0] != k_n or modes.shape[3] != 2 or probs.shape != modes.shape[:2]:
        raise ValueError(f"mode_interactions: modes must be ({k_n}, M, T, 2) with probabilities ({k_n}, M), "
                         f"got {modes.shape} and {probs.shape}")
    p_go, p_yld = np.zeros(src.shape), np.zeros(src.shape)
    m_n = modes.shape[1]
    weight = np.where(np.isfinite(probs) & (probs > 0) & np.isfinite(modes).all(axis=(2, 3)), probs, 0.0)
    edge = np.flatnonzero((src >= 0) & (dst >= 0) & (src < k_n) & (dst < k_n) & (src != dst))
    if not len(edge) or m_n == 0:
        return p_go, p_yld
    # every pair (a, b) of the endpoints' modes (mode a of actor k: row k * M + a)
    a_idx, b_idx = np.meshgrid(np.arange(m_n), np.arange(m_n), indexing="ij")
    a_idx, b_idx = a_idx.reshape(-1), b_idx.reshape(-1)
    e_rep = np.repeat(edge, m_n * m_n)
    a_rep, b_rep = np.tile(a_idx, len(edge)), np.tile(b_idx, len(edge))
    w = weight[src[e_rep], a_rep] * weight[dst[e_rep], b_rep]
    live = (w > 0) & (w >= min_pair_prob)
    e_rep, a_rep, b_rep, w = e_rep[live], a_rep[live], b_rep[live], w[live]
    if not len(e_rep):
        return p_go, p_yld
    # the modes the remaining pairs use become actors of their own; an edge becomes one edge per pair
    used, rows = np.unique(np.concatenate([src[e_rep] * m_n + a_rep, dst[e_rep] * m_n + b_rep]), return_inverse=True)
    rows = rows.reshape(2, -1)
    actor = used // m_n
    cur = np.asarray(inputs.current, np.float64).reshape(-1, 3)[actor]
    sizes = None if inputs.sizes is None else np.asarray(inputs.sizes, np.float64).reshape(k_n, 2)[actor]
    flat = PathInputs(rows[0], rows[1], cur, modes.reshape(k_n * m_n, modes.shape[2], 2)[used], sizes, inputs.dt)
    labels = path_interactions(flat)
    p_go += np.bincount(e_rep, weights=w * (labels == _GO), minlength=len(src))
    p_yld += np.bincount(e_rep, weights=w * (labels == _YLD), minlength=len(src))
    return p_go, p_yld
