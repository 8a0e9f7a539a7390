"""``tgn bench-node``: cycle latency of the prediction node, measured through the node's own code.

    tgn bench-node [--model M] [--vehicles 8,32,64,128] [--pedestrians 0] [--elements 16] [--cycles 60]
                   [--warmup 10] [--threads 2] [--jit node] [--replay-bag B | --no-replay]
                   [--backend auto|torchscript|onnx|both] [--out work_data/bench/bench_node.md]

For every vehicle count a fresh ``TgnNode`` runs in a ``SimTimeSession`` (private rclpy context,
discovery off, simulated time), with ``--model`` (default: the shipped ``tgn_ros/data/model.pt``;
when that does not exist a random-init ``tgn_fast`` at 1.0 m/px is exported into a temporary
folder, and the output says so) and a synthetic map file: ``builtin_scene.grid_map`` with at
least ``--elements`` traffic lights (4 per junction), saved with ``map_format.save_map``.

Scene (``tgn_ros.scene.grid_traffic.GridTraffic``, deterministic from ``--seed``): N vehicles drive
along the grid's lane centrelines, stop at red and yellow lights and leave at the dead ends (new
ids enter, so N stays constant); the input omits one light per junction (the south-bound
approach), which the model must infer; ``--pedestrians P`` adds P pedestrians walking on the sidewalks, which
the node predicts with the map-based predictor (``tgn_ros.predictor``).  Objects (MarkerArray, with DELETE markers for vehicles
that left) and lights are fed at ``--input-hz`` (10) as CDR bytes through the node's raw
subscription callbacks (what DDS hands the live node);
cycles run at every 0.5 s boundary of sim time (``/clock`` set by the session, then
``run_cycle``), exactly as ``tgn replay`` drives the node.  The first 2 s of input fill the history before any cycle.

Per cycle it records the stage times the node publishes on ``/diagnostics`` (``time.history``,
``time.graph``, ``time.inference``, ``time.postprocess``, ``time.encode``, ``time.publish``,
``time.total``) plus the raster part of ``graph`` (the graph builder's own timing, read from the
batch the node built), the node / edge counts, the time of the cycle's interaction labels computed
again outside the node (``node_measure.time_labels``: part of ``encode`` in the node) and the wall
time of feeding one objects message (size check, decode from the bytes, buffer; not part of the cycle).  The first ``--warmup`` cycles are reported separately
(first cycle, and the slowest of the rest), the next ``--cycles`` give p50 / p95.  RSS after each
size (``/proc/self/status`` VmRSS) and the peak (``getrusage`` ``ru_maxrss``) are reported.

Replay speed: ``tgn_ros.jobs.replay.replay`` (the function behind ``tgn replay``, in this process)
on the demo bag (``--replay-bag``; default ``tgn_ros/data/demo.mcap``, else
``work_data/sim_demo/test/demo.mcap``, else skipped) with the same model: bag duration / wall
time of the call (node start-up in the call included, interpreter start-up and imports not).

``--jit`` sets TorchScript executor options (process-wide) right after each node start-up, before
its first cycle, to compare the first-cycle and steady-state behaviour: ``node`` (what the node
sets: ``Predictor`` turns graph-executor optimisation off), ``profiling`` (optimisation on: torch's
default profiling executor), ``legacy`` (on, with ``torch._C._jit_set_profiling_executor(False)``),
``static0`` (on, with ``torch.jit.set_fusion_strategy([("STATIC", 0)])``).  The replay speed
measurement always runs with the node's own setting.
``--startup-warmup K`` runs K cycles on a throw-away scene right after the node is created (what a
start-up warm-up in the node would do) before the measured scene starts.  Like ``tgn_node``'s
``main()``, each size calls ``gc.freeze()`` after the node's start-up (``--no-gc-freeze`` to
measure without it; unfrozen again after the size), and the process raises glibc's malloc
thresholds first (``tgn_ros.ros.allocator``; ``--no-malloc-tuning`` to measure without).  ``--optimize-model`` (the node's model swapped for
``load_model(path, optimize=True)``; needs graph-executor optimisation, so it implies ``--jit
profiling`` unless another optimised mode is given) measures what that change would give.

``--backend`` (node parameter ``inference_backend``): ``auto`` (default, the node's default:
``tgn_ros.model.backend``, ONNX Runtime when an ONNX file of the same model lies beside
``--model``, as for the shipped one, else TorchScript), ``torchscript``, or ``onnx`` (ONNX Runtime
with the ``.onnx`` beside ``--model`` when there is one, else converted by ``tgn export --format
onnx`` into the temporary folder for this run); ``both`` runs every vehicle count twice,
TorchScript then ONNX Runtime, on the same scene (same seed, fresh node each), and adds a
side-by-side table of the inference and total times; the goals and the replay speed are then
those of the backend ``auto`` picks for ``--model``.

Goals (printed PASS / MISS beside the figures): 64 vehicles + 16 elements <= 50 ms p95 total,
the interaction labels at 64 vehicles <= 2 ms per cycle (p50),
cost about linear in nodes (log-log slope of p50 total vs nodes <= 1.25), replay >= 20x real
time, peak RSS <= 1.5 GB.

The measurements: ``tgn_ros.bench.node_measure``; the report: ``tgn_ros.bench.node_report``.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from typing import List, Optional

import numpy as np
import torch

from ..jobs.export import main as export_main
from ..model.backend import load_for_backend
from ..model.export import ModelLoadError, load_model
from ..model.onnx_runtime import onnx_model_path
from ..model.precision import PRECISIONS
from ..paths import DEFAULT_DEMO_BAG, DEFAULT_MODEL, display_path, package_data_path
from ..ros import StartupError
from ..ros.allocator import keep_freed_memory
from ..scene.builtin_scene import grid_map
from ..scene.grid_traffic import grid_for_elements
from ..scene.map_format import save_map
from .node_measure import BACKENDS, JIT_MODES, machine_noise, measure_replay, run_size
from .node_report import fmt, report, write_report

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DEV_DEMO_BAG = os.path.join(ROOT, "work_data", "sim_demo", "test", "demo.mcap")


def _backend_note(backend: str, path: str, onnx_note: str) -> str:
    """'torchscript (`model.pt`)' / 'onnx (`model.onnx`..., onnxruntime 1.x)' for the report."""
    if backend == "torchscript":
        return f"torchscript (`{display_path(path)}`)"
    import onnxruntime  # only when the ONNX backend is benchmarked

    return f"onnx (`{os.path.basename(path)}`{onnx_note}, onnxruntime {onnxruntime.__version__}, CPU)"


def default_model_path() -> str:
    return package_data_path(DEFAULT_MODEL)


def default_replay_bag() -> Optional[str]:
    for c in (package_data_path(DEFAULT_DEMO_BAG), DEV_DEMO_BAG):
        if os.path.isfile(c):
            return c
    return None


def int_list(text: str) -> List[int]:
    """``--vehicles`` of the bench commands: comma-separated counts >= 1 (argparse type)."""
    try:
        out = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not out or min(out) < 1:
        raise argparse.ArgumentTypeError(f"vehicle counts must be >= 1, got {text!r}")
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tgn bench-node", description=__doc__.split("\n\n")[0])
    p.add_argument("--model", default="", help="exported model (default: tgn_ros/data/model.pt, else a random-init tgn_fast)")
    p.add_argument("--vehicles", type=int_list, default=[8, 32, 64, 128], help="comma-separated counts (8,32,64,128)")
    p.add_argument("--pedestrians", type=int, default=0,
                   help="pedestrians walking on the sidewalks besides the vehicles, predicted by the map-based "
                        "predictor (0)")
    p.add_argument("--elements", type=int, default=16, help="traffic lights in the grid map, >= (16)")
    p.add_argument("--cycles", type=int, default=120, help="measured cycles per count (120)")
    p.add_argument("--warmup", type=int, default=10, help="warm-up cycles per count, excluded (10)")
    p.add_argument("--threads", type=int, default=1, help="node parameter torch_threads (1, the node's default)")
    p.add_argument("--input-hz", type=float, default=10.0, help="object / light input rate (10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jit", choices=JIT_MODES, default="node", help="TorchScript executor options (node)")
    p.add_argument("--startup-warmup", type=int, default=0, help="throw-away cycles after node start-up (0)")
    p.add_argument("--no-gc-freeze", dest="gc_freeze", action="store_false",
                   help="skip the gc.freeze() after node start-up that tgn_node's main() does")
    p.add_argument("--map-encoder-precision", choices=PRECISIONS, default="auto",
                   help="node parameter map_encoder_precision (auto, the node's default)")
    p.add_argument("--no-malloc-tuning", dest="malloc_tuning", action="store_false",
                   help="skip the glibc malloc thresholds that tgn_node's main() sets (tgn_ros.ros.allocator)")
    p.add_argument("--optimize-model", action="store_true",
                   help="experiment: the node's model replaced by load_model(optimize=True) (freeze + optimize_for_inference)")
    p.add_argument("--backend", choices=("auto",) + BACKENDS + ("both",), default="auto",
                   help="node parameter inference_backend (auto, the node's default); both = TorchScript and "
                        "ONNX Runtime side by side")
    p.add_argument("--replay-bag", default=None, help="bag for the replay speed (default: the demo bag)")
    p.add_argument("--no-replay", action="store_true", help="skip the replay speed measurement")
    p.add_argument("--out", default="work_data/bench/bench_node.md",
                   help="Markdown report (default work_data/bench/bench_node.md; the committed one is results/bench_node.md)")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Optional[List[str]] = None) -> int:
    args = _parser().parse_args(argv)
    if (args.cycles < 1 or args.warmup < 1 or args.elements < 1 or args.threads < 0 or args.input_hz <= 0
            or args.pedestrians < 0):
        print("tgn bench-node: error: --cycles, --warmup, --elements must be >= 1, --threads, --pedestrians >= 0, "
              "--input-hz > 0", file=sys.stderr)
        return 2
    if args.optimize_model and args.backend != "torchscript":
        print("tgn bench-node: error: --optimize-model is a TorchScript experiment (--backend torchscript)",
              file=sys.stderr)
        return 2
    if args.optimize_model and args.jit == "node":
        args.jit = "profiling"  # an optimize_for_inference module does not run without optimisation
    malloc_tuned = keep_freed_memory() if args.malloc_tuning else False  # as tgn_node's main() does
    tmp = tempfile.TemporaryDirectory(prefix="tgn_bench_node_")
    try:
        model, model_note = args.model, ""
        if not model:
            model = default_model_path()
            if not os.path.isfile(model):
                model = os.path.join(tmp.name, "random_tgn_fast_r1.pt")
                if export_main(["--random-init", "--config", "tgn_fast", "--resolution", "1.0", "--out", model]) != 0:
                    return 2
                model_note = " (tgn_ros/data/model.pt does not exist: random-init tgn_fast, 1.0 m/px, exported for this run)"
        try:
            lm = load_model(model)
        except ModelLoadError as exc:
            print(f"tgn bench-node: error: {exc}", file=sys.stderr)
            return 2
        c = lm.model_config
        try:  # the backend the node's default (auto) runs for this model, and why
            _, auto_backend, auto_why = load_for_backend(model, "auto", torch.device("cpu"), threads=args.threads)
        except ModelLoadError as exc:
            print(f"tgn bench-node: error: {exc}", file=sys.stderr)
            return 2
        if args.backend == "both":
            backends, primary = list(BACKENDS), auto_backend
        else:
            primary = auto_backend if args.backend == "auto" else args.backend
            backends = [primary]
        files = {"torchscript": model}
        onnx_note = ""
        if "onnx" in backends:
            files["onnx"] = str(onnx_model_path(model))
            if not os.path.isfile(files["onnx"]):
                files["onnx"] = os.path.join(tmp.name, "model.onnx")
                if export_main([model, "--format", "onnx", "--out", files["onnx"]]) != 0:
                    return 2
                onnx_note = ", converted by tgn export --format onnx for this run"
        rows, cols = grid_for_elements(args.elements)
        gm = grid_map(rows, cols)
        map_path = os.path.join(tmp.name, f"{gm.name}.json.gz")
        save_map(gm, map_path)
        del lm
        replay_bag = None if args.no_replay else (args.replay_bag or default_replay_bag())
        meta = {
            "model": f"`{display_path(model)}`{model_note}: {c.model_kind}, decoder {c.decoder}, hidden {c.hidden}, "
                     f"edge_hidden {c.edge_hidden}, raster {c.raster_channels}x{c.raster_height}x{c.raster_width}",
            "map": f"grid_map({rows}, {cols}): {len(gm.lanes)} lanes, {len(gm.elements)} traffic lights "
                   "(one per junction hidden in the input)",
            "scene": "vehicles on the grid lanes"
                     + (f" and {args.pedestrians} pedestrians on the sidewalks (map-based paths)" if args.pedestrians else "")
                     + f", input {args.input_hz:g} Hz, cycles every 0.5 s of sim time, "
                     f"{args.warmup} warm-up + {args.cycles} measured cycles per count, seed {args.seed}",
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}, "
                       f"torch_threads {args.threads}, jit mode {args.jit}, "
                       f"map_encoder_precision {args.map_encoder_precision}"
                       + (f", start-up warm-up {args.startup_warmup} cycles" if args.startup_warmup else "")
                       + (", gc.freeze() after start-up" if args.gc_freeze else "")
                       + (", malloc thresholds raised" if malloc_tuned else ", glibc malloc defaults")
                       + (", model load_model(optimize=True)" if args.optimize_model else ""),
            "backend": ", ".join(_backend_note(b, files[b], onnx_note) for b in backends)
                       + f"; the node's default (auto) for this model: {auto_backend} ({auto_why})",
            "load": "load average %.2f %.2f %.2f at the start" % os.getloadavg(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
        }
        if model_note:
            print(f"bench-node: model{model_note}", file=sys.stderr)
        results = []
        for n in args.vehicles:
            for backend in backends:
                try:
                    r = run_size(files[backend], map_path, n, args.cycles, args.warmup, args.threads, seed=args.seed,
                                 input_hz=args.input_hz, startup_warmup=args.startup_warmup,
                                 gc_freeze=args.gc_freeze, optimize_model=args.optimize_model, jit=args.jit,
                                 progress=not args.no_progress, precision=args.map_encoder_precision,
                                 backend=backend, pedestrians=args.pedestrians)
                except StartupError as exc:
                    print(f"tgn bench-node: error: {exc}", file=sys.stderr)
                    return 2
                results.append(r)
                extra = f" + {args.pedestrians} pedestrians" if args.pedestrians else ""
                print(f"bench-node: {n} vehicles{extra} ({backend}): {int(np.median(r.nodes)) if r.nodes else 0} nodes, "
                      f"inference p50 {fmt(r.pct('inference', 50))} ms, total p50 {fmt(r.pct('total', 50))} ms, "
                      f"p95 {fmt(r.pct('total', 95))} ms, RSS {fmt(r.rss_mb, 0)} MB", file=sys.stderr)
        replay_res = None
        if args.no_replay:
            meta["replay"] = "--no-replay"
        elif replay_bag is None:
            meta["replay"] = "no demo bag (tgn_ros/data/demo.mcap, work_data/sim_demo/test/demo.mcap)"
            print("bench-node: replay speed skipped: no demo bag (tgn_ros/data/demo.mcap or "
                  "work_data/sim_demo/test/demo.mcap)", file=sys.stderr)
        elif not os.path.isfile(replay_bag):
            print(f"tgn bench-node: error: replay bag {replay_bag!r} does not exist", file=sys.stderr)
            return 2
        else:
            try:
                replay_res = measure_replay(replay_bag, files[primary], args.threads, tmp.name,
                                            args.map_encoder_precision, primary)
            except StartupError as exc:
                print(f"tgn bench-node: error: replay: {exc}", file=sys.stderr)
                return 2
        meta["load"] += ", %.2f %.2f %.2f at the end" % os.getloadavg()
        meta["machine noise"] = machine_noise()
        used = sorted({r.precision for r in results if r.precision})
        meta["machine"] += f" (map encoder in {' / '.join(used) or 'n/a'})"
        text, _ = report(results, replay_res, meta, len(gm.elements), primary=primary)
        print(text)
        if args.out:
            write_report(args.out, text)
            print(f"bench-node: wrote {args.out}", file=sys.stderr)
        return 0
    finally:
        tmp.cleanup()


if __name__ == "__main__":
    sys.exit(main())
