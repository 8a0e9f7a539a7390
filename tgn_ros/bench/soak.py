"""``tgn soak``: memory of the node over a long real-time run (RSS growth).

    tgn soak --out-dir DIR [--duration 3900] [--vehicles 30] [--input-hz 10] [--elements 16]
             [--sample-s 10] [--settle-s 300] [--model M] [--seed 0] [--report results/bench_soak.md]

1. Input: ``grid_traffic.GridTraffic`` (the traffic of ``tgn bench-node``: ``--vehicles`` vehicles on
   ``builtin_scene.grid_map`` with at least ``--elements`` lights, vehicles leaving at the dead
   ends replaced by new ids, one light per junction hidden) recorded for ``--duration`` seconds
   at ``--input-hz`` into ``DIR/soak.mcap`` (MarkerArray objects with DELETE markers for the
   vehicles that left, MarkerArray lights, on the node's input topics), the map beside it as
   ``DIR/soak.map.json.gz`` (the side map ``tgn replay`` picks up).  An existing bag of the same
   settings (``DIR/soak.json``) is reused.
2. Run: ``tgn replay DIR/soak.mcap --out DIR/soak_out.mcap --realtime --no-foxglove --no-progress``
   as a child process (the node's timer on simulated time following the wall clock, inputs
   published over DDS in the replay's private context), its log in ``DIR/replay.log``.
3. Every ``--sample-s`` seconds the child's RSS (``/proc/<pid>/status`` VmRSS) and CPU time
   (``/proc/<pid>/stat`` utime + stime) go to ``DIR/rss.csv`` (flushed per row).  When the child
   ends, the report (``--report``, default ``DIR/soak.md``) gives RSS over time, the growth after
   the first ``--settle-s`` seconds (last sample minus the sample at ``--settle-s``; also the
   spread and the least-squares slope over that span) against the goal (< 5 MiB), the child's
   mean CPU use over that span and its summary line (cycles, overruns, counters).

Linux only (``/proc``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import numpy as np
from tqdm import tqdm

from msg_adapters.bag import BagWriter
from msg_adapters.lights import encode_marker_lights
from msg_adapters.objects import encode_marker_objects

from ..ros.allocator import proc_rss_mib
from ..scene.builtin_scene import grid_map
from ..scene.grid_traffic import GridTraffic, grid_for_elements
from ..scene.map_format import load_map, save_map
from ..types import LightState
from msg_adapters.scenario import TOPIC_LIGHTS, TOPIC_OBJECTS

GOAL_GROWTH_MIB = 5.0
NS = 1_000_000_000
T0_NS = 1000 * NS  # first input stamp of the generated bag


# ----------------------------------------------------------------------------- input
def write_input_bag(bag: str, map_path: str, duration_s: float, vehicles: int, input_hz: float,
                    elements: int, seed: int, progress: bool = True) -> int:
    """Record ``duration_s`` of ``GridTraffic`` at ``input_hz`` into ``bag`` (objects and lights on
    the node's input topics) and its map into ``map_path``; -> number of input frames."""
    rows, cols = grid_for_elements(elements)
    save_map(grid_map(rows, cols), map_path)
    m = load_map(map_path)
    traffic = GridTraffic(m, vehicles, seed=seed, t0=T0_NS / NS)
    positions = {int(e.id): (float(e.position[0]), float(e.position[1])) for e in m.elements}
    step_ns = int(round(NS / input_hz))
    frames = int(math.ceil(duration_s * input_hz))
    with BagWriter(bag) as writer:
        writer.add_topic(TOPIC_OBJECTS, "visualization_msgs/msg/MarkerArray", qos_reliability="best_effort")
        writer.add_topic(TOPIC_LIGHTS, "visualization_msgs/msg/MarkerArray", qos_reliability="best_effort")
        t_ns = T0_NS
        for _ in tqdm(range(frames), desc="soak input", unit="frame", disable=not progress):
            stamp = t_ns / NS
            writer.write(TOPIC_OBJECTS, encode_marker_objects(traffic.observations(), stamp, "map",
                                                              ended=traffic.ended), log_time_ns=t_ns)
            shown = {lid: LightState(s) for lid, s in traffic.light_states(stamp).items() if (lid - 1) % 4 != 3}
            writer.write(TOPIC_LIGHTS, encode_marker_lights(shown, stamp, "map", positions=positions),
                         log_time_ns=t_ns)
            traffic.step(step_ns / NS)
            t_ns += step_ns
    return frames


# ----------------------------------------------------------------------------- sampling
def proc_cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (NaN once it is gone)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


@dataclass
class Sample:
    t_s: float      # seconds since the child started
    rss_mib: float
    cpu_s: float


def read_samples(path: str) -> List[Sample]:
    """Rows of ``rss.csv`` (header ``t_s,rss_mib,cpu_s``)."""
    out = []
    with open(path, encoding="utf-8") as f:
        next(f, None)
        for line in f:
            parts = line.strip().split(",")
            if len(parts) == 3:
                out.append(Sample(float(parts[0]), float(parts[1]), float(parts[2])))
    return out


@dataclass
class Growth:
    settle_rss: float   # MiB at the first sample at or after the settle time
    last_rss: float     # MiB at the last sample
    growth: float       # last - settle
    spread: float       # max - min over [settle, end]
    slope_per_h: float  # least-squares MiB per hour over [settle, end]
    span_s: float       # seconds from the settle sample to the last


def rss_growth(samples: Sequence[Sample], settle_s: float) -> Optional[Growth]:
    """RSS growth after ``settle_s`` (None when no two samples lie after it)."""
    after = [s for s in samples if s.t_s >= settle_s and math.isfinite(s.rss_mib)]
    if len(after) < 2:
        return None
    t = np.array([s.t_s for s in after])
    r = np.array([s.rss_mib for s in after])
    slope = float(np.polyfit(t, r, 1)[0]) * 3600.0
    return Growth(float(r[0]), float(r[-1]), float(r[-1] - r[0]), float(r.max() - r.min()), slope,
                  float(t[-1] - t[0]))


# ----------------------------------------------------------------------------- report
def summary_line(log_path: str) -> Tuple[str, str]:
    """The replay's ``replay: N input messages ...`` and ``replay: counters: ...`` lines."""
    summary = counters = ""
    try:
        with open(log_path, encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("replay: counters:"):
                    counters = line.strip()
                elif line.startswith("replay: ") and " cycles (" in line:
                    summary = line.strip()
    except OSError:
        pass
    return summary, counters


def report(samples: Sequence[Sample], settle_s: float, command: str, meta: dict, rc: int,
           summary: str, counters: str, table_every_s: float = 300.0) -> str:
    g = rss_growth(samples, settle_s)
    lines = ["# Soak: node RSS over a long real-time run", "",
             f"Command: `{command}`", "",
             f"Input: {meta['vehicles']} vehicles at {meta['input_hz']:g} Hz (`tgn_ros.scene.grid_traffic`'s GridTraffic "
             f"on a {meta['rows']}x{meta['cols']} grid map, {meta['elements']} lights), {meta['duration']:g} s of "
             f"input; node cycles at its default 2 Hz. Run through `tgn replay --realtime` (the node's timer on "
             f"simulated time following the wall clock, inputs over DDS in the replay's private context).", "",
             f"Machine: {meta['machine']}; load average at the start {meta.get('load_start', 'n/a')}, at the end "
             f"{meta.get('load_end', 'n/a')}.",
             "", f"Replay exit status: {rc}. {summary}", ""]
    if counters:
        lines += [f"`{counters}`", ""]
    if g is None:
        lines += ["Too few samples after the settle time for a growth figure.", ""]
    else:
        ok = g.growth < GOAL_GROWTH_MIB
        lines += ["| | |", "|---|---|",
                  f"| RSS at {settle_s / 60:.1f} min | {g.settle_rss:.1f} MiB |",
                  f"| RSS at the end ({samples[-1].t_s / 60:.1f} min) | {g.last_rss:.1f} MiB |",
                  f"| growth after {settle_s / 60:.1f} min (end - start of the span, {g.span_s / 60:.1f} min) | "
                  f"**{g.growth:+.2f} MiB** (goal < {GOAL_GROWTH_MIB:g} MiB: {'PASS' if ok else 'MISS'}) |",
                  f"| spread over the span (max - min) | {g.spread:.2f} MiB |",
                  f"| least-squares slope over the span | {g.slope_per_h:+.2f} MiB/h |"]
        cpu = [s for s in samples if math.isfinite(s.cpu_s) and s.t_s >= settle_s]
        if len(cpu) >= 2 and cpu[-1].t_s > cpu[0].t_s:
            lines.append(f"| mean CPU use of the replay process over the span | "
                         f"{100 * (cpu[-1].cpu_s - cpu[0].cpu_s) / (cpu[-1].t_s - cpu[0].t_s):.1f} % of one core |")
        lines.append("")
    lines += [f"RSS over time (every {table_every_s / 60:.1f} min; every {meta['sample_s']:g} s in `rss.csv`):", "",
              "| minute | RSS (MiB) | CPU (s) |", "|---:|---:|---:|"]
    next_t = 0.0
    for i, s in enumerate(samples):
        if s.t_s >= next_t or i == len(samples) - 1:
            lines.append(f"| {s.t_s / 60:.1f} | {s.rss_mib:.1f} | {s.cpu_s:.0f} |")
            next_t = (math.floor(s.t_s / table_every_s) + 1) * table_every_s
    return "\n".join(lines) + "\n"


def _load() -> str:
    try:
        return ", ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


# ----------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tgn soak", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out-dir", required=True, help="folder for the input bag, the replay's output, rss.csv, logs")
    ap.add_argument("--duration", type=float, default=3900.0, help="seconds of input (default 3900: 65 min)")
    ap.add_argument("--vehicles", type=int, default=30)
    ap.add_argument("--input-hz", type=float, default=10.0)
    ap.add_argument("--elements", type=int, default=16, help="at least this many traffic lights in the map")
    ap.add_argument("--sample-s", type=float, default=10.0, help="RSS sampling period (s)")
    ap.add_argument("--settle-s", type=float, default=300.0, help="growth is measured after this (s)")
    ap.add_argument("--model", default="", help="model file (default: the node's shipped model)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--report", default="", help="report file (default: OUT_DIR/soak.md)")
    ap.add_argument("--report-only", action="store_true", help="rewrite the report from an existing rss.csv")
    ap.add_argument("--no-progress", action="store_true")
    return ap


def main(argv: Optional[List[str]] = None) -> int:
    args = _parser().parse_args(argv)
    if not os.path.isdir("/proc/self"):
        print("tgn soak: error: needs Linux /proc", file=sys.stderr)
        return 2
    if args.duration <= 0 or args.vehicles < 1 or args.input_hz <= 0 or args.sample_s <= 0:
        print("tgn soak: error: --duration, --vehicles, --input-hz and --sample-s must be > 0", file=sys.stderr)
        return 2
    os.makedirs(args.out_dir, exist_ok=True)
    bag = os.path.join(args.out_dir, "soak.mcap")
    map_path = os.path.join(args.out_dir, "soak.map.json.gz")
    out_bag = os.path.join(args.out_dir, "soak_out.mcap")
    csv_path = os.path.join(args.out_dir, "rss.csv")
    log_path = os.path.join(args.out_dir, "replay.log")
    meta_path = os.path.join(args.out_dir, "soak.json")
    report_path = args.report or os.path.join(args.out_dir, "soak.md")
    rows, cols = grid_for_elements(args.elements)
    settings = {"duration": args.duration, "vehicles": args.vehicles, "input_hz": args.input_hz,
                "elements": args.elements, "seed": args.seed, "rows": rows, "cols": cols}
    replay_argv = ["replay", bag, "--out", out_bag, "--realtime", "--no-foxglove", "--no-progress"]
    if args.model:
        replay_argv += ["--model", args.model]
    shown = " ".join(["tgn soak"] + [a for a in (argv if argv is not None else sys.argv[1:])
                                     if a != "--report-only"])
    meta = dict(settings, sample_s=args.sample_s, machine=f"{os.cpu_count()} CPU cores")

    if args.report_only:
        try:
            with open(meta_path, encoding="utf-8") as f:
                meta.update(json.load(f))
            samples = read_samples(csv_path)
        except (OSError, ValueError) as exc:
            print(f"tgn soak: error: {exc}", file=sys.stderr)
            return 1
        summary, counters = summary_line(log_path)
        text = report(samples, args.settle_s, meta.get("command", shown), meta, int(meta.get("rc", -1)),
                      summary, counters)
        with open(report_path, "w", encoding="utf-8") as f:
            f.write(text)
        print(text)
        return 0

    existing = {}
    if os.path.isfile(meta_path) and os.path.isfile(bag):
        try:
            with open(meta_path, encoding="utf-8") as f:
                existing = json.load(f)
        except (OSError, ValueError):
            existing = {}
    if any(existing.get(k) != v for k, v in settings.items()):
        t0 = time.perf_counter()
        frames = write_input_bag(bag, map_path, args.duration, args.vehicles, args.input_hz, args.elements,
                                 args.seed, progress=not args.no_progress)
        print(f"soak: {frames} input frames -> {bag} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        existing = dict(settings)
        with open(meta_path, "w", encoding="utf-8") as f:
            json.dump(existing, f)

    meta["load_start"] = _load()
    meta["command"] = shown
    with open(log_path, "w", encoding="utf-8") as log, open(csv_path, "w", encoding="utf-8") as csv:
        csv.write("t_s,rss_mib,cpu_s\n")
        proc = subprocess.Popen([sys.executable, "-m", "tgn_ros.cli"] + replay_argv, stdout=log,
                                stderr=subprocess.STDOUT)
        start = time.monotonic()
        try:
            while True:
                rc = proc.poll()
                t = time.monotonic() - start
                rss, cpu = proc_rss_mib(proc.pid), proc_cpu_s(proc.pid)
                if rc is not None or not math.isfinite(rss):
                    break
                csv.write(f"{t:.1f},{rss:.3f},{cpu:.2f}\n")
                csv.flush()
                time.sleep(max(0.0, args.sample_s - (time.monotonic() - start - t)))
        except KeyboardInterrupt:
            proc.send_signal(2)
        rc = proc.wait()
    meta["load_end"] = _load()
    meta["rc"] = rc
    with open(meta_path, "w", encoding="utf-8") as f:
        json.dump(dict(existing, **{k: meta[k] for k in ("load_start", "load_end", "rc", "command", "machine")}), f)
    summary, counters = summary_line(log_path)
    text = report(read_samples(csv_path), args.settle_s, shown, meta, rc, summary, counters)
    with open(report_path, "w", encoding="utf-8") as f:
        f.write(text)
    print(text)
    return 0 if rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
