"""Figures and the Markdown report of ``tgn bench-latency`` from the latency probe's records.

``run_stats`` turns one run (the probe's JSON, ``tgn_ros.bench.ros.latency_probe``, and the samples
of the node's and the probe's CPU time and RSS) into ``RunStats``; ``report`` writes the tables
(latencies, pile-up and inputs, the node's cycle by stage from ``/diagnostics``) and the goals.
Everything is computed over the measured window: outputs whose cycle stamp lies between the
first measured frame's stamp and the last frame's stamp.

Per output (trajectories message; c = its header stamp, r = the probe's DDS reception time, s =
the stamp of the newest input frame the cycle used, found through ``~/output/objects``).  With
the node's ``cycle_trigger`` ``timer`` c is the node clock at the cycle start; with ``objects``
it is the stamp of the objects message that started the cycle, so c = s when the poses agree:

* ``from_cycle`` = r - c: timer: the cycle's work, serialization and DDS delivery to another
  process; objects: also the input's delivery and decode in the node before the cycle starts;
* ``from_input`` = r - s: input stamp -> output received; = ``from_cycle`` + the input's age at
  the cycle start (c - s), which holds, timer: the input's delivery and decode in the node plus
  its wait for the node's timer (up to one input period; the probe sweeps the phase, see its
  docstring); objects: 0 (the stamp is the input's);
* ``behind``: frames published (by the probe's clock) before c that the cycle did not have (0:
  it had the newest one published before its start).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

NS = 1_000_000_000
GOAL_VEHICLES = 64
GOAL_P95_MS = 60.0
GOAL_RATE_VEHICLES = 512
GOAL_RATE_HZ = 1.5
# the stages of the node's cycle in /diagnostics (time.<stage>), in their order in the cycle
CYCLE_STAGES = ("history", "graph", "inference", "postprocess", "encode", "publish")


@dataclass
class Sample:
    t_ns: int          # wall clock (system time, as the stamps)
    node_cpu_s: float  # user + system CPU seconds of the node process
    node_rss_mib: float
    probe_cpu_s: float


@dataclass
class RunStats:
    vehicles: int
    load: str
    trigger: str = "timer"           # the node's cycle_trigger
    outputs: int = 0                 # trajectories received in the window
    identified: int = 0              # of those, with the input frame found
    predicting: int = 0              # of those, from cycles with actors (their /diagnostics)
    rate_hz: float = float("nan")    # outputs per second of the window
    predicting_hz: float = float("nan")  # outputs with actors per second of the window
    ticks: int = 0                   # node timer periods in the window
    from_cycle: List[float] = field(default_factory=list)   # ms per output
    from_input: List[float] = field(default_factory=list)   # ms per identified output
    transport: List[float] = field(default_factory=list)    # ms per output: received - the writer's send
    input_age: List[float] = field(default_factory=list)    # ms per identified output
    behind: List[int] = field(default_factory=list)
    halves_input: Tuple[float, float] = (float("nan"), float("nan"))  # p95 ms, first / second half
    halves_cycle: Tuple[float, float] = (float("nan"), float("nan"))
    cycle_ms: List[float] = field(default_factory=list)     # /diagnostics time.total
    stages: Dict[str, List[float]] = field(default_factory=dict)  # ms per cycle of each CYCLE_STAGES time
    period_s: float = float("nan")
    overruns_counted: int = 0        # increase of the node's cycle_overruns counter
    overruns_seen: int = 0           # /diagnostics in the window with time.total > period
    cycles_counted: int = 0          # increase of the node's cycles counter
    diagnostics: int = 0             # /diagnostics received in the window
    actors: float = float("nan")     # median actors per cycle
    frames: int = 0                  # input frames published in the window
    frames_received: int = 0         # increase of the node's objects.messages counter
    skipped: int = 0                 # increase of the node's objects.coalesced + objects.stale counters
    publish_lag: List[float] = field(default_factory=list)  # ms: publish call - stamp
    node_cpu_pct: float = float("nan")
    node_rss_mib: float = float("nan")  # the most over the window
    probe_cpu_pct: float = float("nan")
    error: str = ""

    def pct(self, name: str, q: float) -> float:
        return percentile(getattr(self, name), q)


def diag_counter(values: Dict[str, str], key: str) -> int:
    """A cumulative counter of /diagnostics (absent = 0: the node reports counters once non-zero)."""
    try:
        return int(float(values.get(key, 0)))
    except ValueError:
        return 0


def _cpu_pct(samples: Sequence[Sample], attr: str) -> float:
    vals = [(s.t_ns, getattr(s, attr)) for s in samples if math.isfinite(getattr(s, attr))]
    if len(vals) < 2 or vals[-1][0] <= vals[0][0]:
        return float("nan")
    return 100.0 * (vals[-1][1] - vals[0][1]) / ((vals[-1][0] - vals[0][0]) / NS)


def run_stats(vehicles: int, load: str, probe: Optional[dict], samples: Sequence[Sample], error: str = "",
              trigger: str = "timer") -> RunStats:
    """The figures of one run (module docstring); ``probe`` None or ``error`` set: a failed run."""
    st = RunStats(vehicles, load, trigger, error=error)
    if probe is None:
        st.error = st.error or "no probe result"
        return st
    start, end = int(probe["measure_start_ns"]), int(probe["end_ns"])
    frames = probe["frames"]
    published = np.array([f[1] for f in frames], dtype=np.int64)
    outs = [o for o in probe["outputs"] if start <= o["stamp_ns"] <= end]
    st.outputs = len(outs)
    diags = probe["diagnostics"]
    actors = {d["stamp_ns"]: diag_counter(d["values"], "actors") for d in diags}
    st.predicting = sum(1 for o in outs if actors.get(o["stamp_ns"], 0) > 0)
    if end > start:
        st.rate_hz = st.outputs * NS / (end - start)
        st.predicting_hz = st.predicting * NS / (end - start)
    mid = (start + end) // 2
    halves: Dict[str, Tuple[List[float], List[float]]] = {"input": ([], []), "cycle": ([], [])}
    for o in outs:
        c, r = o["stamp_ns"], o["received_ns"]
        st.from_cycle.append((r - c) / 1e6)
        st.transport.append((r - o["source_ns"]) / 1e6)
        halves["cycle"][c >= mid].append((r - c) / 1e6)
        k = o.get("frame")
        if k is None:
            continue
        s = frames[k][0]
        st.identified += 1
        st.from_input.append((r - s) / 1e6)
        st.input_age.append((c - s) / 1e6)
        halves["input"][c >= mid].append((r - s) / 1e6)
        newest = int(np.searchsorted(published, c, side="left")) - 1  # newest frame published before c
        st.behind.append(max(0, newest - k))
    p95 = [tuple(float(np.percentile(h, 95)) if h else float("nan") for h in halves[n]) for n in ("input", "cycle")]
    st.halves_input, st.halves_cycle = p95
    before = [d for d in diags if d["stamp_ns"] < start]
    inside = [d for d in diags if start <= d["stamp_ns"] <= end]
    st.diagnostics = len(inside)
    if inside:
        st.period_s = float(inside[0]["values"].get("period", "nan"))
        st.cycle_ms = [1e3 * float(d["values"]["time.total"]) for d in inside if "time.total" in d["values"]]
        st.stages = {k: [1e3 * float(d["values"][f"time.{k}"]) for d in inside if f"time.{k}" in d["values"]]
                     for k in CYCLE_STAGES}
        st.overruns_seen = sum(1 for d in inside if float(d["values"].get("time.total", 0)) > st.period_s)
        first = before[-1]["values"] if before else {}
        last = inside[-1]["values"]
        st.overruns_counted = diag_counter(last, "cycle_overruns") - diag_counter(first, "cycle_overruns")
        st.cycles_counted = diag_counter(last, "cycles") - diag_counter(first, "cycles")
        st.frames_received = diag_counter(last, "objects.messages") - diag_counter(first, "objects.messages")
        st.skipped = sum(diag_counter(last, k) - diag_counter(first, k) for k in ("objects.coalesced", "objects.stale"))
        st.actors = float(np.median([diag_counter(d["values"], "actors") for d in inside]))
        if math.isfinite(st.period_s) and st.period_s > 0:
            st.ticks = int(round((end - start) / NS / st.period_s))
    # frames the node's counter window covers: those published between the /diagnostics of the last
    # cycle before the window and of the last cycle in it (their counters are read after the cycle)
    lo = before[-1]["received_ns"] if before else start
    hi = inside[-1]["received_ns"] if inside else end
    st.frames = int(np.count_nonzero((published >= lo) & (published < hi)))
    st.publish_lag = [(f[1] - f[0]) / 1e6 for f in frames if start <= f[0] <= end]
    window = [s for s in samples if start <= s.t_ns <= end]
    st.node_cpu_pct = _cpu_pct(window, "node_cpu_s")
    st.probe_cpu_pct = _cpu_pct(window, "probe_cpu_s")
    rss = [s.node_rss_mib for s in window if math.isfinite(s.node_rss_mib)]
    st.node_rss_mib = max(rss) if rss else float("nan")
    return st


# ----------------------------------------------------------------------------- report
def _f(x: float, digits: int = 1) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{round(x, digits) + 0.0:.{digits}f}"  # no "-0.0"


def percentile(vals: Sequence[float], q: float) -> float:
    """The ``q`` th percentile of ``vals``; NaN when there are none (the reports print it as such)."""
    return float(np.percentile(vals, q)) if len(vals) else float("nan")


def _pf(ok: Optional[bool]) -> str:
    return "n/a" if ok is None else ("PASS" if ok else "MISS")


def _three(st: RunStats, name: str) -> str:
    return f"{_f(st.pct(name, 50))} / {_f(st.pct(name, 95))} / {_f(st.pct(name, 100))}"


def no_pileup(st: RunStats, input_period_ms: float) -> Optional[bool]:
    """Second-half p95 of input stamp -> received at most one input period above the first half's
    (the phase sweep can move the halves' input age by up to one input period; a pile-up grows
    by a cycle per cycle).  A half whose outputs carry none of the input's vehicles (their tracks
    expired before the node read the frames) fails; no outputs at all: None."""
    a, b = st.halves_input
    if st.error or not st.outputs:
        return None
    return bool(math.isfinite(a) and math.isfinite(b) and b <= a + input_period_ms)


def every_overrun_counted(st: RunStats) -> Optional[bool]:
    """The node's overrun counter grew by the slow cycles /diagnostics showed, and every cycle was
    reported (cycles counter = /diagnostics received = trajectories received)."""
    if st.error or not st.diagnostics:
        return None
    return st.overruns_counted == st.overruns_seen and st.cycles_counted == st.diagnostics == st.outputs


def _run_name(st: RunStats) -> str:
    return f"{st.vehicles} vehicles, {st.load}, {st.trigger} trigger"


def goals(stats: Sequence[RunStats], input_period_ms: float) -> List[Tuple[str, str, Optional[bool]]]:
    """(goal, measured, verdict) rows."""
    rows = []
    for st in stats:
        if st.vehicles == GOAL_VEHICLES:
            run = _run_name(st)
            v = st.pct("from_cycle", 95)
            rows.append((f"{run}: cycle stamp -> received p95 <= {GOAL_P95_MS:g} ms",
                         f"{_f(v)} ms", v <= GOAL_P95_MS if math.isfinite(v) else None))
            v = st.pct("from_input", 95)
            rows.append((f"{run}: input stamp -> received p95 <= {GOAL_P95_MS:g} ms",
                         f"{_f(v)} ms", v <= GOAL_P95_MS if math.isfinite(v) else None))
    for st in stats:
        if st.vehicles == GOAL_RATE_VEHICLES:
            run = _run_name(st)
            v = st.predicting_hz
            rows.append((f"{run}: output rate (outputs with actors) >= {GOAL_RATE_HZ:g} Hz",
                         f"{_f(v, 2)} Hz ({_f(st.rate_hz, 2)} Hz with the empty ones)",
                         v >= GOAL_RATE_HZ if math.isfinite(v) else None))
            rows.append((f"{run}: every overrun counted",
                         f"{st.overruns_counted} counted, {st.overruns_seen} slow cycles seen; cycles "
                         f"{st.cycles_counted} counted / {st.diagnostics} diagnostics / {st.outputs} outputs",
                         every_overrun_counted(st)))
            a, b = st.halves_input
            rows.append((f"{run}: no pile-up (input stamp -> received p95, "
                         "second half <= first half + one input period)", f"{_f(a)} -> {_f(b)} ms",
                         no_pileup(st, input_period_ms)))
    return rows


def report(stats: Sequence[RunStats], meta: Dict[str, str], input_period_ms: float) -> str:
    lines = ["# End-to-end latency over DDS (`tgn bench-latency`)", ""]
    lines += [f"- {k}: {v}" for k, v in meta.items()]
    lines += ["", "Per run (measured window only); `trigger` = the node's `cycle_trigger` (`timer`: a cycle every "
              "0.5 s of the node clock, stamped with it; `objects`: a cycle when an objects message a period "
              "after the last cycle's stamp arrives, stamped with that message's stamp). Latencies in ms, "
              "p50 / p95 / max: "
              "`cycle stamp -> received` = DDS reception in the probe process minus the output's header stamp "
              "(the time the predicted states refer to): timer: the cycle's work, serialization and delivery; "
              "objects: also the input's delivery and decode in the node; `input stamp -> received` = the same "
              "reception minus the stamp of the newest input frame the cycle used (found through "
              "`~/output/objects`): adds the input's age at the cycle start (timer: its delivery and decode in "
              "the node, and its wait for the node's 2 Hz timer, swept over one input period; objects: 0). "
              "`cycle` = the node's own `time.total` from `/diagnostics`. CPU: % of one core over the window; "
              "RSS: the most over the window. `outputs`: received in the window (of those with actors); "
              "`rate`: per second of the window (with actors).", "",
              "| vehicles | load | trigger | outputs | rate Hz | cycle stamp -> received | input stamp -> received | "
              "input age at cycle p50 / p95 | cycle p50 / p95 | overruns | node CPU % | node RSS MiB |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for st in stats:
        if st.error:
            lines.append(f"| {st.vehicles} | {st.load} | {st.trigger} | error: {st.error} |" + " |" * 8)
            continue
        lines.append(f"| {st.vehicles} | {st.load} | {st.trigger} | {st.outputs} ({st.predicting}) | "
                     f"{_f(st.rate_hz, 2)} ({_f(st.predicting_hz, 2)}) | {_three(st, 'from_cycle')} | "
                     f"{_three(st, 'from_input')} | {_f(st.pct('input_age', 50))} / {_f(st.pct('input_age', 95))} | "
                     f"{_f(st.pct('cycle_ms', 50))} / {_f(st.pct('cycle_ms', 95))} | {st.overruns_counted} | "
                     f"{_f(st.node_cpu_pct, 0)} | {_f(st.node_rss_mib, 0)} |")
    lines += ["", "Pile-up and inputs: p95 (ms) over the first and the second half of the window; `behind` = "
              "input frames published before a cycle started that it did not have yet (mean / max); "
              "`frames` = input frames published in the node's counter window / received by the node "
              "(`objects.messages`) / of those skipped unread because newer ones waited "
              "(`objects.stale` + `objects.coalesced`); `publish lag` = the probe's publish call minus the frame's stamp (ms, "
              "p95 / max); `ticks` = node timer periods in the window; `unidentified` = outputs whose input "
              "frame was not found (no objects in them, or only vehicles standing still); `DDS` = reception "
              "minus the node's DDS send (`source_timestamp`), ms p50 / p95.", "",
              "| vehicles | load | trigger | actors | input -> received halves | cycle -> received halves | behind | "
              "frames | outputs / ticks | unidentified | DDS | publish lag | probe CPU % |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for st in stats:
        if st.error:
            continue
        behind = f"{np.mean(st.behind):.2f} / {max(st.behind)}" if st.behind else "n/a"
        lines.append(f"| {st.vehicles} | {st.load} | {st.trigger} | {_f(st.actors, 0)} | {_f(st.halves_input[0])} -> "
                     f"{_f(st.halves_input[1])} | {_f(st.halves_cycle[0])} -> {_f(st.halves_cycle[1])} | {behind} | "
                     f"{st.frames} / {st.frames_received} / {st.skipped} | {st.outputs} / {st.ticks} | "
                     f"{st.outputs - st.identified} | {_f(st.pct('transport', 50), 2)} / "
                     f"{_f(st.pct('transport', 95), 2)} | {_f(st.pct('publish_lag', 95))} / "
                     f"{_f(st.pct('publish_lag', 100))} | {_f(st.probe_cpu_pct, 0)} |")
    lines += ["", "Where the node's cycle goes: p50 / p95 (ms) of each stage time of `/diagnostics` "
              "(`time.<stage>`; `encode` and `publish` summed over the five outputs, the trajectories first).", "",
              "| vehicles | load | trigger | " + " | ".join(CYCLE_STAGES) + " | total |",
              "|---|---|---|" + "---|" * (len(CYCLE_STAGES) + 1)]
    for st in stats:
        if st.error:
            continue
        cells = [f"{_f(percentile(st.stages.get(k, []), 50))} / {_f(percentile(st.stages.get(k, []), 95))}" for k in CYCLE_STAGES]
        lines.append(f"| {st.vehicles} | {st.load} | {st.trigger} | " + " | ".join(cells)
                     + f" | {_f(st.pct('cycle_ms', 50))} / {_f(st.pct('cycle_ms', 95))} |")
    lines += ["", "## Goals", ""]
    rows = goals(stats, input_period_ms)
    if rows:
        lines += ["| goal | measured | verdict |", "|---|---|---|"]
        lines += [f"| {goal} | {measured} | {_pf(ok)} |" for goal, measured, ok in rows]
    else:
        lines.append(f"No goal applies to these vehicle counts (goals at {GOAL_VEHICLES} and {GOAL_RATE_VEHICLES}).")
    return "\n".join(lines) + "\n"
