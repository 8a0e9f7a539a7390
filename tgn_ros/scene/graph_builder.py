"""Graph builder: one ``SceneSnapshot`` + the map -> one-scene ``GraphBatch`` (paper 3.1, App. A).

Rules (thresholds from ``GraphSpec``):

* Actors: snapshot actors whose ``object_class`` (case-insensitive) is in
  ``GraphSpec.vehicle_classes`` (the history buffer has already removed parked vehicles).
  Dropped and counted in ``batch.meta["dropped"]``: non-finite current position / yaw
  (``nonfinite``), current state not observed (``no_current_state``), farther than
  ``ego_radius`` from the ego (``ego_radius``), over ``max_actors`` (``max_actors``).
  Objects of other classes are not actors (counted as ``meta["non_vehicles"]``).
* Ego filter: centred on the current position of ``snapshot.ego_id``; when the ego id is None or
  not among the actors there is NO distance filter (``meta["ego_found"]`` False).  The
  ``max_actors`` cap keeps the actors nearest to the ego (or, without an ego, to the centroid of
  the candidates); ties keep input order.  Kept actors stay in input order.
* Elements (graph nodes only when ``RasterSpec.elements_in_raster`` is False): an element is
  kept when some kept actor's current position is strictly closer than ``element_actor_radius``
  to the element position; its node type follows ``snapshot.light_states`` (missing key or an
  invalid value = UNKNOWN; entries with invalid values are counted as ``meta["bad_light_states"]``).
* Nodes: kept actors first (input order), then kept elements (map order).
  Pose: actor (x, y, current yaw); element (position, ``TrafficElement.heading``).
* Edges ``(2, E)``: first all ordered actor pairs i != j in row-major order (source-major:
  (0,1), (0,2), ..., (1,0), ...) -- only those passing ``GraphSpec.actor_edge_radius`` /
  ``max_actor_neighbors`` when set (``tgn_ros.scene.edge_limits``; default all pairs) --, then element -> actor for every connected pair (element-major),
  then actor -> element for the same pairs in the same order.
* ``past_states`` (N, T, 6): positions relative to the node's CURRENT pose and velocities
  rotated into the node frame (``tgn_ros.geometry``), mask twice; unobserved (padded) states
  and observed states with non-finite values are zeros with mask 0 (the latter counted as
  ``meta["nonfinite_states"]``).  Elements: zeros with mask 1.
* ``rasters`` from ``MapRasterizer.crop`` of the node poses (with the light states when the
  raster carries the elements).

Mapping to the snapshot: ``GraphBuilder.last_actor_index`` and ``batch.meta["actor_index"]``
hold an (A,) int64 array: graph row ``k`` (k < A, the actor rows) is snapshot actor row
``actor_index[k]``, so labels (futures) of ``snapshot.actors.select(actor_index)`` line up with
the first A graph rows.  ``graph_batch.collate`` does not merge ``meta``; keep the per-scene
indices when collating.  ``meta["timings"]`` has seconds for select, edges, states, raster, total.
"""
from __future__ import annotations

import time
from collections import Counter
from typing import Mapping, Optional

import numpy as np

from ..config import PipelineConfig
from ..geometry import local_points, map_to_node_points, map_to_node_vectors
from ..types import NUM_NODE_TYPES, LightState, NodeType, SceneSnapshot, element_node_type, ElementKind
from .edge_limits import actor_pairs, has_actor_edge_limits
from .graph_batch import GraphBatch
from .map_format import MapData
from .rasterizer import MapRasterizer


class GraphBuilder:
    """Builds one-scene GraphBatches for one map.  The map is rasterized once here.

    ``rasterizer``: pass a prebuilt ``MapRasterizer`` (same map and ``config.raster``) to share it.
    """

    def __init__(self, map_data: MapData, config: PipelineConfig,
                 rasterizer: Optional[MapRasterizer] = None) -> None:
        self.map = map_data
        self.config = config
        if rasterizer is not None and rasterizer.spec != config.raster:
            raise ValueError("GraphBuilder: the given rasterizer's RasterSpec differs from config.raster")
        self.rasterizer = rasterizer or MapRasterizer(map_data, config.raster)
        self._classes = frozenset(str(c).lower() for c in config.graph.vehicle_classes)
        els = map_data.elements
        self._el_ids = np.array([e.id for e in els], np.int64)
        self._el_kinds = [e.kind for e in els]
        self._el_pos = np.array([e.position for e in els], np.float64).reshape(-1, 2)
        self._el_heading = np.array([e.heading for e in els], np.float64)
        self.last_actor_index = np.zeros((0,), np.int64)

    # ------------------------------------------------------------------ helpers
    def _select_actors(self, snapshot: SceneSnapshot, dropped: Counter):
        """Indices (input order) of the snapshot actors that become graph nodes."""
        act = snapshot.actors
        gs = self.config.graph
        n = len(act)
        self._non_vehicles = 0
        if n == 0:
            return np.zeros((0,), np.int64), False
        cur = act.positions[:, -1]
        is_vehicle = np.array([str(c).lower() in self._classes for c in act.object_classes], bool)
        finite = np.isfinite(cur).all(axis=1) & np.isfinite(act.yaw)
        observed = act.mask[:, -1].astype(bool)
        dropped["nonfinite"] += int(np.sum(is_vehicle & ~finite))
        dropped["no_current_state"] += int(np.sum(is_vehicle & finite & ~observed))
        cand = np.nonzero(is_vehicle & finite & observed)[0]
        self._non_vehicles = int(n - np.sum(is_vehicle))
        ego_pos = None
        if snapshot.ego_id is not None:
            hits = [i for i, t in enumerate(act.track_ids) if t == snapshot.ego_id]
            if hits and finite[hits[0]] and observed[hits[0]]:
                ego_pos = cur[hits[0]]
        if ego_pos is not None and len(cand):
            d = np.hypot(*(cur[cand] - ego_pos).T)
            keep = d <= gs.ego_radius
            dropped["ego_radius"] += int(np.sum(~keep))
            cand = cand[keep]
        if len(cand) > gs.max_actors:
            centre = ego_pos if ego_pos is not None else cur[cand].mean(axis=0)
            d = np.hypot(*(cur[cand] - centre).T)
            nearest = np.argsort(d, kind="stable")[: gs.max_actors]
            dropped["max_actors"] += len(cand) - gs.max_actors
            cand = cand[np.sort(nearest)]
        return cand.astype(np.int64), ego_pos is not None

    @staticmethod
    def _light_state(states: Mapping[int, LightState], eid: int) -> LightState:
        try:
            return LightState(states.get(int(eid), LightState.UNKNOWN))
        except ValueError:
            return LightState.UNKNOWN

    @staticmethod
    def _count_bad_states(states: Mapping[int, LightState]) -> int:
        bad = 0
        for v in states.values():
            try:
                LightState(v)
            except ValueError:
                bad += 1
        return bad

    # ------------------------------------------------------------------ main
    def build(self, snapshot: SceneSnapshot) -> GraphBatch:
        """One scene -> GraphBatch (N nodes, E edges); see the module docstring for the rules."""
        t0 = time.perf_counter()
        spec = self.config
        T = spec.history.history
        act = snapshot.actors
        if len(act) and (act.positions.ndim != 3 or act.positions.shape[1] != T):
            raise ValueError(f"GraphBuilder: snapshot actors have history length "
                             f"{act.positions.shape[1:2]}, config.history.history is {T}")
        dropped: Counter = Counter()
        idx, ego_found = self._select_actors(snapshot, dropped)
        a = len(idx)
        cur = act.positions[idx, -1] if a else np.zeros((0, 2))
        yaw = act.yaw[idx] if a else np.zeros((0,))
        in_raster = spec.raster.elements_in_raster
        # element <-> actor connectivity (K elements x A actors), broadcast distances
        if not in_raster and a and len(self._el_pos):
            dist = np.hypot(self._el_pos[:, None, 0] - cur[None, :, 0], self._el_pos[:, None, 1] - cur[None, :, 1])
            conn = dist < spec.graph.element_actor_radius
            el_keep = np.nonzero(conn.any(axis=1))[0]
            conn = conn[el_keep]
        else:
            el_keep = np.zeros((0,), np.int64)
            conn = np.zeros((0, a), bool)
        k = len(el_keep)
        n = a + k
        t1 = time.perf_counter()

        # edges
        if a > 1:
            gs = spec.graph
            if has_actor_edge_limits(gs.actor_edge_radius, gs.max_actor_neighbors):
                # the positions the model sees (float32 from the scene's origin), as a dataset
                # restricted later computes them, so both keep the same edges
                src_aa, dst_aa = actor_pairs(local_points(cur), gs.actor_edge_radius, gs.max_actor_neighbors)
            else:
                src_aa, dst_aa = np.nonzero(~np.eye(a, dtype=bool))
        else:
            src_aa = dst_aa = np.zeros((0,), np.int64)
        ke, ka = np.nonzero(conn)
        edge_index = np.concatenate([
            np.stack([src_aa, dst_aa]), np.stack([a + ke, ka]), np.stack([ka, a + ke])], axis=1).astype(np.int64)
        t2 = time.perf_counter()

        # node types, poses, states
        node_types = np.zeros((n, NUM_NODE_TYPES), np.float32)
        node_types[:a, NodeType.VEHICLE] = 1.0
        for row, m in enumerate(el_keep.tolist()):
            kind = self._el_kinds[m]
            state = self._light_state(snapshot.light_states, self._el_ids[m]) \
                if kind == ElementKind.TRAFFIC_LIGHT else LightState.UNKNOWN
            node_types[a + row, element_node_type(kind, state)] = 1.0
        poses = np.zeros((n, 3), np.float64)
        poses[:a, :2], poses[:a, 2] = cur, yaw
        poses[a:, :2], poses[a:, 2] = self._el_pos[el_keep], self._el_heading[el_keep]

        past = np.zeros((n, T, 6), np.float32)
        nonfinite_states = 0
        if a:
            mask = act.mask[idx].astype(bool)
            pos_map, vel_map = act.positions[idx], act.velocities[idx]
            good = mask & np.isfinite(pos_map).all(axis=2) & np.isfinite(vel_map).all(axis=2)
            nonfinite_states = int(np.sum(mask & ~good))
            pos_map = np.where(good[..., None], pos_map, cur[:, None, :])
            vel_map = np.where(good[..., None], vel_map, 0.0)
            pos = map_to_node_points(pos_map, cur, yaw)
            vel = map_to_node_vectors(vel_map, yaw)
            past[:a, :, 0:2] = np.where(good[..., None], pos, 0.0)
            past[:a, :, 2:4] = np.where(good[..., None], vel, 0.0)
            past[:a, :, 4] = good
            past[:a, :, 5] = good
        past[a:, :, 4:6] = 1.0
        sizes = np.zeros((n, 2), np.float32)
        if a:
            sizes[:a] = act.sizes[idx]
        t3 = time.perf_counter()

        rasters = self.rasterizer.crop(poses, snapshot.light_states if in_raster else None)
        t4 = time.perf_counter()

        element_ids = np.full((n,), -1, np.int64)
        element_ids[a:] = self._el_ids[el_keep]
        node_ids = [act.track_ids[i] for i in idx] + [f"element:{int(e)}" for e in self._el_ids[el_keep]]
        is_actor = np.zeros((n,), bool)
        is_actor[:a] = True
        self.last_actor_index = idx
        batch = GraphBatch(
            node_types=node_types,
            node_poses=poses,
            past_states=past,
            rasters=rasters,
            edge_index=edge_index,
            node_scene=np.zeros((n,), np.int64),
            is_actor=is_actor,
            node_ids=node_ids,
            element_ids=element_ids,
            scene_stamps=np.array([snapshot.stamp], np.float64),
            scene_sizes=np.array([n], np.int64),
            actor_sizes=sizes,
        )
        t5 = time.perf_counter()
        batch.meta.update({
            "actor_index": idx,
            "ego_found": ego_found,
            "dropped": dict(dropped),
            "non_vehicles": self._non_vehicles,
            "bad_light_states": self._count_bad_states(snapshot.light_states),
            "nonfinite_states": nonfinite_states,
            "num_actors": a,
            "num_elements": k,
            "timings": {"select": t1 - t0, "edges": t2 - t1, "states": t3 - t2, "raster": t4 - t3,
                        "total": t5 - t0},
        })
        return batch
