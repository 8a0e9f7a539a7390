"""Actor -> actor edge limits: a distance cut-off and a nearest-neighbour cap (``GraphSpec``).

The paper connects all actor pairs (O(A^2) edges).  On whole-network SUMO scenes almost all of
those pairs are far apart and IGNORING, and the node's cost grows with the square of the actor
count, so two optional limits (0 = off, the paper's graph) keep an actor pair {i, j} (both
directions) only when

* ``actor_edge_radius`` > 0: their current positions are at most that far apart (m), and
* ``max_actor_neighbors`` = k > 0: j is among the k nearest other actors of i, or i among those
  of j (ties broken by row order).  At most 2 k A directed edges: linear in the actor count.

One function serves ``GraphBuilder`` (live graphs) and ``GraphDataset`` (restricting samples of a
dataset built with all pairs), so a model trained on restricted graphs sees the same edges at
run time.  Element <-> actor edges are never touched.
"""
from __future__ import annotations

import numpy as np


def has_actor_edge_limits(radius: float, max_neighbors: int) -> bool:
    return float(radius) > 0 or int(max_neighbors) > 0


def actor_pair_keep(src: np.ndarray, dst: np.ndarray, positions: np.ndarray,
                    radius: float, max_neighbors: int) -> np.ndarray:
    """(E,) bool: which actor -> actor edges ``src[e] -> dst[e]`` pass the limits.

    ``src``, ``dst`` (E,) int actor rows into ``positions`` (A, 2) (map frame, m).
    """
    src = np.asarray(src, np.int64)
    dst = np.asarray(dst, np.int64)
    keep = np.ones(src.shape, bool)
    if not len(src) or not has_actor_edge_limits(radius, max_neighbors):
        return keep
    p = np.asarray(positions, np.float64).reshape(-1, 2)
    if radius > 0:
        d = np.hypot(p[src, 0] - p[dst, 0], p[src, 1] - p[dst, 1])
        keep &= d <= radius
    k = int(max_neighbors)
    a = len(p)
    if k > 0 and a - 1 > k:
        dist = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
        np.fill_diagonal(dist, np.inf)
        order = np.argsort(dist, axis=1, kind="stable")[:, :k]   # (A, k): k nearest of each row
        near = np.zeros((a, a), bool)
        near[np.repeat(np.arange(a), k), order.ravel()] = True
        keep &= near[src, dst] | near[dst, src]
    return keep


def actor_pairs(positions: np.ndarray, radius: float, max_neighbors: int):
    """(src, dst) (P,) int64: the ordered actor pairs i != j of ``positions`` (A, 2) that pass the
    limits, in row-major order (source-major) -- the pairs of ``actor_pair_keep`` over all pairs,
    computed on one (A, A) distance matrix (the k nearest by partition, ties by row order)."""
    p = np.asarray(positions, np.float64).reshape(-1, 2)
    a = len(p)
    dist = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
    np.fill_diagonal(dist, np.inf)
    keep = ~np.eye(a, dtype=bool)
    if radius > 0:
        keep &= dist <= radius
    k = int(max_neighbors)
    if k > 0 and a - 1 > k:
        kth = np.partition(dist, k - 1, axis=1)[:, k - 1:k]            # (A, 1) k-th smallest distance
        closer = dist < kth
        tied = dist == kth
        room = k - closer.sum(axis=1, keepdims=True)                    # ties taken in column order
        near = closer | (tied & (np.cumsum(tied, axis=1) <= room))
        keep &= near | near.T
    src, dst = np.nonzero(keep)
    return src.astype(np.int64), dst.astype(np.int64)


def edge_keep(edge_index: np.ndarray, positions: np.ndarray, num_actors: int,
              radius: float, max_neighbors: int) -> np.ndarray:
    """(E,) bool over a whole graph's ``edge_index`` (2, E): actor -> actor edges filtered by
    ``actor_pair_keep``, every other edge kept.  Actors are rows ``< num_actors`` (the builder's
    order); ``positions`` (N, 2) or (A, 2)."""
    edge_index = np.asarray(edge_index)
    keep = np.ones(edge_index.shape[1], bool)
    if not edge_index.shape[1] or not has_actor_edge_limits(radius, max_neighbors):
        return keep
    src, dst = edge_index
    aa = (src < num_actors) & (dst < num_actors)
    if aa.any():
        pos = np.asarray(positions)[:num_actors, :2]
        keep[aa] = actor_pair_keep(src[aa], dst[aa], pos, radius, max_neighbors)
    return keep
