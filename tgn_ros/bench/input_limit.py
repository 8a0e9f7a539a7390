"""``tgn bench-input-limit``: the node's cycles while oversized and other bad objects messages arrive.

    tgn bench-input-limit [--model M] [--vehicles 64] [--phases crowd,non_finite,...] [--crowd 10000]
                          [--every 2.0] [--block 8] [--rounds 1] [--warmup 6] [--input-hz 10]
                          [--threads 1] [--node-param NAME:=VALUE ...] [--domain-id N]
                          [--logs DIR] [--out FILE.md]

Two processes, as ``tgn bench-latency`` runs them (``tgn_ros.bench.node_process``, their own
``ROS_DOMAIN_ID``): the node, ``python -m tgn_ros.ros`` (``tgn_node``: its own cycle timer at
2 Hz on the system clock, ``torch_threads`` = ``--threads``, ``NODE_PARAMS``, then the
``--node-param`` ones, every other parameter at its default), and the probe, ``python -m
tgn_ros.bench.ros.bad_input_probe``, which sends the input over DDS and records the outputs.  The input (``tgn_ros.bench.bad_input_schedule``): ``GridTraffic``
(``--vehicles`` valid vehicles on ``builtin_scene.grid_map`` with 16 lights; objects and lights
at ``--input-hz``); after ``--warmup`` seconds, blocks of ``--block`` seconds alternate: a clean
block, a bad-input block of the first phase, a clean block, one of the next phase, ...
(``--rounds`` times through ``--phases``), so every phase runs beside clean blocks under the
same machine load.  Phases: ``crowd`` (one ``--crowd``-marker objects message every
``--every`` s), ``non_finite``, ``implausible_size``, ``lagging_clock`` (a sender 2 s behind),
``burst`` (10 junk messages per valid frame); the schedule module says what each sends.

Per block kind it reports: cycle time (the node's ``time.total`` of ``/diagnostics``) p50 / p95
/ max; cycle lateness (the probe's DDS reception time of the trajectories minus the node timer's
tick the cycle belongs to: the delay an output subscriber sees, including time the executor
spent on other callbacks before the cycle started; the ticks are the period grid of the cycle
stamps, placed at the earliest cycle start); the share of outputs that carry every valid
vehicle (every vehicle of the input frame published at least 0.2 s before the cycle and still
present in the newest frame); the cycles with a non-finite number in their trajectories,
interactions or light states.  The node's drop counters at the end are listed
(``objects.message_too_large``, ``objects.decode.non_finite``, ...).

``NODE_PARAMS`` holds ``qos_reliability:=reliable``: the probe publishes RELIABLE, and with the
node's default BEST_EFFORT subscription Fast DDS loses a large message between processes
whenever one of its UDP fragments is lost (1 of 13 messages of 2.2 MB, 10,000 markers,
arrived; the node counts ``qos.objects.messages_lost``), so the node would see the
oversized messages this benchmark is about (hardly ever).

Goals (PASS / MISS): crowd blocks cycle time p95 < 100 ms; every valid vehicle in >= 95 % of the
outputs of every bad-input phase; no non-finite prediction.
"""
from __future__ import annotations

import argparse
import bisect
import os
import sys
import tempfile
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Set

import numpy as np

from ..scene.builtin_scene import grid_map
from ..scene.grid_traffic import grid_for_elements
from ..scene.map_format import save_map
from .bad_input_schedule import CLEAN, NS, PHASES
from .latency_report import diag_counter, percentile
from .node_measure import machine_noise
from .node_process import node_command, ros_env, run_domain, run_node_and_probe

GOAL_P95_MS = 100.0
GOAL_PRESENT = 0.95
VALID_AGE_S = 0.2  # a vehicle counts as valid when in the input this long before the cycle (and still)
NODE_PARAMS = ("qos_reliability:=reliable",)  # the oversized messages arrive (module docstring)
DROP_COUNTERS = ("objects.messages", "qos.objects.messages_lost", "objects.message_too_large", "objects.stale",
                 "objects.decode.non_finite", "objects.implausible_position", "objects.implausible_size",
                 "objects.stamp_skew", "objects.expired", "cycle_overruns", "cycle_errors")


@dataclass
class BlockStats:
    cycle_ms: List[float] = field(default_factory=list)
    late_ms: List[float] = field(default_factory=list)
    complete: List[bool] = field(default_factory=list)
    non_finite: int = 0  # cycles with a non-finite number in their predictions
    sent: int = 0        # bad-input messages sent

    def present_share(self) -> float:
        return float(np.mean(self.complete)) if self.complete else float("nan")


def timer_ticks(stamps: Sequence[int], period_ns: int) -> List[int]:
    """The timer tick (ns) each cycle stamp belongs to: the grid of ``period_ns`` through the
    earliest start relative to the grid (a cycle starts at its tick or later, up to half a
    period)."""
    if not stamps:
        return []
    ref = int(stamps[0])
    offs = [((int(s) - ref + period_ns // 2) % period_ns) - period_ns // 2 for s in stamps]
    grid = ref + min(offs)
    return [grid + ((int(s) - grid) // period_ns) * period_ns for s in stamps]


def block_stats(probe: dict, phases: Sequence[str]) -> Dict[str, object]:
    """The probe's records (``tgn_ros.bench.ros.bad_input_probe``) -> {"stats": {kind: BlockStats},
    "counters": the node's last /diagnostics values of ``DROP_COUNTERS``}."""
    frames = probe["frames"]
    stamps = [int(f[0]) for f in frames]
    stats = {k: BlockStats() for k in (CLEAN,) + tuple(phases)}
    for f in frames:
        if f[2] not in (None, CLEAN):
            stats[f[2]].sent += int(f[3])
    ids = [frozenset(f[4]) for f in frames]

    def frame_at(stamp_ns: int) -> int:
        """Index of the newest frame at or before ``stamp_ns`` (-1: none)."""
        return bisect.bisect_right(stamps, stamp_ns) - 1

    def valid_ids(stamp_ns: int) -> Set[str]:
        new, old = frame_at(stamp_ns), frame_at(stamp_ns - int(VALID_AGE_S * NS))
        return set() if old < 0 else set(ids[old] & ids[new])

    diags = {d["stamp_ns"]: d["values"] for d in probe["diagnostics"]}
    period = next((float(v["period"]) for v in diags.values() if "period" in v), 0.5)
    outs = [o for o in probe["outputs"] if o["stamp_ns"] <= int(probe["end_ns"])]
    ticks = timer_ticks([o["stamp_ns"] for o in outs], int(round(period * NS)))
    for o, tick in zip(outs, ticks):
        k = frame_at(o["stamp_ns"])
        kind = frames[k][2] if k >= 0 else None
        if kind is None:
            continue
        st = stats[kind]
        values = diags.get(o["stamp_ns"], {})
        if "time.total" in values:
            st.cycle_ms.append(1000.0 * float(values["time.total"]))
        st.late_ms.append((o["received_ns"] - tick) / 1e6)
        want = valid_ids(o["stamp_ns"])
        st.complete.append(bool(want) and want <= set(o["ids"]))
        if not o["finite"]:
            st.non_finite += 1
    last = probe["diagnostics"][-1]["values"] if probe["diagnostics"] else {}
    return {"stats": stats, "counters": {k: diag_counter(last, k) for k in DROP_COUNTERS}}


def run(model: str, map_path: str, vehicles: int, crowd: int, every: float, block: float,
        phases: Sequence[str], rounds: int, warmup: float, input_hz: float, threads: int, log_dir: str,
        domain: int, seed: int = 0, node_params: Sequence[str] = ()) -> Dict[str, object]:
    """One run (module docstring) -> ``block_stats`` of it; RuntimeError when the node or the
    probe failed."""
    node_cmd = node_command([f"map_path:={map_path}", f"torch_threads:={int(threads)}"]
                            + ([f"model_path:={model}"] if model else []) + list(NODE_PARAMS) + list(node_params))
    result = os.path.join(log_dir, "probe.json")
    probe_cmd = [sys.executable, "-m", "tgn_ros.bench.ros.bad_input_probe", "--map", map_path, "--out", result,
                 "--vehicles", str(vehicles), "--phases", ",".join(phases), "--crowd", str(crowd),
                 "--every", str(every), "--block", str(block), "--rounds", str(rounds), "--warmup", str(warmup),
                 "--input-hz", str(input_hz), "--seed", str(seed)]
    seconds = warmup + 2 * len(phases) * rounds * block
    data, error = run_node_and_probe(node_cmd, probe_cmd, ros_env(domain), os.path.join(log_dir, "node.log"),
                                     os.path.join(log_dir, "probe.log"), result, seconds + 240.0)
    if error:
        raise RuntimeError(error)
    return block_stats(data, phases)


def report(res: Dict[str, object], meta: Dict[str, str]) -> str:
    stats: Dict[str, BlockStats] = res["stats"]
    c = res["counters"]
    bad = [k for k in stats if k != "clean"]
    lines = ["# Bad input over DDS: cycle time and valid actors", "",
             f"Command: `{meta['command']}`", "",
             f"Model {meta['model']}; {meta['vehicles']} valid vehicles at {meta['input_hz']} Hz on a grid map with "
             f"16 lights. Blocks of {meta['block']} s alternate: clean, then a bad-input phase ({', '.join(bad)}), "
             f"{meta['rounds']} round(s), after {meta['warmup']} s of warm-up; crowd = one {meta['crowd']}-marker "
             f"objects message every {meta['every']} s. The node (`python -m tgn_ros.ros`, torch_threads "
             f"{meta['threads']}, {meta['node_params']}) and the probe sending the input and receiving "
             f"the outputs over DDS in two processes; node timer at 2 Hz on the system clock.", "",
             f"Machine: {meta['machine']}; load average {meta['load_before']} before, {meta['load_after']} after; "
             f"{meta['noise']}.", "",
             "Node counters: " + ", ".join(f"{k} {c.get(k, 0)}" for k in DROP_COUNTERS) + ".", "",
             "| blocks | bad messages sent | cycles | cycle time p50 / p95 / max (ms) | lateness p50 / p95 / max (ms) | "
             "outputs with every valid vehicle | cycles with non-finite predictions |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for name, st in stats.items():
        lines.append(f"| {name} | {st.sent} | {len(st.cycle_ms)} | {percentile(st.cycle_ms, 50):.1f} / "
                     f"{percentile(st.cycle_ms, 95):.1f} / {max(st.cycle_ms, default=float('nan')):.1f} | "
                     f"{percentile(st.late_ms, 50):.1f} / {percentile(st.late_ms, 95):.1f} / "
                     f"{max(st.late_ms, default=float('nan')):.1f} | {100 * st.present_share():.1f} % | "
                     f"{st.non_finite} |")
    lines += ["", "| goal | value | |", "|---|---:|---|"]
    if "crowd" in stats:
        p95 = percentile(stats["crowd"].cycle_ms, 95)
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
    ap.add_argument("--model", default="", help="model file (default: the node's shipped model)")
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
    ap.add_argument("--node-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="an extra node parameter (repeatable), e.g. qos_reliability:=reliable")
    ap.add_argument("--domain-id", type=int, default=0, help="ROS domain of the run (default: from the pid)")
    ap.add_argument("--logs", default="", help="keep the node / probe logs and the probe's JSON here")
    ap.add_argument("--out", default="", help="also write the report to this file")
    args = ap.parse_args(argv)
    phases = [p for p in args.phases.split(",") if p]
    unknown = [p for p in phases if p not in PHASES]
    if unknown or not phases:
        print(f"tgn bench-input-limit: error: --phases: unknown {unknown or 'none given'}; "
              f"choose from {', '.join(PHASES)}", file=sys.stderr)
        return 2
    if args.vehicles < 1 or args.crowd < 1 or args.every <= 0 or args.block <= 0 or args.rounds < 1 \
            or args.input_hz <= 0 or args.warmup < 0 or args.threads < 1:
        print("tgn bench-input-limit: error: sizes, periods, --rounds and --threads must be positive", file=sys.stderr)
        return 2
    if args.model and not os.path.isfile(args.model):
        print(f"tgn bench-input-limit: error: model {args.model!r} not found", file=sys.stderr)
        return 2
    if any(":=" not in p for p in args.node_param):
        print("tgn bench-input-limit: error: --node-param takes NAME:=VALUE", file=sys.stderr)
        return 2
    domain = run_domain(args.domain_id or 1 + (os.getpid() * 7) % 99, 0)
    with tempfile.TemporaryDirectory(prefix="tgn_bench_limit_") as tmp:
        log_dir = args.logs or tmp
        os.makedirs(log_dir, exist_ok=True)
        map_path = os.path.join(tmp, "grid.map.json.gz")
        save_map(grid_map(*grid_for_elements(16)), map_path)
        meta = {"command": "tgn bench-input-limit " + " ".join(argv if argv is not None else sys.argv[1:]),
                "model": "shipped" if not args.model else os.path.basename(args.model),
                "vehicles": args.vehicles, "crowd": args.crowd, "every": f"{args.every:g}",
                "block": f"{args.block:g}", "rounds": args.rounds, "warmup": f"{args.warmup:g}",
                "input_hz": f"{args.input_hz:g}", "threads": args.threads,
                "node_params": ", ".join(f"`{p}`" for p in NODE_PARAMS + tuple(args.node_param)),
                "machine": f"{os.cpu_count()} CPU cores",
                "noise": machine_noise(), "load_before": _load()}
        try:
            res = run(os.path.abspath(args.model) if args.model else "", map_path, args.vehicles, args.crowd,
                      args.every, args.block, phases, args.rounds, args.warmup, args.input_hz, args.threads,
                      log_dir, domain, args.seed, args.node_param)
        except RuntimeError as exc:
            print(f"tgn bench-input-limit: error: {exc}", file=sys.stderr)
            return 1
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
