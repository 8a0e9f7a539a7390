"""``tgn bench-graph``: time GraphBatch building for a busy scene at several raster resolutions.

Scene: ``builtin_scene.grid_map(2, 2)`` (4 light-controlled junctions, 16 lights, 240 m) with
``--vehicles`` (64) vehicles from ``random_snapshot`` (one per approach first, so all 16 lights
are connected) -> 80 nodes.  For every resolution: the one-off global rasterization (seconds,
canvas bytes, numpy peak memory from ``tracemalloc``), then ``--reps`` builds (after 3 warm-up
builds) with p50 / p95 of the whole build and of its raster part.  ``--big-grid N`` also times
the one-off rasterization of an N x N grid (about N * 120 m square) to show how it scales.
Deterministic from ``--seed``; single-threaded OpenCV unless ``--cv-threads`` says otherwise.
"""
from __future__ import annotations

import argparse
import time
import tracemalloc
from typing import List, Optional

import cv2

from ..config import PipelineConfig, RasterSpec
from ..scene.builtin_scene import grid_map, random_snapshot
from ..scene.graph_builder import GraphBuilder
from ..scene.rasterizer import MapRasterizer
from .latency_report import percentile


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tgn bench-graph", description=__doc__.splitlines()[0])
    p.add_argument("--reps", type=int, default=50)
    p.add_argument("--vehicles", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resolutions", type=float, nargs="+", default=[0.2, 0.5, 1.0])
    p.add_argument("--element-raster", action="store_true",
                   help="also time elements_in_raster mode (64 nodes, 13 channels)")
    p.add_argument("--big-grid", type=int, default=8, help="N for the one-off rasterization of an N x N grid (0: skip)")
    p.add_argument("--cv-threads", type=int, default=1, help="cv2.setNumThreads (0 = OpenCV default)")
    return p


def _pct(values, q) -> float:
    """``percentile`` of times in s, in ms."""
    return 1000.0 * percentile(values, q)


def _one_off(map_data, spec):
    tracemalloc.start()
    t0 = time.perf_counter()
    r = MapRasterizer(map_data, spec)
    dt = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return r, dt, peak


def main(argv: Optional[List[str]] = None) -> int:
    args = _parser().parse_args(argv)
    if args.cv_threads > 0:
        cv2.setNumThreads(args.cv_threads)
    gm = grid_map(2, 2)
    snap = random_snapshot(gm, args.vehicles, seed=args.seed)
    modes = [(res, False) for res in args.resolutions]
    if args.element_raster:
        modes += [(res, True) for res in args.resolutions]
    print(f"scene: map {gm.name} ({len(gm.lanes)} lanes, {len(gm.elements)} elements), "
          f"{len(snap.actors)} vehicles, {args.reps} reps, cv2 threads {cv2.getNumThreads()}")
    head = (f"{'m/px':>5} {'raster':>9} {'C':>3} {'nodes':>5} {'edges':>5} | {'global ms':>9} {'canvas MB':>9} "
            f"{'peak MB':>8} | {'build p50':>9} {'p95':>6} | {'raster p50':>10} {'p95':>6} | {'out MB':>6}")
    print(head)
    print("-" * len(head))
    for res, in_raster in modes:
        spec = RasterSpec(resolution=res, elements_in_raster=in_raster)
        r, dt, peak = _one_off(gm, spec)
        builder = GraphBuilder(gm, PipelineConfig(raster=spec), rasterizer=r)
        for _ in range(3):
            batch = builder.build(snap)
        totals, rasters = [], []
        for _ in range(args.reps):
            t = builder.build(snap).meta["timings"]
            totals.append(t["total"])
            rasters.append(t["raster"])
        label = f"{spec.height}x{spec.width}"
        print(f"{res:>5.2f} {label:>9} {spec.channels:>3} {batch.num_nodes:>5} {batch.num_edges:>5} | "
              f"{1000 * dt:>9.1f} {r.canvas_bytes / 1e6:>9.2f} {peak / 1e6:>8.2f} | "
              f"{_pct(totals, 50):>9.2f} {_pct(totals, 95):>6.2f} | {_pct(rasters, 50):>10.2f} {_pct(rasters, 95):>6.2f} | "
              f"{batch.rasters.nbytes / 1e6:>6.1f}")
    print("times in ms; 'global' = one-off map rasterization; 'peak' = numpy peak while rasterizing;"
          " 'out' = rasters of one build")
    if args.big_grid > 0:
        big = grid_map(args.big_grid, args.big_grid)
        xmin, ymin, xmax, ymax = big.bounds()
        print(f"\none-off rasterization of {big.name} ({len(big.lanes)} lanes, "
              f"{xmax - xmin:.0f} x {ymax - ymin:.0f} m):")
        for res in args.resolutions:
            r, dt, peak = _one_off(big, RasterSpec(resolution=res))
            print(f"  {res:.2f} m/px: {r.canvas_shape[1]}x{r.canvas_shape[0]} px, {1000 * dt:.0f} ms, "
                  f"canvas {r.canvas_bytes / 1e6:.1f} MB, peak {peak / 1e6:.1f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
