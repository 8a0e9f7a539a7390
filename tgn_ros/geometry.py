"""Frame transforms.  Node frame: origin at the node, y-axis along its heading, x to its right.

For a node with heading ``h`` (rad, from the map x-axis) the node-frame axes in map coordinates
are ``y_hat = (cos h, sin h)`` and ``x_hat = (sin h, -cos h)``.

Scene origins: map coordinates are float64 everywhere up to the model; the model takes float32,
which at UTM scale (x about 4.5e6 m) resolves only 0.5 m.  ``local_origin`` picks a float64
origin per scene and the model gets ``map position - origin`` (``GraphBatch.to_tensors``); the
model only uses differences of node positions within a scene, so its outputs do not depend on
the origin.  A scene whose coordinates all lie within ``LOCAL_RANGE`` of zero (float32 resolves
1 mm or better there) keeps the origin (0, 0): its tensors are exactly the plain float32 casts.
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np

LOCAL_RANGE = 8192.0  # m; float32 spacing at 8192 m is 2**-10 m (about 1 mm)


def wrap_angle(a) -> np.ndarray:
    """Angles (any shape, rad) wrapped into [-pi, pi)."""
    return (np.asarray(a, float) + np.pi) % (2 * np.pi) - np.pi


def arc_lengths(poly: np.ndarray) -> np.ndarray:
    """(P, 2) polyline -> (P,) cumulative arc length from its first point."""
    p = np.asarray(poly, float)
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])


def node_rotation(heading: np.ndarray) -> np.ndarray:
    """Rotation taking node-frame vectors to map-frame vectors.

    heading: (...,) -> (..., 2, 2) with columns [x_hat, y_hat]; ``v_map = R @ v_node``.
    """
    c, s = np.cos(heading), np.sin(heading)
    r = np.empty(np.shape(heading) + (2, 2))
    r[..., 0, 0] = s
    r[..., 1, 0] = -c
    r[..., 0, 1] = c
    r[..., 1, 1] = s
    return r


def map_to_node_points(points: np.ndarray, origin: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """points (N, ..., 2) map frame -> node frame of N nodes (origin (N, 2), heading (N,))."""
    r = node_rotation(heading)  # (N, 2, 2)
    d = points - origin.reshape((origin.shape[0],) + (1,) * (points.ndim - 2) + (2,))
    # v_node = R^T v_map
    return np.einsum("nji,n...j->n...i", r, d)


def map_to_node_vectors(vectors: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """vectors (N, ..., 2) map frame -> node frame (rotation only)."""
    r = node_rotation(heading)
    return np.einsum("nji,n...j->n...i", r, vectors)


def node_to_map_points(points: np.ndarray, origin: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """points (N, ..., 2) in node frames -> map frame."""
    r = node_rotation(heading)
    out = np.einsum("nij,n...j->n...i", r, points)
    return out + origin.reshape((origin.shape[0],) + (1,) * (points.ndim - 2) + (2,))


def node_to_map_vectors(vectors: np.ndarray, heading: np.ndarray) -> np.ndarray:
    r = node_rotation(heading)
    return np.einsum("nij,n...j->n...i", r, vectors)


def motion_headings(vectors: np.ndarray, min_norm: float,
                    initial_yaw: Optional[Sequence[float]] = None) -> np.ndarray:
    """The heading rule of every output and metric: vectors (A, T, 2) (velocities or
    displacements, map frame) -> (A, T) headings in radians.

    A step whose vector is at least ``min_norm`` long takes its direction (``arctan2``); a
    shorter (or non-finite) one keeps the previous step's heading; steps before the first long
    vector take ``initial_yaw`` (A,) (e.g. the current yaw) where it is finite, else the first long
    vector's direction, else 0.  ValueError for a bad shape or fewer ``initial_yaw`` values than A.
    """
    vec = np.asarray(vectors, dtype=np.float64)
    if vec.ndim != 3 or vec.shape[2] != 2:
        raise ValueError(f"vectors must be (A, T, 2), got {vec.shape}")
    a, t = vec.shape[:2]
    if a == 0 or t == 0:
        return np.zeros((a, t))
    long_enough = np.hypot(vec[..., 0], vec[..., 1]) >= min_norm  # NaN compares False
    raw = np.arctan2(vec[..., 1], vec[..., 0])
    steps = np.broadcast_to(np.arange(t), (a, t))
    last = np.maximum.accumulate(np.where(long_enough, steps, -1), axis=1)  # (A, T) last long step so far
    rows = np.arange(a)
    first = np.argmax(long_enough, axis=1)  # first long step (0 when none; masked below)
    init = np.where(long_enough.any(axis=1), raw[rows, first], 0.0)
    if initial_yaw is not None:
        given = np.asarray(initial_yaw, dtype=np.float64).reshape(-1)
        if given.shape[0] < a:
            raise ValueError(f"initial_yaw has {given.shape[0]} values for {a} actors")
        given = given[:a]
        init = np.where(np.isfinite(given), given, init)
    return np.where(last >= 0, raw[rows[:, None], np.maximum(last, 0)], init[:, None])


def local_origin(points: np.ndarray) -> np.ndarray:
    """points (K, 2) map frame -> (2,) float64 origin of their scene (module docstring).

    (0, 0) when there are no finite points or every finite coordinate lies within
    ``LOCAL_RANGE`` of zero; else the centre of their bounding box rounded to whole metres.
    """
    p = np.asarray(points, np.float64).reshape(-1, 2)
    p = p[np.isfinite(p).all(axis=1)]
    if not len(p) or float(np.abs(p).max()) <= LOCAL_RANGE:
        return np.zeros(2)
    return np.round(0.5 * (p.min(axis=0) + p.max(axis=0)))


def scene_origins(points: np.ndarray, node_scene: np.ndarray, num_scenes: int,
                  anchor: Optional[np.ndarray] = None) -> np.ndarray:
    """``local_origin`` per scene: points (N, 2), node_scene (N,) scene index, -> (S, 2) float64.

    ``anchor`` (N,) bool: only those rows choose the origin (the graph builder and the dataset
    pass the actor rows, which every non-empty scene has); default all rows.
    """
    p = np.asarray(points, np.float64).reshape(-1, 2)
    scene = np.asarray(node_scene, np.int64).reshape(-1)
    use = np.ones(len(p), bool) if anchor is None else np.asarray(anchor, bool).reshape(-1)
    out = np.zeros((int(num_scenes), 2))
    if not len(p):
        return out
    if float(np.abs(np.where(np.isfinite(p), p, 0.0)).max()) <= LOCAL_RANGE:
        return out  # the common case: no scene needs an origin
    for s in np.unique(scene[use]).tolist():
        out[s] = local_origin(p[use & (scene == s)])
    return out


def local_points(points: np.ndarray, anchor: Optional[np.ndarray] = None) -> np.ndarray:
    """points (K, 2) of one scene -> (K, 2) float32 offsets from ``local_origin`` of the
    ``anchor`` rows (default all): what the model sees of them."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    origin = local_origin(p if anchor is None else p[np.asarray(anchor, bool)])
    return (p - origin).astype(np.float32)
