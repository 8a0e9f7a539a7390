"""``tgn bench-input-limit``: the node's cycles while oversized and other bad objects messages arrive.

    tgn bench-input-limit [--model M] [--vehicles 64] [--phases crowd,non_finite,...] [--crowd 10000]
                          [--every 2.0] [--block 8] [--rounds 1] [--warmup 6] [--input-hz 10]
                          [--threads 1] [--out FILE.md]

A ``TgnNode`` runs in a ``SimTimeSession`` with its own cycle timer (``timer=True``, the
executor spinning in a background thread, as ``tgn replay --realtime``): the simulated clock
follows the wall clock and every input goes over DDS to the node's subscriptions, so a message
that costs the executor time delays the cycles as it would in the live node.  Scene:
``grid_traffic.GridTraffic`` (``--vehicles`` valid vehicles on ``builtin_scene.grid_map`` with 16
lights; objects and lights at ``--input-hz``).  After ``--warmup`` seconds the run alternates
blocks of ``--block`` seconds: a clean block, a bad-input block of the first phase, a clean
block, one of the next phase, ... (``--rounds`` times through ``--phases``), so every phase
runs beside clean blocks under the same machine load.  Every message is serialized before the
run starts, so the sender (in the same process) only publishes bytes and the clock and adds
little Python work beside the node's.  Bad input, on the objects topic beside
the valid messages, other track ids:

* ``crowd``: one objects message of ``--crowd`` markers (a 100 x 100 grid of cars, published as
  CDR bytes, the same bytes each time) every ``--every`` seconds;
* ``non_finite``: with every valid frame, a message of cars at x = NaN, inf, 1e300 and y = -1e12;
* ``implausible_size``: with every valid frame, cars 1e9 m and 60 m long;
* ``lagging_clock``: with every valid frame, a second sender's cars stamped 2 s behind the clock;
* ``burst``: with every valid frame, 10 one-car messages (NaN pose): 100 Hz of junk that competes
  with the valid frames for the input queue.

Per block kind it reports: cycle time (the node's ``time.total`` of ``/diagnostics``) p50 / p95
/ max; cycle lateness (wall time when the cycle's outputs were handed on minus the wall time at
which the simulated clock reached the cycle's boundary: the delay an output subscriber sees,
including time the executor spent on other callbacks) p50 / p95 / max; and the share of
outputs that carry every valid vehicle (every vehicle of the input frame published at least
0.2 s before the cycle and still present in the newest frame); the cycles with a non-finite
number in their predictions.  The node's drop counters are listed (``objects.message_too_large``,
``objects.non_finite``, ...).

Goals (PASS / MISS): crowd blocks cycle time p95 < 100 ms; every valid vehicle in >= 95 % of the
outputs of every bad-input phase; no non-finite prediction.
"""
from __future__ import annotations

import argparse
import bisect
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Set

import numpy as np

from msg_adapters.lights import encode_marker_lights
from msg_adapters.objects import encode_marker_objects
from msg_adapters.outputs import serialize as serialize_message

from ..allocator import keep_freed_memory
from ..builtin_scene import grid_map
from ..grid_traffic import GridTraffic, grid_for_elements
from ..map_format import load_map, save_map
from ..ros import SimTimeSession, StartupError, freeze_startup_objects
from ..types import LightState, ObjectObservation
from .bench_node import default_model_path
from .bench_node_measure import machine_noise

NS = 1_000_000_000
GOAL_P95_MS = 100.0
GOAL_PRESENT = 0.95
DROP_COUNTERS = ("objects.messages", "objects.message_too_large", "objects.stale", "objects.decode.non_finite",
                 "objects.implausible_position", "objects.implausible_size", "objects.stamp_skew",
                 "objects.expired", "cycle_overruns", "cycle_errors")
PHASES = ("crowd", "non_finite", "implausible_size", "lagging_clock", "burst")
CLOCK_STEP_S = 0.01  # the simulated clock is published every 10 ms of wall time


@dataclass
class BlockStats:
    cycle_ms: List[float] = field(default_factory=list)
    late_ms: List[float] = field(default_factory=list)
    complete: List[bool] = field(default_factory=list)
    non_finite: int = 0  # cycles with a non-finite number in their predictions
    sent: int = 0        # bad-input messages sent

    def pct(self, vals: List[float], q: float) -> float:
        return float(np.percentile(vals, q)) if vals else float("nan")

    def present_share(self) -> float:
        return float(np.mean(self.complete)) if self.complete else float("nan")


def crowd_message(n: int, stamp: float, x0: float, y0: float, first_id: int = 1_000_000) -> bytes:
    """CDR bytes of one MarkerArray with ``n`` cars on a 2 m grid from (x0, y0)."""
    side = max(1, int(np.ceil(np.sqrt(n))))
    obs = [ObjectObservation(str(first_id + k), "car", stamp, x0 + 2.0 * (k % side), y0 + 2.0 * (k // side), 0.0)
           for k in range(n)]
    return serialize_message(encode_marker_objects(obs, stamp, "map"))


def _cars(xs, ys, stamp: float, first_id: int, length: float = 4.5) -> List[ObjectObservation]:
    return [ObjectObservation(str(first_id + k), "car", stamp, float(x), float(y), 0.0, length, 1.8)
            for k, (x, y) in enumerate(zip(xs, ys))]


def bad_messages(phase: str, stamp: float, x0: float, y0: float) -> list:
    """The bad-input messages of ``phase`` sent with one valid frame at ``stamp`` (not ``crowd``)."""
    if phase == "non_finite":
        return [encode_marker_objects(_cars([math.nan, math.inf, 1e300, x0], [y0, y0, y0, -1e12], stamp, 900_000),
                                      stamp, "map")]
    if phase == "implausible_size":
        return [encode_marker_objects(_cars([x0], [y0], stamp, 910_000, length=1e9)
                                      + _cars([x0 + 10.0], [y0], stamp, 910_001, length=60.0), stamp, "map")]
    if phase == "lagging_clock":
        return [encode_marker_objects(_cars([x0 + 4.0 * k for k in range(5)], [y0] * 5, stamp - 2.0, 920_000),
                                      stamp - 2.0, "map")]
    if phase == "burst":
        return [encode_marker_objects(_cars([math.nan], [y0], stamp, 930_000 + k), stamp, "map") for k in range(10)]
    raise ValueError(f"unknown phase {phase!r}; one of {', '.join(PHASES)}")


def _finite(pred) -> bool:
    return all(np.isfinite(np.asarray(a, np.float64)).all()
               for a in (pred.positions, pred.velocities, pred.edge_probs, pred.light_probs))


def schedule(m, vehicles: int, crowd: int, every: float, block: float, phases: Sequence[str], rounds: int,
             warmup: float, input_hz: float, seed: int, t0_ns: int) -> List[tuple]:
    """Every input frame of a run, serialized before it starts (the sender then only publishes
    bytes): ``(t_ns, kind, valid ids, [("objects" | "lights", CDR bytes), ...])``; kind None
    during the warm-up."""
    blocks = 2 * len(phases) * rounds
    xmin, ymin, _, _ = m.bounds()
    positions = {int(e.id): (float(e.position[0]), float(e.position[1])) for e in m.elements}
    step_ns = int(round(NS / input_hz))
    end_ns = t0_ns + int((warmup + block * blocks) * NS)
    traffic = GridTraffic(m, vehicles, seed=seed, t0=t0_ns / NS)
    out: List[tuple] = []
    next_crowd = None
    t_ns = t0_ns
    while t_ns <= end_ns:
        stamp = t_ns / NS
        rel = stamp - t0_ns / NS - warmup
        i = int(rel // block)
        kind = None if rel < 0 else (phases[(i // 2) % len(phases)] if i % 2 == 1 else "clean")
        obs = traffic.observations()
        shown = {lid: LightState(v) for lid, v in traffic.light_states(stamp).items() if (lid - 1) % 4 != 3}
        msgs = [("objects", serialize_message(encode_marker_objects(obs, stamp, "map", ended=traffic.ended))),
                ("lights", serialize_message(encode_marker_lights(shown, stamp, "map", positions=positions)))]
        if kind == "crowd":
            if next_crowd is None or t_ns >= next_crowd:
                msgs.append(("objects", crowd_message(crowd, stamp, xmin, ymin)))  # current: not stale
                next_crowd = t_ns + int(every * NS)
        else:
            next_crowd = None
            if kind not in (None, "clean"):
                msgs += [("objects", serialize_message(b)) for b in bad_messages(kind, stamp, xmin + 5.0, ymin + 5.0)]
        out.append((t_ns, kind, frozenset(o.track_id for o in obs), msgs))
        traffic.step(step_ns / NS)
        t_ns += step_ns
    return out


def run(model: str, map_path: str, vehicles: int, crowd: int, every: float, block: float,
        phases: Sequence[str], rounds: int, warmup: float, input_hz: float, threads: int,
        seed: int = 0) -> Dict[str, object]:
    """One run (module docstring) -> {"stats": {kind: BlockStats}, "counters": {...}}."""
    m = load_map(map_path)
    t0_ns = 1000 * NS
    frames = schedule(m, vehicles, crowd, every, block, phases, rounds, warmup, input_hz, seed, t0_ns)
    stamps = [f[0] for f in frames]
    kinds = {f[0]: f[1] for f in frames}
    end_ns = stamps[-1]
    session = SimTimeSession({"model_path": model, "map_path": map_path, "torch_threads": int(threads)},
                             timer=True, node_name="tgn_node")
    stats = {k: BlockStats() for k in ("clean",) + tuple(phases)}
    try:
        node = session.node
        freeze_startup_objects()
        topic_obj, topic_lights = sorted(session.input_topics, key=lambda t: "traffic_lights" in t)
        topics = {"objects": topic_obj, "lights": topic_lights}
        diag_topic = node.pub_diagnostics.topic_name
        start = {"wall": None}

        def frame_at(stamp_ns: int) -> int:
            """Index of the newest frame at or before ``stamp_ns`` (-1: none)."""
            return bisect.bisect_right(stamps, stamp_ns) - 1

        def valid_ids(stamp_ns: int) -> Set[str]:
            new, old = frame_at(stamp_ns), frame_at(stamp_ns - int(0.2 * NS))
            return set() if old < 0 else set(frames[old][2] & frames[new][2])

        def record(res) -> None:
            wall = time.monotonic()
            k = frame_at(res.stamp_ns)
            kind = kinds[stamps[k]] if k >= 0 else None
            if kind is None or start["wall"] is None or res.stamp_ns > end_ns:
                return
            st = stats[kind]
            diag = {kv.key: kv.value for kv in res.messages[diag_topic].status[0].values}
            if "time.total" in diag:
                st.cycle_ms.append(1000.0 * float(diag["time.total"]))
            boundary_wall = start["wall"] + (res.stamp_ns - t0_ns) / NS
            st.late_ms.append(1000.0 * (wall - boundary_wall))
            want = valid_ids(res.stamp_ns)
            got = set(res.predictions.actor_ids) if res.predictions is not None else set()
            st.complete.append(bool(want) and want <= got)
            if res.predictions is not None and not _finite(res.predictions):
                st.non_finite += 1

        node.cycle_listeners.append(record)
        session.spin_in_background()
        session.publish_clock(t0_ns)
        time.sleep(0.2)
        start["wall"] = time.monotonic()
        for t_ns, kind, _, msgs in frames + [(end_ns + NS, None, None, [])]:
            # the clock follows the wall clock up to the next input frame
            while True:
                sim = t0_ns + int((time.monotonic() - start["wall"]) * NS)
                if sim >= t_ns:
                    break
                session.publish_clock(sim)
                time.sleep(min(CLOCK_STEP_S, (t_ns - sim) / NS))
            session.publish_clock(t_ns)
            for key, data in msgs:
                session.publish_input(topics[key], data)
            if kind not in (None, "clean"):
                stats[kind].sent += len(msgs) - 2
        time.sleep(0.5)
        counters = node.counters()
    finally:
        session.close()
    return {"stats": stats, "counters": counters}


def report(res: Dict[str, object], meta: Dict[str, str]) -> str:
    stats: Dict[str, BlockStats] = res["stats"]
    c = res["counters"]
    bad = [k for k in stats if k != "clean"]
    lines = ["# Bad input over DDS: cycle time and valid actors", "",
             f"Command: `{meta['command']}`", "",
             f"Model {meta['model']}; {meta['vehicles']} valid vehicles at {meta['input_hz']} Hz on a grid map with "
             f"16 lights. Blocks of {meta['block']} s alternate: clean, then a bad-input phase ({', '.join(bad)}), "
             f"{meta['rounds']} round(s), after {meta['warmup']} s of warm-up; crowd = one {meta['crowd']}-marker "
             f"objects message every {meta['every']} s. Node timer on the simulated clock, which follows the wall "
             f"clock; inputs over DDS.", "",
             f"Machine: {meta['machine']}; load average {meta['load_before']} before, {meta['load_after']} after; "
             f"{meta['noise']}.", "",
             "Node counters: " + ", ".join(f"{k} {c.get(k, 0)}" for k in DROP_COUNTERS) + ".", "",
             "| blocks | bad messages sent | cycles | cycle time p50 / p95 / max (ms) | lateness p50 / p95 / max (ms) | "
             "outputs with every valid vehicle | cycles with non-finite predictions |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for name, st in stats.items():
        lines.append(f"| {name} | {st.sent} | {len(st.cycle_ms)} | {st.pct(st.cycle_ms, 50):.1f} / "
                     f"{st.pct(st.cycle_ms, 95):.1f} / {max(st.cycle_ms, default=float('nan')):.1f} | "
                     f"{st.pct(st.late_ms, 50):.1f} / {st.pct(st.late_ms, 95):.1f} / "
                     f"{max(st.late_ms, default=float('nan')):.1f} | {100 * st.present_share():.1f} % | "
                     f"{st.non_finite} |")
    lines += ["", "| goal | value | |", "|---|---:|---|"]
    if "crowd" in stats:
        p95 = stats["crowd"].pct(stats["crowd"].cycle_ms, 95)
        lines.append(f"| crowd blocks: cycle time p95 < {GOAL_P95_MS:g} ms | {p95:.1f} ms | "
                     f"{'PASS' if p95 < GOAL_P95_MS else 'MISS'} |")
    for name in bad:
        share = stats[name].present_share()
        lines.append(f"| {name}: every valid vehicle in >= {100 * GOAL_PRESENT:g} % of the outputs | "
                     f"{100 * share:.1f} % | {'PASS' if share >= GOAL_PRESENT else 'MISS'} |")
    nf = sum(st.non_finite for st in stats.values())
    lines += [f"| no non-finite prediction | {nf} cycles | {'PASS' if nf == 0 else 'MISS'} |", ""]
    return "\n".join(lines)


def _load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="tgn bench-input-limit", description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="", help="model file (default: the shipped model)")
    ap.add_argument("--vehicles", type=int, default=64)
    ap.add_argument("--crowd", type=int, default=10000, help="markers in each oversized message")
    ap.add_argument("--every", type=float, default=2.0, help="seconds between oversized messages in crowd blocks")
    ap.add_argument("--phases", default=",".join(PHASES), help=f"bad-input phases (default {','.join(PHASES)})")
    ap.add_argument("--block", type=float, default=8.0, help="seconds per block")
    ap.add_argument("--rounds", type=int, default=1, help="times through the phases (each beside a clean block)")
    ap.add_argument("--warmup", type=float, default=6.0, help="seconds before the first block")
    ap.add_argument("--input-hz", type=float, default=10.0)
    ap.add_argument("--threads", type=int, default=1, help="torch_threads of the node")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="", help="also write the report to this file")
    args = ap.parse_args(argv)
    phases = [p for p in args.phases.split(",") if p]
    unknown = [p for p in phases if p not in PHASES]
    if unknown or not phases:
        print(f"tgn bench-input-limit: error: --phases: unknown {unknown or 'none given'}; "
              f"choose from {', '.join(PHASES)}", file=sys.stderr)
        return 2
    if args.vehicles < 1 or args.crowd < 1 or args.every <= 0 or args.block <= 0 or args.rounds < 1 \
            or args.input_hz <= 0:
        print("tgn bench-input-limit: error: sizes, periods and --rounds must be positive", file=sys.stderr)
        return 2
    keep_freed_memory()  # as tgn_node's main() does
    model = args.model or default_model_path()
    if not os.path.isfile(model):
        print(f"tgn bench-input-limit: error: model {model!r} not found", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="tgn_bench_limit_") as tmp:
        map_path = os.path.join(tmp, "grid.map.json.gz")
        save_map(grid_map(*grid_for_elements(16)), map_path)
        meta = {"command": "tgn bench-input-limit " + " ".join(argv if argv is not None else sys.argv[1:]),
                "model": "shipped" if not args.model else os.path.basename(model),
                "vehicles": args.vehicles, "crowd": args.crowd, "every": f"{args.every:g}",
                "block": f"{args.block:g}", "rounds": args.rounds, "warmup": f"{args.warmup:g}",
                "input_hz": f"{args.input_hz:g}", "machine": f"{os.cpu_count()} CPU cores",
                "noise": machine_noise(), "load_before": _load()}
        try:
            res = run(model, map_path, args.vehicles, args.crowd, args.every, args.block, phases, args.rounds,
                      args.warmup, args.input_hz, args.threads, args.seed)
        except StartupError as exc:
            print(f"tgn bench-input-limit: error: {exc}", file=sys.stderr)
            return 2
        meta["load_after"] = _load()
    text = report(res, meta)
    print(text)
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
