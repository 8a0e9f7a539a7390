"""``tgn bench-node``: cycle latency of the prediction node, measured through the node's own code.

    tgn bench-node [--model M] [--vehicles 8,32,64,128] [--elements 16] [--cycles 60]
                   [--warmup 10] [--threads 2] [--jit node] [--replay-bag B | --no-replay]
                   [--backend torchscript|onnx|both] [--out work_data/bench/bench_node.md]

For every vehicle count a fresh ``TgnNode`` runs in a ``SimTimeSession`` (private rclpy context,
discovery off, simulated time), with ``--model`` (default: the shipped ``tgn_ros/data/model.pt``;
when that does not exist a random-init ``tgn_fast`` at 1.0 m/px is exported into a temporary
folder, and the output says so) and a synthetic map file: ``builtin_scene.grid_map`` with at
least ``--elements`` traffic lights (4 per junction), saved with ``map_format.save_map``.

Scene (``tgn_ros.grid_traffic.GridTraffic``, deterministic from ``--seed``): N vehicles drive
along the grid's lane centrelines, stop at red and yellow lights and leave at the dead ends (new
ids enter, so N stays constant); the input omits one light per junction (the south-bound
approach), which the model must infer.  Objects (MarkerArray, with DELETE markers for vehicles
that left) and lights are fed at ``--input-hz`` (10) through the node's subscription callbacks;
cycles run at every 0.5 s boundary of sim time (``/clock`` set by the session, then
``run_cycle``), exactly as ``tgn replay`` drives the node.  The first 2 s of input fill the history before any cycle.

Per cycle it records the stage times the node publishes on ``/diagnostics`` (``time.history``,
``time.graph``, ``time.inference``, ``time.postprocess``, ``time.encode``, ``time.publish``,
``time.total``) plus the raster part of ``graph`` (the graph builder's own timing, read from the
batch the node built), the node / edge counts and the wall time of feeding one objects message
(decode + buffer; not part of the cycle).  The first ``--warmup`` cycles are reported separately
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
thresholds first (``tgn_ros.allocator``; ``--no-malloc-tuning`` to measure without).  ``--optimize-model`` (the node's model swapped for
``load_model(path, optimize=True)``; needs graph-executor optimisation, so it implies ``--jit
profiling`` unless another optimised mode is given) measures what that change would give.

``--backend`` (node parameter ``inference_backend``): ``onnx`` runs the model in ONNX Runtime
(the ``.onnx`` beside ``--model`` when there is one, else converted by ``tgn export --format
onnx`` into the temporary folder for this run); ``both`` runs every vehicle count twice, TorchScript
then ONNX Runtime, on the same scene (same seed, fresh node each), and adds a side-by-side table
of the inference and total times; the goals and the replay speed are then TorchScript's.

Goals (printed PASS / MISS beside the figures): 64 vehicles + 16 elements <= 50 ms p95 total,
cost about linear in nodes (log-log slope of p50 total vs nodes <= 1.25), replay >= 20x real
time, peak RSS <= 1.5 GB.
"""
from __future__ import annotations

import argparse
import gc
import math
import os
import platform
import resource
import sys
import tempfile
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch
from tqdm import tqdm

from msg_adapters import cdr
from msg_adapters.bag import BagReader
from msg_adapters.lights import encode_marker_lights
from msg_adapters.objects import encode_marker_objects
from msg_adapters.outputs import (encode_interactions, encode_light_states, encode_markers, encode_trajectories,
                                  serialize as serialize_message)

from ..allocator import keep_freed_memory, proc_rss_mib
from ..builtin_scene import grid_map
from ..grid_traffic import GridTraffic, grid_for_elements
from ..map_format import load_map, save_map
from ..model.export import ModelLoadError, load_model
from ..model.onnx_runtime import onnx_model_path
from ..model.precision import PRECISIONS, set_map_encoder_precision
from ..node import SimTimeSession, StartupError, freeze_startup_objects
from ..paths import DEFAULT_DEMO_BAG, DEFAULT_MODEL, package_data_path
from ..types import LightState
from . import replay as rp
from .export import main as export_main

STAGES = ("history", "graph", "raster", "inference", "postprocess", "encode", "publish", "total")
GOAL_VEHICLES = 64
GOAL_ELEMENTS = 16
GOAL_P95_MS = 50.0
GOAL_SLOPE = 1.25
GOAL_REPLAY_X = 20.0
GOAL_RSS_MB = 1536.0
NS = 1_000_000_000
JIT_MODES = ("node", "profiling", "legacy", "static0")
BACKENDS = ("torchscript", "onnx")
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DEV_DEMO_BAG = os.path.join(ROOT, "work_data", "sim_demo", "test", "demo.mcap")


# ----------------------------------------------------------------------------- measuring
def rss_mb() -> float:
    """Current resident set size (MB) of this process (NaN where unavailable)."""
    return proc_rss_mib("self")


def peak_rss_mb() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 1024.0 if sys.platform != "darwin" else r / 1048576.0


def set_jit_mode(mode: str) -> None:
    """Process-wide TorchScript executor options (see the module docstring); ``node`` = leave them."""
    if mode not in JIT_MODES:
        raise ValueError(f"unknown --jit mode {mode!r}; one of {', '.join(JIT_MODES)}")
    if mode == "node":
        return
    torch._C._set_graph_executor_optimize(True)
    if mode == "legacy":
        torch._C._jit_set_profiling_executor(False)
    elif mode == "static0":
        torch.jit.set_fusion_strategy([("STATIC", 0)])


@dataclass
class SizeResult:
    vehicles: int
    cycles: List[Dict[str, float]] = field(default_factory=list)   # measured cycles: stage -> s
    warmup: List[Dict[str, float]] = field(default_factory=list)   # warm-up cycles: stage -> s
    nodes: List[int] = field(default_factory=list)
    actors: List[int] = field(default_factory=list)
    elements: List[int] = field(default_factory=list)
    edges: List[int] = field(default_factory=list)
    feed: List[float] = field(default_factory=list)                # s per objects message
    startup_s: float = 0.0
    startup_warmup_s: float = 0.0
    rss_mb: float = float("nan")
    errors: int = 0
    labelled: List[int] = field(default_factory=list)              # non-IGNORING edges per cycle
    encoders: Dict[str, float] = field(default_factory=dict)       # encoder -> s (last cycle, re-run)
    precision: str = ""                                            # map encoder precision in effect
    backend: str = "torchscript"                                   # node parameter inference_backend

    def pct(self, stage: str, q: float) -> float:
        vals = [c[stage] for c in self.cycles if stage in c]
        return 1000.0 * float(np.percentile(vals, q)) if vals else float("nan")


def _diag(msg) -> Dict[str, str]:
    return {kv.key: kv.value for kv in msg.status[0].values}


def run_size(model: str, map_path: str, vehicles: int, cycles: int, warmup: int, threads: int,
             seed: int = 0, input_hz: float = 10.0, startup_warmup: int = 0, progress: bool = True,
             gc_freeze: bool = True, optimize_model: bool = False, jit: str = "node",
             precision: str = "auto", backend: str = "torchscript") -> SizeResult:
    """Bench one vehicle count on a fresh node (see the module docstring); ``model`` is the file
    for ``backend`` (a ``.onnx`` file for ``onnx``).

    Experiments (what a change in the node would do): ``optimize_model`` swaps the node's model for
    ``load_model(path, optimize=True)`` right after start-up; ``gc_freeze`` calls ``gc.freeze()``
    after start-up (start-up objects leave the collected generations).
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; one of {', '.join(BACKENDS)}")
    if optimize_model and backend != "torchscript":
        raise ValueError("optimize_model is a TorchScript experiment")
    res = SizeResult(vehicles, backend=backend)
    m = load_map(map_path)
    t_start = time.perf_counter()
    session = SimTimeSession({"model_path": model, "map_path": map_path, "torch_threads": int(threads),
                              "map_encoder_precision": precision, "inference_backend": backend},
                             node_name="tgn_node")
    try:
        node = session.node
        set_jit_mode(jit)  # after the node's own settings, before its first cycle
        if optimize_model:
            node.predictor.model = load_model(model, optimize=True)
            node.predictor.map_encoder_precision = set_map_encoder_precision(node.predictor.model.module,
                                                                             precision)
        res.startup_s = time.perf_counter() - t_start
        res.precision = node.predictor.map_encoder_precision
        if gc_freeze:  # as tgn_node's main() does after start-up
            freeze_startup_objects()
        raster_times: List[float] = []
        orig_build = node.predictor.build

        def build(stamp):  # observe (not change) the batch the node builds: its raster timing
            out = orig_build(stamp)
            raster_times.append(float(out[0].meta.get("timings", {}).get("raster", float("nan"))))
            return out

        node.predictor.build = build
        topic_obj, topic_lights = sorted(session.input_topics, key=lambda t: "traffic_lights" in t)
        period_ns = int(round(NS / float(node.params["rate_hz"])))
        step_ns = int(round(NS / input_hz))
        positions = {int(e.id): (float(e.position[0]), float(e.position[1])) for e in m.elements}

        def drive(traffic: GridTraffic, t_ns: int, n_cycles: int, record) -> int:
            """Feed from ``t_ns`` on, run ``n_cycles`` cycles; ``record(i, result)`` each; -> end ns."""
            done = 0
            next_cycle = -(-(t_ns + 2 * NS) // period_ns) * period_ns  # 2 s of history first
            while done < n_cycles:
                while t_ns <= next_cycle:
                    session.set_clock(t_ns)
                    stamp = t_ns / NS
                    obs = traffic.observations()
                    msg = encode_marker_objects(obs, stamp, "map", ended=traffic.ended)
                    truth = traffic.light_states(stamp)
                    shown = {lid: LightState(s) for lid, s in truth.items() if (lid - 1) % 4 != 3}
                    lmsg = encode_marker_lights(shown, stamp, "map", positions=positions)
                    f0 = time.perf_counter()
                    session.feed(topic_obj, msg)
                    feed_s = time.perf_counter() - f0
                    session.feed(topic_lights, lmsg)
                    record(-1, feed_s)
                    traffic.step(step_ns / NS)
                    t_ns += step_ns
                session.set_clock(next_cycle)
                record(done, session.cycle())
                done += 1
                next_cycle += period_ns
            return t_ns

        t_ns = 1000 * NS
        if startup_warmup > 0:  # a throw-away scene right after start-up (a node start-up warm-up)
            w0 = time.perf_counter()
            t_ns = drive(GridTraffic(m, max(2, vehicles // 2), seed=seed + 1000, t0=t_ns / NS, first_id=1_000_000), t_ns,
                         startup_warmup, lambda i, r: None)
            res.startup_warmup_s = time.perf_counter() - w0
            # those tracks expire (max_track_age 1 s) before the measured scene's first cycle; keep the
            # gap below the history buffer's max_future (10 s), beyond which it drops every input
            t_ns += 2 * NS
        traffic = GridTraffic(m, vehicles, seed=seed, t0=t_ns / NS)
        bar = tqdm(total=warmup + cycles, desc=f"bench {vehicles} vehicles", unit="cycle", disable=not progress,
                   leave=False)

        def record(i, r):
            if i < 0:
                if len(res.cycles) + len(res.warmup) >= warmup:
                    res.feed.append(r)
                return
            bar.update(1)
            d = _diag(r.messages[node.pub_diagnostics.topic_name])
            stages = {k: float(d[f"time.{k}"]) for k in STAGES if f"time.{k}" in d}
            if raster_times:
                stages["raster"] = raster_times[-1]
            if r.predictions is None:
                res.errors += 1
            (res.warmup if i < warmup else res.cycles).append(stages)
            if i >= warmup:
                if r.predictions is not None:
                    res.labelled.append(int(np.count_nonzero(r.predictions.edge_labels)))
                    last[0] = r.predictions
                a, e = int(d.get("actors", 0)), int(d.get("elements", 0))
                res.actors.append(a)
                res.elements.append(e)
                res.nodes.append(a + e)
                res.edges.append(int(d.get("edges", 0)))

        last = [None]
        drive(traffic, t_ns, warmup + cycles, record)
        bar.close()
        if last[0] is not None:
            res.encoders = time_encoders(last[0], positions)
    finally:
        session.close()
        if gc_freeze:
            gc.unfreeze()
    res.rss_mb = rss_mb()
    return res


def time_encoders(pred, element_positions: Dict[int, Tuple[float, float]], reps: int = 3) -> Dict[str, float]:
    """Seconds per output on ``pred`` (best of ``reps``, outside the node): ``<name>`` = the
    message-object encoder (``msg_adapters.outputs``) plus ``serialize_message`` (what
    ``serialize_outputs: false`` costs before the DDS write), ``<name>.cdr`` = the numpy CDR
    serializer (``msg_adapters.cdr``, the default path)."""
    calls = {"trajectories": lambda: serialize_message(encode_trajectories(pred)),
             "interactions": lambda: serialize_message(encode_interactions(pred)),
             "traffic_lights": lambda: serialize_message(encode_light_states(pred)),
             "markers": lambda: serialize_message(encode_markers(pred, element_positions=element_positions)),
             "trajectories.cdr": lambda: cdr.serialize_trajectories(pred),
             "interactions.cdr": lambda: cdr.serialize_interactions(pred),
             "traffic_lights.cdr": lambda: cdr.serialize_light_states(pred),
             "markers.cdr": lambda: cdr.serialize_markers(pred, element_positions=element_positions)}
    out = {}
    for name, fn in calls.items():
        best = math.inf
        for _ in range(reps):
            t0 = time.perf_counter()
            fn()
            best = min(best, time.perf_counter() - t0)
        out[name] = best
    return out


def bag_duration(bag: str, topics: Sequence[str]) -> Tuple[float, int]:
    """(seconds between the first and last message on ``topics``, message count)."""
    first = last = None
    n = 0
    for _, _, log_ns in BagReader(bag).messages(topics=list(topics), raw=True):
        first = log_ns if first is None else min(first, log_ns)
        last = log_ns if last is None else max(last, log_ns)
        n += 1
    return ((last - first) / NS if n else 0.0), n


def measure_replay(bag: str, model: str, threads: int, out_dir: str, precision: str = "auto",
                   backend: str = "torchscript") -> Dict[str, object]:
    """Replay ``bag`` in-process through ``replay.replay`` (no metrics); speed = duration / wall."""
    info = rp.read_info(bag)
    params: Dict[str, object] = {"model_path": model, "map_path": rp.resolve_map(bag, None, info),
                                 "torch_threads": int(threads), "map_encoder_precision": precision,
                                 "inference_backend": backend}
    if info.get("ego_track_id") is not None:
        params["ego_id"] = str(info["ego_track_id"])
    duration, n = bag_duration(bag, [rp.TOPIC_OBJECTS, rp.TOPIC_LIGHTS])
    out = os.path.join(out_dir, "bench_replay.mcap")
    t0 = time.perf_counter()
    res = rp.replay(bag, out, params, progress=False)
    wall = time.perf_counter() - t0
    return {"bag": bag, "duration_s": duration, "messages": n, "wall_s": wall, "cycles": res.cycles,
            "speed": duration / wall if wall > 0 else float("nan"), "error": res.error,
            "map": params["map_path"] or "(shipped)"}


def machine_noise(reps: int = 60) -> str:
    """How steady this machine is right now: a fixed single-threaded numpy workload (~15 ms)
    timed ``reps`` times back to back -> 'min / p50 / p95 ms, p95 / p50'.  On a quiet dedicated
    core p95 / p50 is ~1.0; a shared VM shows more, and the node's p95 inherits it."""
    a = np.random.default_rng(0).normal(size=(160, 160))

    def work():
        x = a
        for _ in range(40):
            x = np.tanh(x * 0.5) + np.sin(x)  # elementwise only: no BLAS threads involved
        return x

    work()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        work()
        ts.append((time.perf_counter() - t0) * 1e3)
    ts.sort()
    p50, p95 = ts[len(ts) // 2], ts[int(0.95 * (len(ts) - 1))]
    return f"fixed numpy workload x{reps}: min {ts[0]:.1f} / p50 {p50:.1f} / p95 {p95:.1f} ms, p95 / p50 {p95 / p50:.2f}"


# ----------------------------------------------------------------------------- report
def loglog_slope(nodes: Sequence[float], times: Sequence[float]) -> float:
    """Least-squares slope of log(time) vs log(nodes) (1 = linear); NaN with < 2 distinct sizes."""
    x, y = np.asarray(nodes, float), np.asarray(times, float)
    ok = (x > 0) & (y > 0) & np.isfinite(y)
    if len(np.unique(x[ok])) < 2:
        return float("nan")
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def shown_path(path: str) -> str:
    """``path`` relative to the working directory when it lies under it (reports name files
    the way the commands do, not by where the checkout happens to be)."""
    rel = os.path.relpath(os.path.abspath(path))
    return path if rel.startswith("..") else rel


def _f(x: float, digits: int = 1) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _pf(ok: Optional[bool]) -> str:
    return "n/a" if ok is None else ("PASS" if ok else "MISS")


def backend_table(results: List[SizeResult]) -> List[str]:
    """Markdown lines: TorchScript and ONNX Runtime side by side per vehicle count (``--backend
    both``), inference and total p50 / p95 ms and ONNX Runtime's time as a share of TorchScript's."""
    by = {(r.vehicles, r.backend): r for r in results}
    sizes = sorted({r.vehicles for r in results})
    lines = ["## Backends side by side", "",
             "Same scene per vehicle count (same seed), a fresh node per backend, TorchScript first; ms "
             "p50 / p95 over the measured cycles; `ratio` = ONNX Runtime p50 / TorchScript p50 (< 1: "
             "ONNX Runtime faster).", "",
             "| vehicles | nodes | edges | inference TorchScript | inference ONNX Runtime | ratio | "
             "total TorchScript | total ONNX Runtime | ratio |", "|---|---|---|---|---|---|---|---|---|"]
    for n in sizes:
        ts, ox = by.get((n, "torchscript")), by.get((n, "onnx"))
        if ts is None or ox is None:
            continue
        cells = [str(n), str(int(np.median(ts.nodes))) if ts.nodes else "n/a",
                 str(int(np.median(ts.edges))) if ts.edges else "n/a"]
        for stage in ("inference", "total"):
            a, b = ts.pct(stage, 50), ox.pct(stage, 50)
            cells += [f"{_f(a, 2)} / {_f(ts.pct(stage, 95), 2)}", f"{_f(b, 2)} / {_f(ox.pct(stage, 95), 2)}",
                      _f(b / a, 2) if a > 0 else "n/a"]
        lines.append("| " + " | ".join(cells) + " |")
    used = {b: sorted({r.precision for r in results if r.backend == b and r.precision}) for b in BACKENDS}
    lines += ["", "Map encoder (CNN) precision: TorchScript " + (" / ".join(used["torchscript"]) or "n/a")
              + ", ONNX Runtime " + (" / ".join(used["onnx"]) or "n/a") + " (the ONNX model is float32)."]
    return lines


def report(results: List[SizeResult], replay_res: Optional[Dict[str, object]], meta: Dict[str, str],
           goal_elements: int) -> Tuple[str, Dict[str, object]]:
    """Markdown report and a dict of the goal verdicts (on the first backend's results when
    more than one backend ran)."""
    backends = list(dict.fromkeys(r.backend for r in results))
    lines = ["# Node cycle benchmark (`tgn bench-node`)", ""]
    lines += [f"- {k}: {v}" for k, v in meta.items()]
    lines += ["", "Per-cycle stage times in ms, p50 / p95 over the measured cycles (after the warm-up); "
              "`graph` includes `raster`; `total` is the node's whole cycle (build + inference + "
              "postprocess + encode + publish + diagnostics); `feed` = one objects message through the "
              "subscription callback (decode + buffer, outside the cycle).", ""]
    head = ["vehicles"] + (["backend"] if len(backends) > 1 else []) + ["nodes", "edges"] + list(STAGES) \
        + ["feed", "RSS MB"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        nodes = f"{int(np.median(r.nodes))} ({int(np.median(r.actors))}+{int(np.median(r.elements))})" if r.nodes else "n/a"
        edges = str(int(np.median(r.edges))) if r.edges else "n/a"
        cells = [str(r.vehicles)] + ([r.backend] if len(backends) > 1 else []) + [nodes, edges]
        cells += [f"{_f(r.pct(s, 50), 2)} / {_f(r.pct(s, 95), 2)}" for s in STAGES]
        feed = 1000 * np.asarray(r.feed) if r.feed else None
        cells.append(f"{_f(float(np.percentile(feed, 50)), 2)} / {_f(float(np.percentile(feed, 95)), 2)}"
                     if feed is not None else "n/a")
        cells.append(_f(r.rss_mb, 0))
        lines.append("| " + " | ".join(cells) + " |")
    if len(backends) > 1:
        lines += [""] + backend_table(results)
        results = [r for r in results if r.backend == backends[0]]
        lines += ["", f"The tables below and the goals: {backends[0]}."]
    lines += ["", "Encode split (ms, `objects / cdr`): the last measured cycle's predictions re-encoded "
              "outside the node (best of 3): rclpy message objects + `serialize_message` "
              "(`serialize_outputs: false`) / the numpy CDR serializers of `msg_adapters.cdr` (default); "
              "`GOING/YIELDING` = median non-IGNORING edges per cycle (each becomes an RViz arrow marker).", "",
              "| vehicles | edges | GOING/YIELDING | trajectories | interactions | traffic_lights | markers |",
              "|---|---|---|---|---|---|---|"]
    for r in results:
        enc = r.encoders
        lines.append(f"| {r.vehicles} | {int(np.median(r.edges)) if r.edges else 'n/a'} | "
                     f"{int(np.median(r.labelled)) if r.labelled else 'n/a'} | "
                     + " | ".join(f"{_f(1000 * enc[k], 2)} / {_f(1000 * enc[k + '.cdr'], 2)}"
                                  if k in enc and k + ".cdr" in enc else "n/a"
                                  for k in ("trajectories", "interactions", "traffic_lights", "markers")) + " |")
    lines += ["", "Warm-up (excluded above): node start-up (model + map load, s), optional start-up "
              "warm-up (s), total of each warm-up cycle in order (ms), p50 of the measured cycles (ms).", "",
              "| vehicles | start-up s | start-up warm-up s | warm-up cycles ms | measured p50 ms | cycle errors |",
              "|---|---|---|---|---|---|"]
    for r in results:
        w = [c["total"] * 1000 for c in r.warmup if "total" in c]
        lines.append(f"| {r.vehicles} | {_f(r.startup_s, 2)} | {_f(r.startup_warmup_s, 2)} | "
                     f"{', '.join(f'{v:.0f}' for v in w) or 'n/a'} | {_f(r.pct('total', 50))} | {r.errors} |")
    # goals
    verdict: Dict[str, object] = {}
    goal = [r for r in results if r.vehicles == GOAL_VEHICLES]
    if goal and goal_elements >= GOAL_ELEMENTS:
        p95 = goal[0].pct("total", 95)
        verdict["p95_64"] = (p95, p95 <= GOAL_P95_MS)
    sizes = [(float(np.median(r.nodes)), r.pct("total", 50)) for r in results if r.nodes]
    slope = loglog_slope([s[0] for s in sizes], [s[1] for s in sizes])
    verdict["slope"] = (slope, (slope <= GOAL_SLOPE) if math.isfinite(slope) else None)
    if replay_res is not None and not replay_res.get("error"):
        verdict["replay"] = (replay_res["speed"], replay_res["speed"] >= GOAL_REPLAY_X)
    peak = peak_rss_mb()
    verdict["rss"] = (peak, peak <= GOAL_RSS_MB)
    lines += ["", "## Goals", "", "| goal | measured | verdict |", "|---|---|---|"]
    if "p95_64" in verdict:
        v, ok = verdict["p95_64"]
        lines.append(f"| {GOAL_VEHICLES} vehicles + {GOAL_ELEMENTS} elements: total p95 <= {GOAL_P95_MS:g} ms "
                     f"| {_f(v)} ms | {_pf(ok)} |")
    else:
        lines.append(f"| {GOAL_VEHICLES} vehicles + {GOAL_ELEMENTS} elements: total p95 <= {GOAL_P95_MS:g} ms "
                     f"| not measured (needs --vehicles {GOAL_VEHICLES} and --elements >= {GOAL_ELEMENTS}) | n/a |")
    v, ok = verdict["slope"]
    per_node = ", ".join(f"{t / n:.2f}" for n, t in sizes if n > 0)
    edge_sizes = [(float(np.median(r.edges)), r.pct("total", 50)) for r in results if r.edges]
    edge_slope = loglog_slope([s[0] for s in edge_sizes], [s[1] for s in edge_sizes])
    lines.append(f"| cost about linear in nodes: log-log slope of p50 total vs nodes <= {GOAL_SLOPE:g} "
                 f"| slope {_f(v, 2)} (ms per node: {per_node}; slope vs edges {_f(edge_slope, 2)}) | {_pf(ok)} |")
    if replay_res is None:
        lines.append(f"| replay >= {GOAL_REPLAY_X:g}x real time | skipped ({meta.get('replay', 'no bag')}) | n/a |")
    elif replay_res.get("error"):
        lines.append(f"| replay >= {GOAL_REPLAY_X:g}x real time | error: {replay_res['error']} | MISS |")
    else:
        v, ok = verdict["replay"]
        lines.append(f"| replay >= {GOAL_REPLAY_X:g}x real time | {_f(v)}x ({replay_res['duration_s']:.1f} s of bag, "
                     f"{replay_res['cycles']} cycles in {replay_res['wall_s']:.2f} s) | {_pf(ok)} |")
    v, ok = verdict["rss"]
    lines.append(f"| peak RSS <= {GOAL_RSS_MB / 1024:g} GB | {_f(v, 0)} MB | {_pf(ok)} |")
    if replay_res is not None:
        lines += ["", f"Replay: `{shown_path(str(replay_res['bag']))}` (map {replay_res['map']}), {replay_res['messages']} input "
                  "messages, through `tgn_ros.jobs.replay.replay` in this process (node start-up included)."]
    return "\n".join(lines) + "\n", verdict


# ----------------------------------------------------------------------------- CLI
def _backend_note(backend: str, path: str, onnx_note: str) -> str:
    """'torchscript (`model.pt`)' / 'onnx (`model.onnx`..., onnxruntime 1.x)' for the report."""
    if backend == "torchscript":
        return f"torchscript (`{shown_path(path)}`)"
    import onnxruntime  # only when the ONNX backend is benchmarked

    return f"onnx (`{os.path.basename(path)}`{onnx_note}, onnxruntime {onnxruntime.__version__}, CPU)"


def default_model_path() -> str:
    return package_data_path(DEFAULT_MODEL)


def default_replay_bag() -> Optional[str]:
    for c in (package_data_path(DEFAULT_DEMO_BAG), DEV_DEMO_BAG):
        if os.path.isfile(c):
            return c
    return None


def _int_list(text: str) -> List[int]:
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
    p.add_argument("--vehicles", type=_int_list, default=[8, 32, 64, 128], help="comma-separated counts (8,32,64,128)")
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
                   help="skip the glibc malloc thresholds that tgn_node's main() sets (tgn_ros.allocator)")
    p.add_argument("--optimize-model", action="store_true",
                   help="experiment: the node's model replaced by load_model(optimize=True) (freeze + optimize_for_inference)")
    p.add_argument("--backend", choices=BACKENDS + ("both",), default="torchscript",
                   help="node parameter inference_backend; both = TorchScript and ONNX Runtime side by side")
    p.add_argument("--replay-bag", default=None, help="bag for the replay speed (default: the demo bag)")
    p.add_argument("--no-replay", action="store_true", help="skip the replay speed measurement")
    p.add_argument("--out", default="work_data/bench/bench_node.md",
                   help="Markdown report (default work_data/bench/bench_node.md; the committed one is results/bench_node.md)")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Optional[List[str]] = None) -> int:
    args = _parser().parse_args(argv)
    if args.cycles < 1 or args.warmup < 1 or args.elements < 1 or args.threads < 0 or args.input_hz <= 0:
        print("tgn bench-node: error: --cycles, --warmup, --elements must be >= 1, --threads >= 0, "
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
        backends = list(BACKENDS) if args.backend == "both" else [args.backend]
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
            "model": f"`{shown_path(model)}`{model_note}: {c.model_kind}, decoder {c.decoder}, hidden {c.hidden}, "
                     f"edge_hidden {c.edge_hidden}, raster {c.raster_channels}x{c.raster_height}x{c.raster_width}",
            "map": f"grid_map({rows}, {cols}): {len(gm.lanes)} lanes, {len(gm.elements)} traffic lights "
                   "(one per junction hidden in the input)",
            "scene": f"vehicles on the grid lanes, input {args.input_hz:g} Hz, cycles every 0.5 s of sim time, "
                     f"{args.warmup} warm-up + {args.cycles} measured cycles per count, seed {args.seed}",
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}, "
                       f"torch_threads {args.threads}, jit mode {args.jit}, "
                       f"map_encoder_precision {args.map_encoder_precision}"
                       + (f", start-up warm-up {args.startup_warmup} cycles" if args.startup_warmup else "")
                       + (", gc.freeze() after start-up" if args.gc_freeze else "")
                       + (", malloc thresholds raised" if malloc_tuned else ", glibc malloc defaults")
                       + (", model load_model(optimize=True)" if args.optimize_model else ""),
            "backend": ", ".join(_backend_note(b, files[b], onnx_note) for b in backends),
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
                                 backend=backend)
                except StartupError as exc:
                    print(f"tgn bench-node: error: {exc}", file=sys.stderr)
                    return 2
                results.append(r)
                print(f"bench-node: {n} vehicles ({backend}): {int(np.median(r.nodes)) if r.nodes else 0} nodes, "
                      f"inference p50 {_f(r.pct('inference', 50))} ms, total p50 {_f(r.pct('total', 50))} ms, "
                      f"p95 {_f(r.pct('total', 95))} ms, RSS {_f(r.rss_mb, 0)} MB", file=sys.stderr)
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
                replay_res = measure_replay(replay_bag, files[backends[0]], args.threads, tmp.name,
                                            args.map_encoder_precision, backends[0])
            except StartupError as exc:
                print(f"tgn bench-node: error: replay: {exc}", file=sys.stderr)
                return 2
        meta["load"] += ", %.2f %.2f %.2f at the end" % os.getloadavg()
        meta["machine noise"] = machine_noise()
        used = sorted({r.precision for r in results if r.precision})
        meta["machine"] += f" (map encoder in {' / '.join(used) or 'n/a'})"
        text, _ = report(results, replay_res, meta, len(gm.elements))
        print(text)
        if args.out:
            os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
            with open(args.out + ".tmp", "w", encoding="utf-8") as f:
                f.write(text)
            os.replace(args.out + ".tmp", args.out)
            print(f"bench-node: wrote {args.out}", file=sys.stderr)
        return 0
    finally:
        tmp.cleanup()


if __name__ == "__main__":
    sys.exit(main())
