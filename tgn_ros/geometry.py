"""Frame transforms.  Node frame: origin at the node, y-axis along its heading, x to its right.

For a node with heading ``h`` (rad, from the map x-axis) the node-frame axes in map coordinates
are ``y_hat = (cos h, sin h)`` and ``x_hat = (sin h, -cos h)``.
"""
from __future__ import annotations

import numpy as np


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


def wrap_angle(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi
