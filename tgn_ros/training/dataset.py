"""Training samples built from recorded bags through the node's own pipeline, and their loader.

``build_scenario_samples`` replays one bag's decoded inputs through ``ScenePipeline`` (the exact
code the node runs) and, at every ``stride`` seconds, stores the ``GraphBatch`` plus labels:

* ``future`` (N, 12, 4) / ``future_mask`` (N, 12): true future (position, velocity) of every
  actor in its node frame, from the same bag's later object observations (interpolated at
  t + k*dt; masked where the track does not exist within ``tracking.recording.LABEL_TOLERANCE``
  of that time).
  Element rows: zeros, mask True (elements are trained to stay still).
* ``edge_labels`` (E,): autolabelled actor->actor interactions (``tgn_ros.interactions.autolabel``), -1 on
  element edges and where the autolabeler cannot decide.  ``labels`` = "v1" (default) labels the
  current + 6 s horizon; "v2" (``label_interactions_v2``) the current state + ``LOOKAHEAD`` (12 s)
  where the recording has the tracks, with the actors' current yaws.
* ``light_labels`` (N,): true light state (ground-truth topic) of light nodes, -1 elsewhere;
  ``light_hidden`` marks lights that were UNKNOWN in the input.

Samples are stored per scenario in one shard (``tgn_ros.training.dataset_shards``), so building is
resumable scenario by scenario and the dataset is rebuilt bit-for-bit from the same bags.
``GraphDataset`` loads the shards of a split for a PyTorch DataLoader
(``collate_fn=tgn_ros.scene.graph_batch.collate``).
"""
from __future__ import annotations

import fnmatch
import hashlib
import json
import os
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np

from ..config import GraphSpec, PipelineConfig
from ..geometry import local_points, map_to_node_points, map_to_node_vectors
from ..interactions.autolabel import LABEL_VERSIONS, label_interactions
from ..interactions.autolabel_v2 import LOOKAHEAD, label_interactions_v2
from ..pipeline import ScenePipeline
from ..scene.edge_limits import edge_keep, has_actor_edge_limits
from ..scene.graph_batch import GraphBatch
from ..tracking.recording import ScenarioRecord, interpolate_track, true_light_states_at
from ..types import LightState, NodeType
from .dataset_shards import read_shard, unpack_sample

# ----------------------------------------------------------------------------- labels
def attach_labels(batch: GraphBatch, record: ScenarioRecord, config: PipelineConfig,
                  labels: str = "v1") -> GraphBatch:
    """Fill the label fields of a one-scene ``batch`` built at ``batch.scene_stamps[0]``;
    ``labels``: interaction autolabeler version (``tgn_ros.interactions.autolabel.LABEL_VERSIONS``)."""
    if labels not in LABEL_VERSIONS:
        raise ValueError(f"labels must be one of {LABEL_VERSIONS}, got {labels!r}")
    h = config.history
    stamp = float(batch.scene_stamps[0])
    n, e = batch.num_nodes, batch.num_edges
    times = stamp + h.dt * np.arange(1, h.horizon + 1)
    fut_map = np.zeros((n, h.horizon, 2))
    vel_map = np.zeros((n, h.horizon, 2))
    mask = np.zeros((n, h.horizon), bool)
    cur = np.zeros((n, 2))
    for row in np.flatnonzero(batch.is_actor):
        tid = batch.node_ids[row]
        if tid not in record.tracks:
            continue
        st, xy = record.tracks[tid]
        fut_map[row], vel_map[row], mask[row] = interpolate_track(st, xy, times)
        cur[row] = batch.node_poses[row, :2]
    poses = batch.node_poses.astype(np.float64)
    fut_node = map_to_node_points(fut_map, poses[:, :2], poses[:, 2]) if n else fut_map
    vel_node = map_to_node_vectors(vel_map, poses[:, 2]) if n else vel_map
    future = np.concatenate([fut_node, vel_node], axis=-1).astype(np.float32)
    future[~mask] = 0.0
    elem = ~batch.is_actor
    future[elem] = 0.0
    mask[elem] = True
    batch.future = future
    batch.future_mask = mask

    edge_labels = np.full((e,), -1, np.int64)
    if e:
        src, dst = batch.edge_index
        aa = batch.is_actor[src] & batch.is_actor[dst]
        if aa.any():
            # autolabel over the actor rows: current position followed by the 12 future ones
            actors = np.flatnonzero(batch.is_actor)
            remap = -np.ones(n, np.int64)
            remap[actors] = np.arange(len(actors))
            paths = np.concatenate([cur[actors, None, :], fut_map[actors]], axis=1)
            pmask = np.concatenate([np.ones((len(actors), 1), bool), mask[actors]], axis=1)
            sizes = batch.actor_sizes[actors] if batch.actor_sizes is not None else np.tile([4.5, 1.8], (len(actors), 1))
            pairs = np.stack([remap[src[aa]], remap[dst[aa]]])
            if labels == "v1":
                edge_labels[aa] = label_interactions(paths, pmask, sizes, pairs, dt=h.dt)
            else:  # v2: the look-ahead window where the recording has the tracks
                la, la_mask = lookahead_paths(batch, record, actors, h.dt)
                edge_labels[aa] = label_interactions_v2(la, la_mask, sizes, pairs, dt=h.dt,
                                                        headings=batch.node_poses[actors, 2].astype(np.float64),
                                                        horizon=h.horizon * h.dt)
    batch.edge_labels = edge_labels

    light_labels = np.full((n,), -1, np.int64)
    hidden = np.zeros((n,), bool)
    truth = true_light_states_at(record.true_lights, stamp)
    types = np.argmax(batch.node_types, axis=1)
    for row in np.flatnonzero(elem):
        t = types[row]
        if t in (NodeType.RED_LIGHT, NodeType.GREEN_LIGHT, NodeType.YELLOW_LIGHT, NodeType.UNKNOWN_LIGHT):
            s = truth.get(int(batch.element_ids[row]), LightState.UNKNOWN)
            if s != LightState.UNKNOWN:
                light_labels[row] = int(s)
            hidden[row] = t == NodeType.UNKNOWN_LIGHT
    batch.light_labels = light_labels
    batch.light_hidden = hidden
    return batch


# ----------------------------------------------------------------------------- building
def sample_stamps(record: ScenarioRecord, config: PipelineConfig, stride: float) -> np.ndarray:
    """Sample times: from a full history after the first input until a full horizon before the end."""
    t0, t1 = record.span
    h = config.history
    start = t0 + (h.history - 1) * h.dt
    stop = t1 - h.horizon * h.dt
    if stop < start:
        return np.zeros((0,))
    k = np.arange(0, int(np.floor((stop - start) / stride + 1e-9)) + 1)
    return start + k * stride


def lookahead_paths(batch: GraphBatch, record: ScenarioRecord, actors: np.ndarray, dt: float,
                    lookahead: float = LOOKAHEAD) -> Tuple[np.ndarray, np.ndarray]:
    """Autolabel v2 input: (A, 1 + L, 2) map-frame positions of the graph rows ``actors`` (A,) at
    the batch stamp + k * dt, k = 0..L (L = lookahead / dt; index 0 = the current node pose), and
    the (A, 1 + L) mask of the steps the recording has."""
    stamp = float(batch.scene_stamps[0])
    steps = int(round(lookahead / dt))
    times = stamp + dt * np.arange(1, steps + 1)
    pos = np.zeros((len(actors), 1 + steps, 2))
    mask = np.zeros((len(actors), 1 + steps), bool)
    pos[:, 0] = batch.node_poses[actors, :2]
    mask[:, 0] = True
    for k, row in enumerate(actors):
        tid = batch.node_ids[row]
        if tid in record.tracks:
            st, xy = record.tracks[tid]
            pos[k, 1:], _, mask[k, 1:] = interpolate_track(st, xy, times)
    return pos, mask


def build_scenario_samples(record: ScenarioRecord, config: PipelineConfig, stride: float = 0.5,
                           ego_filter: bool = True, labels: str = "v1") -> Iterator[GraphBatch]:
    """Replay ``record`` through a fresh ``ScenePipeline`` and yield labelled one-scene batches
    (``labels``: interaction autolabeler version, ``attach_labels``)."""
    ego = str(record.info.get("ego_track_id")) if ego_filter and record.info.get("ego_track_id") is not None else None
    pipe = ScenePipeline(record.map_data, config, fixed_frame=record.map_data.frame_id or "map", ego_id=ego)
    for t in record.replay(pipe, sample_stamps(record, config, stride)):
        batch, _ = pipe.build(t)
        if not batch.is_actor.any():
            continue
        yield attach_labels(batch, record, config, labels)


def manifest_hash(manifest: Dict[str, object]) -> str:
    """Stable hash of a dataset manifest (goes into exported models)."""
    return hashlib.sha256(json.dumps(manifest, sort_keys=True).encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------- loading
def parse_repeat(text: str) -> List[Tuple[str, int]]:
    """``"GLOB=K[;GLOB=K]"`` -> [(GLOB, K)]: the scenes of scenarios whose name matches GLOB
    (fnmatch) are drawn K times per epoch (K >= 1); ValueError naming a bad item."""
    out = []
    for item in (t.strip() for t in str(text).split(";")):
        if not item:
            continue
        glob_, sep, k = item.rpartition("=")
        try:
            times = int(k)
        except ValueError:
            times = 0
        if not sep or not glob_ or times < 1:
            raise ValueError(f"repeat {item!r}: expected GLOB=K with an integer K >= 1")
        out.append((glob_, times))
    return out


def first_match(name: str, rules: Sequence[Tuple[str, object]], default):
    """The value of the first (fnmatch glob, value) rule whose glob matches ``name``, else
    ``default``: how many times a scenario's scenes are drawn (``parse_repeat``), a bag's stride
    (``tgn build-dataset --stride-for``)."""
    for glob_, value in rules:
        if fnmatch.fnmatch(name, glob_):
            return value
    return default


class GraphDataset:
    """Labelled samples of one split of a built dataset, for ``torch.utils.data.DataLoader``.

    All shards of the split are loaded into memory (bit-packed rasters keep this small);
    ``dataset[i]`` is a one-scene ``GraphBatch``.  Use ``collate_fn=graph_batch.collate``.
    """

    def __init__(self, root: str, split: str, max_samples: Optional[int] = None,
                 graph: Optional[GraphSpec] = None, repeat: Sequence[Tuple[str, int]] = ()):
        path = os.path.join(root, "manifest.json")
        if not os.path.isfile(path):
            raise FileNotFoundError(f"dataset {root!r}: no manifest.json (run `tgn build-dataset` first)")
        with open(path) as f:
            self.manifest = json.load(f)
        self.root = root
        self.edge_limits = self._edge_limits(graph)
        self.split = split
        self.samples: List[Dict[str, object]] = []
        self.scene_names: List[str] = []
        for entry in self.manifest["scenarios"]:
            if entry.get("split") != split or not entry.get("shard"):
                continue
            doc = read_shard(os.path.join(root, entry["shard"]))
            times = int(first_match(str(entry["name"]), repeat, 1))
            self.samples.extend(list(doc["samples"]) * times)
            self.scene_names.extend([entry["name"]] * (len(doc["samples"]) * times))
            if max_samples is not None and len(self.samples) >= max_samples:
                self.samples = self.samples[:max_samples]
                self.scene_names = self.scene_names[:max_samples]
                break

    def _edge_limits(self, graph: Optional[GraphSpec]) -> Optional[Tuple[float, int]]:
        """(radius, k) to apply to the stored all-pairs graphs, or None (use them as built).

        ``graph``: the GraphSpec a model is trained / evaluated with.  Only its actor-edge limits
        matter here; a dataset built with limits can serve only those same limits (removed
        edges cannot be restored).
        """
        if graph is None:
            return None
        built = PipelineConfig.from_dict(self.manifest["params"]["pipeline_config"]).graph
        want = (float(graph.actor_edge_radius), int(graph.max_actor_neighbors))
        have = (float(built.actor_edge_radius), int(built.max_actor_neighbors))
        if want == have:
            return None
        if has_actor_edge_limits(*have):
            raise ValueError(f"dataset {self.root!r}: built with actor edge limits "
                             f"(radius, k) = {have}; cannot serve {want} (rebuild it without limits)")
        return want

    def _keep(self, s: Dict[str, object]) -> Optional[np.ndarray]:
        if self.edge_limits is None:
            return None
        poses = np.asarray(s["node_poses"])[:, :2]
        is_actor = np.asarray(s["is_actor"], bool)
        # the float32 positions the graph builder restricts edges on (offsets from the scene origin)
        return edge_keep(s["edge_index"], local_points(poses, anchor=is_actor), int(np.sum(is_actor)),
                         *self.edge_limits)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> GraphBatch:
        b = unpack_sample(self.samples[i], self.scene_names[i])
        keep = self._keep(self.samples[i])
        if keep is not None:
            dropped = b.edge_labels[~keep]
            # labels of the pairs the limits removed (3,): evaluation counts them as predicted IGNORING
            b.meta["dropped_edge_labels"] = np.bincount(dropped[dropped >= 0], minlength=3)[:3]
            b.edge_index = b.edge_index[:, keep]
            b.edge_labels = b.edge_labels[keep]
        return b

    def label_counts(self) -> Dict[str, np.ndarray]:
        """Counts of interaction labels (3,) and known light labels (3,) over the split."""
        inter = np.zeros(3, np.int64)
        light = np.zeros(3, np.int64)
        for s in self.samples:
            el = s["edge_labels"]
            keep = self._keep(s)
            if keep is not None:
                el = el[keep]
            inter += np.bincount(el[el >= 0].astype(np.int64), minlength=3)[:3]
            ll = s["light_labels"]
            light += np.bincount(ll[ll >= 0].astype(np.int64), minlength=3)[:3]
        return {"interactions": inter, "lights": light}
