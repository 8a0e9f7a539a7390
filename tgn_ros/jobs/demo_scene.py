"""``tgn demo-scene``: build the built-in scene's GraphBatch, print a summary, save pictures.

Writes into ``--out`` (default ``work_data/demo_scene/``):

* ``map.png``: the global map raster (channels in colours, ``rasterizer.CHANNEL_COLOURS``) with
  the actors (boxes, ego in white), the graph's elements (discs: red / green / yellow / grey
  lights, magenta stop, orange yield) and the element->actor edges (thin lines);
* ``raster_<node>.png``: the node rasters of two nodes (the ego and a light), channels
  composited in colours, scaled x``--zoom``; the node sits at the cross.
"""
from __future__ import annotations

import argparse
import os
import time
from collections import Counter
from typing import List, Optional

import cv2
import numpy as np

from ..config import PipelineConfig, RasterSpec
from ..scene.builtin_scene import builtin_map, example_snapshot
from ..scene.graph_builder import GraphBuilder
from ..scene.rasterizer import composite, node_to_pixel
from ..types import NODE_TYPE_NAMES, NodeType

_NODE_COLOURS = {  # BGR
    NodeType.STOP_SIGN: (255, 0, 255), NodeType.YIELD_SIGN: (0, 140, 255), NodeType.RED_LIGHT: (0, 0, 255),
    NodeType.GREEN_LIGHT: (0, 220, 0), NodeType.YELLOW_LIGHT: (0, 230, 230), NodeType.UNKNOWN_LIGHT: (150, 150, 150),
}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tgn demo-scene", description=__doc__.splitlines()[0])
    p.add_argument("--out", default=os.path.join("work_data", "demo_scene"), help="output folder")
    p.add_argument("--resolution", type=float, default=RasterSpec().resolution, help="raster m/px")
    p.add_argument("--elements-in-raster", action="store_true",
                   help="draw traffic elements into 6 extra channels instead of graph nodes")
    p.add_argument("--stamp", type=float, default=0.0)
    p.add_argument("--zoom", type=int, default=2, help="scale factor of the node raster pictures")
    return p


def _map_picture(builder: GraphBuilder, batch, snapshot) -> np.ndarray:
    r = builder.rasterizer
    img = composite(np.stack([r.global_layer(c) for c in range(7)]))
    to_px = lambda xy: np.round(r.map_to_canvas(np.asarray(xy, float))).astype(np.int32)
    a = batch.meta["num_actors"]
    for s, d in batch.edge_index.T:
        if s >= a and d < a:  # element -> actor
            cv2.line(img, tuple(to_px(batch.node_poses[s, :2])), tuple(to_px(batch.node_poses[d, :2])),
                     (200, 200, 255), 1, cv2.LINE_AA)
    act = snapshot.actors
    for row, i in enumerate(batch.meta["actor_index"]):
        (length, width), h = act.sizes[i], act.yaw[i]
        fwd, left = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
        c = act.positions[i, -1]
        corners = [c + sx * fwd * length / 2 + sy * left * width / 2 for sx, sy in ((1, 1), (1, -1), (-1, -1), (-1, 1))]
        colour = (255, 255, 255) if act.track_ids[i] == snapshot.ego_id else (255, 120, 0)
        cv2.fillConvexPoly(img, to_px(corners), colour, cv2.LINE_AA)
        cv2.putText(img, act.track_ids[i], tuple(to_px(c + 3 * left)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)
    for row in range(a, batch.num_nodes):
        t = NodeType(int(np.argmax(batch.node_types[row])))
        cv2.circle(img, tuple(to_px(batch.node_poses[row, :2])), 6, _NODE_COLOURS[t], -1, cv2.LINE_AA)
        cv2.putText(img, batch.node_ids[row].split(":")[1], tuple(to_px(batch.node_poses[row, :2]) + [8, -8]),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.4, _NODE_COLOURS[t], 1, cv2.LINE_AA)
    return img


def _raster_picture(raster: np.ndarray, spec: RasterSpec, zoom: int) -> np.ndarray:
    img = composite(raster)
    img = cv2.resize(img, None, fx=zoom, fy=zoom, interpolation=cv2.INTER_NEAREST)
    c, r = (node_to_pixel(spec, [0.0, 0.0]) + 0.5) * zoom
    cv2.drawMarker(img, (int(c), int(r)), (255, 255, 255), cv2.MARKER_CROSS, 6 * zoom, 1)
    return img


def main(argv: Optional[List[str]] = None) -> int:
    args = _parser().parse_args(argv)
    cfg = PipelineConfig(raster=RasterSpec(resolution=args.resolution, elements_in_raster=args.elements_in_raster))
    t0 = time.perf_counter()
    m = builtin_map()
    snapshot = example_snapshot(args.stamp, history=cfg.history.history, dt=cfg.history.dt, map_data=m)
    t1 = time.perf_counter()
    builder = GraphBuilder(m, cfg)
    t2 = time.perf_counter()
    batch = builder.build(snapshot)
    batch.validate()
    builds = [builder.build(snapshot).meta["timings"] for _ in range(10)]

    spec, r = cfg.raster, builder.rasterizer
    print(f"map {m.name!r}: {len(m.lanes)} lanes, {len(m.turn_regions)} turn regions, "
          f"{len(m.elements)} elements, bounds {tuple(round(v, 1) for v in m.bounds())} m")
    print(f"scene at t={snapshot.stamp}: {len(snapshot.actors)} objects, ego {snapshot.ego_id!r}, "
          f"light states {{{', '.join(f'{k}: {v.name}' for k, v in snapshot.light_states.items())}}}")
    types = Counter(NODE_TYPE_NAMES[int(t)] for t in np.argmax(batch.node_types, axis=1)) if batch.num_nodes else {}
    print(f"nodes: {batch.num_nodes} = " + ", ".join(f"{n} {types[n]}" for n in NODE_TYPE_NAMES if types.get(n)))
    print(f"  ids: {batch.node_ids}")
    a = batch.meta["num_actors"]
    src, dst = batch.edge_index
    aa = int(np.sum((src < a) & (dst < a)))
    ea = int(np.sum((src >= a) & (dst < a)))
    print(f"edges: {batch.num_edges} = {aa} actor->actor + {ea} element->actor + "
          f"{batch.num_edges - aa - ea} actor->element")
    print(f"dropped: {batch.meta['dropped'] or 'none'}; non-vehicles ignored: {batch.meta['non_vehicles']}")
    print("shapes:")
    for name in ("node_types", "node_poses", "past_states", "rasters", "edge_index", "node_scene",
                 "is_actor", "element_ids", "actor_sizes", "scene_stamps", "scene_sizes"):
        arr = getattr(batch, name)
        print(f"  {name:<13} {str(tuple(arr.shape)):<20} {arr.dtype}")
    print(f"raster: {spec.height}x{spec.width} px at {spec.resolution} m/px, {spec.channels} channels; "
          f"global canvas {r.canvas_shape[1]}x{r.canvas_shape[0]} px, {r.canvas_bytes / 1e6:.1f} MB")
    med = {k: 1000 * float(np.median([b[k] for b in builds])) for k in builds[0]}
    print(f"timings: scene {1000 * (t1 - t0):.1f} ms, global rasterization (once) {1000 * r.build_seconds:.1f} ms, "
          f"builder init {1000 * (t2 - t1):.1f} ms")
    print("  build (median of 10): " + ", ".join(f"{k} {v:.2f} ms" for k, v in med.items()))

    os.makedirs(args.out, exist_ok=True)
    written = [os.path.join(args.out, "map.png")]
    cv2.imwrite(written[0], _map_picture(builder, batch, snapshot))
    picks = [0] + [i for i in range(a, batch.num_nodes) if batch.node_ids[i] == "element:2"][:1]
    if len(picks) < 2 and batch.num_nodes > 1:
        picks.append(batch.num_nodes - 1)
    for i in picks[:2]:
        path = os.path.join(args.out, f"raster_{batch.node_ids[i].replace(':', '_')}.png")
        cv2.imwrite(path, _raster_picture(batch.rasters[i], spec, args.zoom))
        written.append(path)
    print("wrote " + ", ".join(written))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
