"""Training-time augmentations of labelled ``GraphBatch`` es that make simulated scenes look like
real input (``tgn train --element-drop-prob --state-noise-pos --state-noise-vel --state-drop-prob``).

* ``drop_elements``: every traffic element of a scene is removed with probability ``prob`` (the
  nodes, their edges and labels), as in a real map without regulatory elements or with lights
  the map does not model; the actors then have to be predicted from their motion and the map
  raster alone (a car standing at an unmapped signal must not be sent off).
* ``jitter_states``: tracker noise on the actors' observed past: each observed state's position
  gets Gaussian noise (standard deviation drawn per scene, uniform in [0, ``pos_sigma``]) and its
  velocity independent noise up to ``vel_sigma``.  The noise of the current position moves the
  node frame's origin, so past states and the future labels are shifted by its negative and the
  node pose by its map-frame equivalent: the model learns the true future from noisy input.
* ``drop_states``: each observed past state (not the current one) is marked unobserved with
  probability ``prob`` (zeros, mask 0, as the history buffer reports a gap).

Each takes a ``numpy.random.Generator`` and changes the batch in place (``drop_elements`` returns
a new batch); elements are never jittered.
"""
from __future__ import annotations

import numpy as np

from ..geometry import node_to_map_vectors
from ..scene.graph_batch import GraphBatch

_NODE_ARRAYS = ("node_types", "node_poses", "past_states", "rasters", "node_scene", "is_actor", "element_ids",
                "actor_sizes", "future", "future_mask", "light_labels", "light_hidden")


def select_nodes(batch: GraphBatch, keep: np.ndarray) -> GraphBatch:
    """The batch restricted to the nodes with ``keep`` (N,) True; edges between kept nodes stay
    (renumbered), with their labels; scene sizes follow.  Scenes keep their indices."""
    keep = np.asarray(keep, bool)
    remap = -np.ones(batch.num_nodes, np.int64)
    remap[keep] = np.arange(int(keep.sum()))
    src, dst = batch.edge_index
    ek = keep[src] & keep[dst] if batch.num_edges else np.zeros(0, bool)
    out = GraphBatch(**{f: getattr(batch, f) for f in ("node_types", "node_poses", "past_states", "rasters",
                                                        "edge_index", "node_scene", "is_actor", "node_ids",
                                                        "element_ids", "scene_stamps", "scene_sizes")})
    for name in _NODE_ARRAYS:
        v = getattr(batch, name)
        setattr(out, name, None if v is None else v[keep])
    out.node_ids = [i for i, k in zip(batch.node_ids, keep) if k]
    out.edge_index = np.stack([remap[src[ek]], remap[dst[ek]]]) if batch.num_edges else batch.edge_index
    out.edge_labels = None if batch.edge_labels is None else batch.edge_labels[ek]
    out.scene_sizes = np.bincount(out.node_scene, minlength=batch.num_scenes).astype(np.int64)
    out.meta = dict(batch.meta)
    return out


def drop_elements(batch: GraphBatch, rng: np.random.Generator, prob: float) -> GraphBatch:
    """Remove all elements of each scene with probability ``prob`` (module docstring)."""
    if prob <= 0 or batch.num_nodes == 0:
        return batch
    gone = rng.random(batch.num_scenes) < prob
    keep = batch.is_actor | ~gone[batch.node_scene]
    return batch if keep.all() else select_nodes(batch, keep)


def jitter_states(batch: GraphBatch, rng: np.random.Generator, pos_sigma: float, vel_sigma: float) -> None:
    """Tracker noise on observed actor states (module docstring); past_states (N, T, 6)."""
    if (pos_sigma <= 0 and vel_sigma <= 0) or batch.num_nodes == 0:
        return
    ps = batch.past_states.astype(np.float32, copy=True)
    n, t = ps.shape[:2]
    actor = batch.is_actor
    obs = (ps[..., 4] > 0.5) & actor[:, None]                      # (N, T)
    sp = rng.uniform(0.0, pos_sigma, batch.num_scenes)[batch.node_scene] if pos_sigma > 0 else np.zeros(n)
    sv = rng.uniform(0.0, vel_sigma, batch.num_scenes)[batch.node_scene] if vel_sigma > 0 else np.zeros(n)
    npos = rng.standard_normal((n, t, 2)) * sp[:, None, None]
    nvel = rng.standard_normal((n, t, 2)) * sv[:, None, None]
    npos[~obs] = 0.0
    nvel[~obs] = 0.0
    shift = np.where(actor[:, None], npos[:, -1], 0.0)             # noise of the current position (N, 2)
    ps[..., 0:2] += np.where(obs[..., None], npos - shift[:, None], 0.0)
    ps[..., 2:4] += nvel
    batch.past_states = ps
    if batch.future is not None:
        fut = batch.future.astype(np.float32, copy=True)
        fut[..., 0:2] -= np.where(actor[:, None, None], shift[:, None, :], 0.0)
        if batch.future_mask is not None:
            fut[~batch.future_mask] = 0.0
        batch.future = fut
    offset = node_to_map_vectors(shift, batch.node_poses[:, 2].astype(np.float64))  # (N, 2) map frame
    poses = np.array(batch.node_poses, copy=True)  # same dtype (float64 map coordinates stay exact)
    poses[:, 0:2] += offset
    batch.node_poses = poses


def drop_states(batch: GraphBatch, rng: np.random.Generator, prob: float) -> None:
    """Mark observed past actor states (not the current one) unobserved with probability ``prob``."""
    if prob <= 0 or batch.num_nodes == 0:
        return
    ps = batch.past_states.astype(np.float32, copy=True)
    n, t = ps.shape[:2]
    sel = (rng.random((n, t)) < prob) & batch.is_actor[:, None] & (ps[..., 4] > 0.5)
    sel[:, -1] = False
    ps[sel] = 0.0
    batch.past_states = ps
