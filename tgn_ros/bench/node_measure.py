"""The measurements of ``tgn bench-node`` (``tgn_ros.bench.node`` describes the set-up): one
vehicle count on a fresh node in a ``SimTimeSession`` (``run_size``), the encoders re-timed outside
the node (``time_encoders``), the replay speed (``measure_replay``), RSS and how steady the machine
is (``machine_noise``).
"""
from __future__ import annotations

import gc
import math
import os
import resource
import sys
import time
from dataclasses import dataclass, field, replace
from typing import Dict, List, Sequence, Tuple

import numpy as np
import torch
from tqdm import tqdm

from msg_adapters import cdr
from msg_adapters.bag import BagReader
from msg_adapters.input_cdr import serialize_marker_objects
from msg_adapters.lights import encode_marker_lights
from msg_adapters.outputs import (encode_interactions, encode_light_states, encode_markers, encode_trajectories,
                                  serialize as serialize_message)
from msg_adapters.scenario import TOPIC_LIGHTS, TOPIC_OBJECTS


from ..jobs import replay as rp
from ..model.export import load_model
from ..model.precision import set_map_encoder_precision
from ..replay.inputs import read_info, resolve_map
from ..ros import SimTimeSession, freeze_startup_objects
from ..ros.allocator import proc_rss_mib
from ..scene.grid_traffic import GridTraffic
from ..scene.map_format import load_map
from ..types import LightState
from .latency_report import percentile

STAGES = ("history", "graph", "raster", "inference", "postprocess", "map_based", "encode", "publish", "total")
NS = 1_000_000_000
JIT_MODES = ("node", "profiling", "legacy", "static0")
BACKENDS = ("torchscript", "onnx")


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
    pedestrians: int = 0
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
    labels: List[float] = field(default_factory=list)              # s per cycle: the labels re-computed
    encoders: Dict[str, float] = field(default_factory=dict)       # encoder -> s (last cycle, re-run)
    precision: str = ""                                            # map encoder precision in effect
    backend: str = "torchscript"                                   # node parameter inference_backend

    def pct(self, stage: str, q: float) -> float:
        """The ``q`` th percentile of ``stage`` over the measured cycles, in ms (NaN: none)."""
        return 1000.0 * percentile([c[stage] for c in self.cycles if stage in c], q)


def _diag(msg) -> Dict[str, str]:
    return {kv.key: kv.value for kv in msg.status[0].values}


def run_size(model: str, map_path: str, vehicles: int, cycles: int, warmup: int, threads: int,
             seed: int = 0, input_hz: float = 10.0, startup_warmup: int = 0, progress: bool = True,
             gc_freeze: bool = True, optimize_model: bool = False, jit: str = "node",
             precision: str = "auto", backend: str = "torchscript", pedestrians: int = 0) -> SizeResult:
    """Bench one vehicle count on a fresh node (see the module docstring); ``model`` is the file
    for ``backend`` (a ``.onnx`` file for ``onnx``); ``pedestrians``: that many walk on the
    sidewalks besides the vehicles (the map-based predictor's objects).

    Experiments (what a change in the node would do): ``optimize_model`` swaps the node's model for
    ``load_model(path, optimize=True)`` right after start-up; ``gc_freeze`` calls ``gc.freeze()``
    after start-up (start-up objects leave the collected generations).
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; one of {', '.join(BACKENDS)}")
    if optimize_model and backend != "torchscript":
        raise ValueError("optimize_model is a TorchScript experiment")
    res = SizeResult(vehicles, pedestrians=int(pedestrians), backend=backend)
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
        topic_obj = next(t for t in session.input_topics if t.endswith("/input/objects"))
        topic_lights = next(t for t in session.input_topics if t.endswith("/input/traffic_lights"))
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
                    # CDR bytes, as DDS hands them to the live node's raw subscriptions
                    msg = serialize_marker_objects(obs, stamp, "map", ended=traffic.ended)
                    truth = traffic.light_states(stamp)
                    shown = {lid: LightState(s) for lid, s in truth.items() if (lid - 1) % 4 != 3}
                    lmsg = serialize_message(encode_marker_lights(shown, stamp, "map", positions=positions))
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
        traffic = GridTraffic(m, vehicles, seed=seed, t0=t_ns / NS, n_pedestrians=pedestrians)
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
                    res.labels.append(time_labels(r.predictions))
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


def time_labels(pred) -> float:
    """Seconds the cycle's interaction labels take (``Predictions.edge_scores`` on a copy of
    ``pred`` without its computed labels: the decision rule of the node's model, run once)."""
    fresh = replace(pred)
    t0 = time.perf_counter()
    fresh.edge_scores
    return time.perf_counter() - t0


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
    info = read_info(bag)
    params: Dict[str, object] = {"model_path": model, "map_path": resolve_map(bag, None, info),
                                 "torch_threads": int(threads), "map_encoder_precision": precision,
                                 "inference_backend": backend}
    if info.get("ego_track_id") is not None:
        params["ego_id"] = str(info["ego_track_id"])
    duration, n = bag_duration(bag, [TOPIC_OBJECTS, TOPIC_LIGHTS])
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

