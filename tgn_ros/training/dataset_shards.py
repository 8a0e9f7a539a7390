"""Storage of training samples: one shard per scenario.

A shard is a pickle of ``{"format": SHARD_FORMAT, "meta": {...}, "samples": [...]}``, each sample
a compact dict of one labelled one-scene ``GraphBatch`` (``pack_sample``; rasters are bit-packed
since they hold only 0/255, map-frame poses stay float64) that ``unpack_sample`` turns back into
the same batch.  ``read_shard`` unpickles with a restricted unpickler that resolves only the
numpy names an array needs (``ndarray``, ``dtype`` and their reconstructors), so a crafted shard
cannot run code (a plain ``pickle.load`` would call any function it names); shards written
before keep loading.
"""
from __future__ import annotations

import os
import pickle
from typing import Dict, List

import numpy as np

from ..scene.graph_batch import GraphBatch
from ..types import NUM_NODE_TYPES

SHARD_FORMAT = 1


def pack_sample(b: GraphBatch) -> Dict[str, object]:
    """Compact, exact storage of a one-scene labelled batch (rasters bit-packed)."""
    r = b.rasters
    return {
        "node_type": np.argmax(b.node_types, axis=1).astype(np.uint8) if b.num_nodes else np.zeros((0,), np.uint8),
        "node_poses": b.node_poses.astype(np.float64),  # map frame: float32 would round UTM-scale x by 0.5 m
        "past_states": b.past_states.astype(np.float32),
        "raster_shape": tuple(r.shape),
        "rasters": np.packbits(r > 0, axis=None),
        "edge_index": b.edge_index.astype(np.int32),
        "is_actor": b.is_actor.astype(bool),
        "node_ids": list(b.node_ids),
        "element_ids": b.element_ids.astype(np.int32),
        "stamp": float(b.scene_stamps[0]),
        "actor_sizes": (b.actor_sizes if b.actor_sizes is not None else np.zeros((b.num_nodes, 2))).astype(np.float32),
        "future": b.future.astype(np.float32),
        "future_mask": b.future_mask.astype(bool),
        "edge_labels": b.edge_labels.astype(np.int8),
        "light_labels": b.light_labels.astype(np.int8),
        "light_hidden": b.light_hidden.astype(bool),
    }


def unpack_sample(s: Dict[str, object], scene: str = "") -> GraphBatch:
    """Inverse of ``pack_sample``."""
    shape = tuple(s["raster_shape"])
    count = int(np.prod(shape))
    rasters = (np.unpackbits(s["rasters"], count=count).reshape(shape) * np.uint8(255)).astype(np.uint8)
    n = len(s["node_ids"])
    types = np.zeros((n, NUM_NODE_TYPES), np.float32)
    types[np.arange(n), s["node_type"]] = 1.0
    return GraphBatch(
        node_types=types, node_poses=s["node_poses"], past_states=s["past_states"], rasters=rasters,
        edge_index=s["edge_index"].astype(np.int64), node_scene=np.zeros((n,), np.int64),
        is_actor=s["is_actor"], node_ids=list(s["node_ids"]), element_ids=s["element_ids"].astype(np.int64),
        scene_stamps=np.array([s["stamp"]]), scene_sizes=np.array([n], np.int64),
        actor_sizes=s["actor_sizes"], future=s["future"], future_mask=s["future_mask"],
        edge_labels=s["edge_labels"].astype(np.int64), light_labels=s["light_labels"].astype(np.int64),
        light_hidden=s["light_hidden"], meta={"scene": scene})


def write_shard(path: str, samples: List[Dict[str, object]], meta: Dict[str, object]) -> None:
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        pickle.dump({"format": SHARD_FORMAT, "meta": meta, "samples": samples}, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, path)


# the only globals a shard of numpy arrays, lists, dicts, tuples, strings and numbers refers to
# (numpy 1.x names its core ``numpy.core``, 2.x ``numpy._core``)
_SHARD_GLOBALS = frozenset({
    ("numpy", "dtype"), ("numpy", "ndarray"),
    ("numpy._core.numeric", "_frombuffer"), ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "scalar"), ("numpy.core.multiarray", "scalar"),
})


class _ShardUnpickler(pickle.Unpickler):
    """Unpickler resolving only ``_SHARD_GLOBALS`` (the Python docs' "restricting globals")."""

    def find_class(self, module: str, name: str):
        if (module, name) not in _SHARD_GLOBALS:
            raise pickle.UnpicklingError(f"refers to {module}.{name}, which a dataset shard never holds "
                                         "(only numpy arrays are allowed)")
        return super().find_class(module, name)


def read_shard(path: str) -> Dict[str, object]:
    """Load a shard written by ``write_shard``; ``ValueError`` naming the file when it is unreadable,
    of another format, or refers to anything but numpy arrays (never executed)."""
    try:
        with open(path, "rb") as f:
            doc = _ShardUnpickler(f).load()
    except Exception as exc:  # noqa: BLE001 - any unpickling failure is a corrupt shard
        raise ValueError(f"dataset shard {path!r} is unreadable: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != SHARD_FORMAT:
        raise ValueError(f"dataset shard {path!r}: unknown format")
    return doc
