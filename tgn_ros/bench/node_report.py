"""The Markdown report of ``tgn bench-node``: the stage table, the backends side by side, the encode
split, the warm-up and the goals (PASS / MISS), from the ``SizeResult`` of
``tgn_ros.bench.node_measure``.
"""
from __future__ import annotations

import math
import os
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..paths import display_path
from .node_measure import BACKENDS, STAGES, SizeResult, peak_rss_mb

GOAL_VEHICLES = 64
GOAL_ELEMENTS = 16
GOAL_P95_MS = 50.0
GOAL_SLOPE = 1.25
GOAL_REPLAY_X = 20.0
GOAL_RSS_MB = 1536.0
GOAL_LABELS_MS = 2.0  # interaction labels per cycle at GOAL_VEHICLES (p50)
# city-scale goals: (vehicles, at least this many elements, total p95 ms)
GOAL_CITY = ((128, 0, 30.0), (256, 32, 50.0))


def loglog_slope(nodes: Sequence[float], times: Sequence[float]) -> float:
    """Least-squares slope of log(time) vs log(nodes) (1 = linear); NaN with < 2 distinct sizes."""
    x, y = np.asarray(nodes, float), np.asarray(times, float)
    ok = (x > 0) & (y > 0) & np.isfinite(y)
    if len(np.unique(x[ok])) < 2:
        return float("nan")
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


def fmt(x: float, digits: int = 1) -> str:
    """``x`` with ``digits`` decimals, ``n/a`` for None or a non-finite value."""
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
            cells += [f"{fmt(a, 2)} / {fmt(ts.pct(stage, 95), 2)}", f"{fmt(b, 2)} / {fmt(ox.pct(stage, 95), 2)}",
                      fmt(b / a, 2) if a > 0 else "n/a"]
        lines.append("| " + " | ".join(cells) + " |")
    used = {b: sorted({r.precision for r in results if r.backend == b and r.precision}) for b in BACKENDS}
    lines += ["", "Map encoder (CNN) precision: TorchScript " + (" / ".join(used["torchscript"]) or "n/a")
              + ", ONNX Runtime " + (" / ".join(used["onnx"]) or "n/a") + " (the ONNX model is float32)."]
    return lines


def report(results: List[SizeResult], replay_res: Optional[Dict[str, object]], meta: Dict[str, str],
           goal_elements: int, primary: Optional[str] = None) -> Tuple[str, Dict[str, object]]:
    """Markdown report and a dict of the goal verdicts (on the results of backend ``primary``
    when more than one backend ran; default the first one)."""
    backends = list(dict.fromkeys(r.backend for r in results))
    primary = primary if primary in backends else backends[0] if backends else None
    lines = ["# Node cycle benchmark (`tgn bench-node`)", ""]
    lines += [f"- {k}: {v}" for k, v in meta.items()]
    lines += ["", "Per-cycle stage times in ms, p50 / p95 over the measured cycles (after the warm-up); "
              "`graph` includes `raster`; `map_based` = the map-based paths of the objects the model does not "
              "predict; `total` is the node's whole cycle (build + inference + postprocess + map_based + encode + "
              "publish + diagnostics); `feed` = one objects message (CDR bytes) through the "
              "raw subscription callback (size check, decode, buffer; outside the cycle).", ""]
    head = ["vehicles"] + (["backend"] if len(backends) > 1 else []) + ["nodes", "edges"] + list(STAGES) \
        + ["feed", "RSS MB"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        nodes = f"{int(np.median(r.nodes))} ({int(np.median(r.actors))}+{int(np.median(r.elements))})" if r.nodes else "n/a"
        edges = str(int(np.median(r.edges))) if r.edges else "n/a"
        cells = [str(r.vehicles)] + ([r.backend] if len(backends) > 1 else []) + [nodes, edges]
        cells += [f"{fmt(r.pct(s, 50), 2)} / {fmt(r.pct(s, 95), 2)}" for s in STAGES]
        feed = 1000 * np.asarray(r.feed) if r.feed else None
        cells.append(f"{fmt(float(np.percentile(feed, 50)), 2)} / {fmt(float(np.percentile(feed, 95)), 2)}"
                     if feed is not None else "n/a")
        cells.append(fmt(r.rss_mb, 0))
        lines.append("| " + " | ".join(cells) + " |")
    if len(backends) > 1:
        lines += [""] + backend_table(results)
        results = [r for r in results if r.backend == primary]
        lines += ["", f"The tables below and the goals: {primary}."]
    lines += ["", "Encode split (ms, `objects / cdr`): the last measured cycle's predictions re-encoded "
              "outside the node (best of 3): rclpy message objects + `serialize_message` "
              "(`serialize_outputs: false`) / the numpy CDR serializers of `msg_adapters.cdr` (default); "
              "`GOING/YIELDING` = median non-IGNORING edges per cycle (each becomes an RViz arrow marker); "
              "`labels` = the interaction labels of every measured cycle computed again outside the node "
              "(the model's decision rule, once per cycle; part of `encode`), p50 / p95.", "",
              "| vehicles | edges | GOING/YIELDING | labels | trajectories | interactions | traffic_lights | markers |",
              "|---|---|---|---|---|---|---|---|"]
    for r in results:
        enc = r.encoders
        lab = (f"{fmt(1000 * float(np.percentile(r.labels, 50)), 2)} / {fmt(1000 * float(np.percentile(r.labels, 95)), 2)}"
               if r.labels else "n/a")
        lines.append(f"| {r.vehicles} | {int(np.median(r.edges)) if r.edges else 'n/a'} | "
                     f"{int(np.median(r.labelled)) if r.labelled else 'n/a'} | {lab} | "
                     + " | ".join(f"{fmt(1000 * enc[k], 2)} / {fmt(1000 * enc[k + '.cdr'], 2)}"
                                  if k in enc and k + ".cdr" in enc else "n/a"
                                  for k in ("trajectories", "interactions", "traffic_lights", "markers")) + " |")
    lines += ["", "Warm-up (excluded above): node start-up (model + map load, s), optional start-up "
              "warm-up (s), total of each warm-up cycle in order (ms), p50 of the measured cycles (ms).", "",
              "| vehicles | start-up s | start-up warm-up s | warm-up cycles ms | measured p50 ms | cycle errors |",
              "|---|---|---|---|---|---|"]
    for r in results:
        w = [c["total"] * 1000 for c in r.warmup if "total" in c]
        lines.append(f"| {r.vehicles} | {fmt(r.startup_s, 2)} | {fmt(r.startup_warmup_s, 2)} | "
                     f"{', '.join(f'{v:.0f}' for v in w) or 'n/a'} | {fmt(r.pct('total', 50))} | {r.errors} |")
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
                     f"| {fmt(v)} ms | {_pf(ok)} |")
    else:
        lines.append(f"| {GOAL_VEHICLES} vehicles + {GOAL_ELEMENTS} elements: total p95 <= {GOAL_P95_MS:g} ms "
                     f"| not measured (needs --vehicles {GOAL_VEHICLES} and --elements >= {GOAL_ELEMENTS}) | n/a |")
    if goal and goal[0].labels:
        v = 1000.0 * float(np.percentile(goal[0].labels, 50))
        verdict["labels_64"] = (v, v <= GOAL_LABELS_MS)
        lines.append(f"| {GOAL_VEHICLES} vehicles: interaction labels p50 <= {GOAL_LABELS_MS:g} ms per cycle "
                     f"| {fmt(v, 2)} ms | {_pf(v <= GOAL_LABELS_MS)} |")
    else:
        lines.append(f"| {GOAL_VEHICLES} vehicles: interaction labels p50 <= {GOAL_LABELS_MS:g} ms per cycle "
                     f"| not measured (needs --vehicles {GOAL_VEHICLES}) | n/a |")
    for n, elements, limit in GOAL_CITY:
        r = next((r for r in results if r.vehicles == n), None)
        name = f"{n} vehicles" + (f" + {elements} elements" if elements else "") + f": total p95 <= {limit:g} ms"
        if r is None or goal_elements < elements:
            lines.append(f"| {name} | not measured (needs --vehicles {n}"
                         + (f" and --elements >= {elements}" if elements else "") + ") | n/a |")
            continue
        p95 = r.pct("total", 95)
        verdict[f"p95_{n}"] = (p95, p95 <= limit)
        lines.append(f"| {name} | {fmt(p95)} ms | {_pf(p95 <= limit)} |")
    v, ok = verdict["slope"]
    per_node = ", ".join(f"{t / n:.2f}" for n, t in sizes if n > 0)
    edge_sizes = [(float(np.median(r.edges)), r.pct("total", 50)) for r in results if r.edges]
    edge_slope = loglog_slope([s[0] for s in edge_sizes], [s[1] for s in edge_sizes])
    lines.append(f"| cost about linear in nodes: log-log slope of p50 total vs nodes <= {GOAL_SLOPE:g} "
                 f"| slope {fmt(v, 2)} (ms per node: {per_node}; slope vs edges {fmt(edge_slope, 2)}) | {_pf(ok)} |")
    if replay_res is None:
        lines.append(f"| replay >= {GOAL_REPLAY_X:g}x real time | skipped ({meta.get('replay', 'no bag')}) | n/a |")
    elif replay_res.get("error"):
        lines.append(f"| replay >= {GOAL_REPLAY_X:g}x real time | error: {replay_res['error']} | MISS |")
    else:
        v, ok = verdict["replay"]
        lines.append(f"| replay >= {GOAL_REPLAY_X:g}x real time | {fmt(v)}x ({replay_res['duration_s']:.1f} s of bag, "
                     f"{replay_res['cycles']} cycles in {replay_res['wall_s']:.2f} s) | {_pf(ok)} |")
    v, ok = verdict["rss"]
    lines.append(f"| peak RSS <= {GOAL_RSS_MB / 1024:g} GB | {fmt(v, 0)} MB | {_pf(ok)} |")
    if replay_res is not None:
        lines += ["", f"Replay: `{display_path(str(replay_res['bag']))}` (map {replay_res['map']}), {replay_res['messages']} input "
                  "messages, through `tgn_ros.jobs.replay.replay` in this process (node start-up included)."]
    return "\n".join(lines) + "\n", verdict


def write_report(path: str, text: str) -> None:
    """``text`` to ``path`` (folders made), replaced in one step so a reader never sees half a report."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path + ".tmp", "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(path + ".tmp", path)
