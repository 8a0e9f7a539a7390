"""``tgn bench-latency``: end-to-end latency of the prediction node over DDS, measured in another
process, on a quiet machine and with one core busy.

    tgn bench-latency [--vehicles 64,512] [--loads quiet,busy] [--cycle-trigger timer,objects]
                      [--seconds 30] [--warmup 4]
                      [--input-hz 10] [--elements 16] [--seed 0] [--model M]
                      [--node-param NAME:=VALUE ...] [--domain-id N] [--logs DIR]
                      [--report results/bench_latency.md]

Per vehicle count, load and cycle trigger (the node's ``cycle_trigger``: ``timer``, ``objects``;
the two run back to back, so they see the same machine), one run with fresh processes:

1. the map: ``builtin_scene.grid_map`` with at least ``--elements`` traffic lights (saved into a
   temporary folder);
2. ``busy`` load only: a busy loop in its own process, pinned to one core
   (``os.sched_setaffinity``, the highest core this process may use), from before the node starts
   until the run ends; the node and the probe are not pinned;
3. the node: ``python -m tgn_ros.ros --ros-args -p map_path:=... -p cycle_trigger:=... [-p
   model_path:=--model] [-p --node-param ...]`` (the ``tgn_node`` entry point; every other
   parameter at its default: 2 Hz, inputs BEST_EFFORT, outputs RELIABLE), its own process;
4. the probe: ``python -m tgn_ros.bench.ros.latency_probe`` (``tgn_ros.bench.ros.latency_probe``: GridTraffic
   inputs at ``--input-hz`` over DDS, ``--warmup`` s then ``--seconds`` s measured, the outputs
   and ``/diagnostics`` recorded with their DDS reception times; the traffic frames are
   computed by the first run of a vehicle count and read by the others), its own process.

Both ROS processes get a ``ROS_DOMAIN_ID`` of their own per run (``--domain-id`` + run index, by
default derived from this process's id, in 1..99) and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``,
so parallel runs and other ROS graphs do not mix.  While the probe runs, this process samples the
node's and the probe's CPU time (``/proc/<pid>/stat``) and the node's RSS (``VmRSS``) every
``node_process.TICK_S`` s.  The node is stopped with SIGINT after the probe ends.

What is measured, from the probe's records (``tgn_ros.bench.latency_report``): per output, the
probe's DDS reception time minus the output's header stamp (the node clock at the cycle start:
``cycle stamp -> received``) and minus the stamp of the newest input the cycle used (``input
stamp -> received``); the output rate; the node's cycle time (``time.total``) and overrun counter
from ``/diagnostics``; the first-half against the second-half p95 (pile-up); the node's CPU % and
RSS; the objects messages the node skipped unread behind newer ones (``objects.stale`` +
``objects.coalesced``).  Goals (PASS / MISS), per
trigger: 64 vehicles p95 <= 60 ms on both loads; 512 vehicles output rate >= 1.5 Hz, every
overrun counted, no pile-up.  The report (Markdown, with the machine load from
``os.getloadavg`` at the start and the end) is printed and written to ``--report``.

Linux only (``/proc``, ``sched_setaffinity``).
"""
from __future__ import annotations

import argparse
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from typing import List, Optional, Tuple

import torch

from ..model.backend import load_for_backend
from ..model.export import ModelLoadError
from ..paths import DEFAULT_MODEL, display_path, package_data_path
from ..ros.allocator import proc_rss_mib
from ..ros.cycle_trigger import TRIGGERS
from ..scene.builtin_scene import grid_map
from ..scene.grid_traffic import grid_for_elements
from ..scene.map_format import save_map
from .latency_report import RunStats, Sample, report, run_stats
from .node import int_list
from .node_measure import machine_noise
from .node_process import node_command, ros_env, run_domain, run_node_and_probe, stop_process
from .node_report import write_report
from .soak import proc_cpu_s

LOADS = ("quiet", "busy")
BUSY_LOOP = "import os, sys\nos.sched_setaffinity(0, {int(sys.argv[1])})\nwhile True:\n    pass\n"


def run_once(vehicles: int, load: str, trigger: str, map_path: str, model: str, args, domain: int,
             log_dir: str) -> RunStats:
    """One run (module docstring) -> its figures (``RunStats.error`` set when it failed)."""
    env = ros_env(domain)
    tag = f"{vehicles}_{load}_{trigger}"
    node_log, probe_log = os.path.join(log_dir, f"node_{tag}.log"), os.path.join(log_dir, f"probe_{tag}.log")
    result = os.path.join(log_dir, f"probe_{tag}.json")
    node_cmd = node_command([f"map_path:={map_path}", f"cycle_trigger:={trigger}"]
                            + ([f"model_path:={model}"] if model else []) + list(args.node_param))
    probe_cmd = [sys.executable, "-m", "tgn_ros.bench.ros.latency_probe", "--map", map_path, "--vehicles", str(vehicles),
                 "--seconds", str(args.seconds), "--warmup", str(args.warmup), "--input-hz", str(args.input_hz),
                 "--seed", str(args.seed), "--out", result,
                 "--plan-cache", os.path.join(os.path.dirname(map_path), f"traffic_{vehicles}.json")]
    samples: List[Sample] = []

    def sample(node_pid: int, probe_pid: int) -> None:
        samples.append(Sample(time.time_ns(), proc_cpu_s(node_pid), proc_rss_mib(node_pid), proc_cpu_s(probe_pid)))

    busy = None
    try:
        if load == "busy":
            busy = subprocess.Popen([sys.executable, "-c", BUSY_LOOP, str(max(os.sched_getaffinity(0)))])
        data, error = run_node_and_probe(node_cmd, probe_cmd, env, node_log, probe_log, result,
                                         args.warmup + args.seconds + 180.0, tick=sample)
    finally:
        stop_process(busy, signal.SIGKILL, 5.0)
    st = run_stats(vehicles, load, data, samples, error, trigger=trigger)
    return st


def _subset(choices, what: str):
    def parse(text: str) -> List[str]:
        out = [v.strip() for v in text.split(",") if v.strip()]
        if not out or any(v not in choices for v in out):
            raise argparse.ArgumentTypeError(f"{what} are a comma-separated subset of {','.join(choices)}, "
                                             f"got {text!r}")
        return out
    return parse


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tgn bench-latency", description=__doc__.split("\n\n")[0])
    p.add_argument("--vehicles", type=int_list, default=[64, 512], help="comma-separated counts (64,512)")
    p.add_argument("--loads", type=_subset(LOADS, "loads"), default=list(LOADS),
                   help="quiet, busy or both (quiet,busy)")
    p.add_argument("--cycle-trigger", type=_subset(TRIGGERS, "cycle triggers"), default=list(TRIGGERS),
                   help="the node's cycle_trigger: timer, objects or both (timer,objects)")
    p.add_argument("--seconds", type=float, default=30.0, help="measured seconds per run (30)")
    p.add_argument("--warmup", type=float, default=4.0, help="seconds of input before the measured ones (4)")
    p.add_argument("--input-hz", type=float, default=10.0, help="object / light input rate (10)")
    p.add_argument("--elements", type=int, default=16, help="traffic lights in the grid map, >= (16)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--model", default="", help="model file (default: the node's shipped tgn_ros/data/model.pt)")
    p.add_argument("--node-param", action="append", default=[], metavar="NAME:=VALUE",
                   help="an extra node parameter (repeatable), e.g. cycle_budget:=0.4")
    p.add_argument("--domain-id", type=int, default=0, help="ROS domain of the first run (default: from the pid)")
    p.add_argument("--logs", default="", help="keep the node / probe logs and the probe's JSON here")
    p.add_argument("--report", default="results/bench_latency.md", help="Markdown report (results/bench_latency.md)")
    return p


def main(argv: Optional[List[str]] = None) -> int:
    args = _parser().parse_args(argv)
    if args.seconds <= 0 or args.warmup < 0 or args.input_hz <= 0 or args.elements < 1:
        print("tgn bench-latency: error: --seconds > 0, --warmup >= 0, --input-hz > 0, --elements >= 1 needed",
              file=sys.stderr)
        return 2
    if any(":=" not in p for p in args.node_param):
        print("tgn bench-latency: error: --node-param takes NAME:=VALUE", file=sys.stderr)
        return 2
    if any(p.split(":=", 1)[0].strip() == "cycle_trigger" for p in args.node_param):
        print("tgn bench-latency: error: the cycle trigger is --cycle-trigger, not --node-param", file=sys.stderr)
        return 2
    if not os.path.isdir("/proc/self") or not hasattr(os, "sched_setaffinity"):
        print("tgn bench-latency: error: needs Linux (/proc, sched_setaffinity)", file=sys.stderr)
        return 2
    model = args.model
    if model and not os.path.isfile(model):
        print(f"tgn bench-latency: error: model {model!r} does not exist", file=sys.stderr)
        return 2
    base = args.domain_id or 1 + (os.getpid() * 7) % 99
    load_start = "%.2f %.2f %.2f" % os.getloadavg()
    noise = machine_noise()
    tmp = tempfile.TemporaryDirectory(prefix="tgn_bench_latency_")
    try:
        log_dir = args.logs or tmp.name
        os.makedirs(log_dir, exist_ok=True)
        rows, cols = grid_for_elements(args.elements)
        gm = grid_map(rows, cols)
        map_path = os.path.join(tmp.name, f"{gm.name}.json.gz")
        save_map(gm, map_path)
        runs: List[Tuple[int, str, str]] = [(n, load, trigger) for n in args.vehicles for load in args.loads
                                            for trigger in args.cycle_trigger]
        stats = []
        for i, (n, load, trigger) in enumerate(runs):
            st = run_once(n, load, trigger, map_path, model, args, run_domain(base, i), log_dir)
            stats.append(st)
            print(f"bench-latency: {n} vehicles, {load}, {trigger} trigger: " + (f"error: {st.error}" if st.error else
                  f"{st.outputs} outputs at {st.rate_hz:.2f} Hz, cycle stamp -> received p95 "
                  f"{st.pct('from_cycle', 95):.1f} ms, input stamp -> received p95 {st.pct('from_input', 95):.1f} ms, "
                  f"{st.overruns_counted} overruns"), file=sys.stderr)
        period_ms = 1e3 / args.input_hz
        asked = [p.split(":=", 1)[1].strip() for p in args.node_param
                 if p.split(":=", 1)[0].strip() == "inference_backend"]
        try:  # what the node's inference_backend resolves to for this model (tgn_ros.model.backend)
            _, backend, why = load_for_backend(model or package_data_path(DEFAULT_MODEL), (asked or ["auto"])[-1],
                                               torch.device("cpu"))
            backend_note = f"inference backend {backend} ({why})"
        except (ModelLoadError, ValueError) as exc:
            backend_note = f"inference backend: {exc}"
        meta = {
            "command": " ".join(["tgn bench-latency"] + list(argv if argv is not None else sys.argv[1:])),
            "model": f"`{display_path(model or package_data_path(DEFAULT_MODEL))}`" + ("" if model else " (shipped)"),
            "map": f"grid_map({rows}, {cols}): {len(gm.lanes)} lanes, {len(gm.elements)} traffic lights "
                   "(one per junction hidden in the input)",
            "node": "`python -m tgn_ros.ros` (tgn_node), default parameters"
                    + (", " + ", ".join(f"`{p}`" for p in args.node_param) if args.node_param else "")
                    + "; `cycle_trigger` " + " and ".join(f"`{t}`" for t in args.cycle_trigger) + " (a run each)"
                    + "; " + backend_note,
            "input": f"GridTraffic (seed {args.seed}) at {args.input_hz:g} Hz (period detuned by 1/M, M measured "
                     f"frames: the input phase against the node's timer sweeps one input period), MarkerArray "
                     f"objects and lights, RELIABLE publishers; {args.warmup:g} s warm-up + {args.seconds:g} s "
                     "measured per run",
            "loads": "quiet: nothing added; busy: a busy loop pinned to core "
                     f"{max(os.sched_getaffinity(0))} for the whole run",
            "machine": f"{platform.machine()}, {os.cpu_count()} CPUs; at the start {noise}",
            "load": f"load average {load_start} at the start, " + "%.2f %.2f %.2f at the end" % os.getloadavg(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
        }
        text = report(stats, meta, period_ms)
        print(text)
        if args.report:
            write_report(args.report, text)
            print(f"bench-latency: wrote {args.report}", file=sys.stderr)
        return 0 if all(not st.error for st in stats) else 1
    finally:
        tmp.cleanup()


if __name__ == "__main__":
    sys.exit(main())
