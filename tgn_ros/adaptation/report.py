"""``OUT/report.md``, ``OUT/report.json`` and the plots of a ``tgn adapt`` run.

The report holds what the model was adapted on (recordings per split, the initial model, the
mixed-in data, the recipe, the seed), the validation ADE / FDE of every epoch (epoch 0: the
initial model) with the one chosen, the time each stage took, a headline table (the adapted and
the initial model against constant velocity and ``map_based`` on the test recordings, with the
change against the initial model), then the full ``tgn real-eval`` tables of the test recordings
(by subset and by speed band).  Plots: FDE by subset (``tgn real-eval``'s chart, in ``eval/``)
and FDE by speed band over all test samples (``fde_by_speed_band.png``).
"""
from __future__ import annotations

import json
import math
import os
from typing import Dict, List, Mapping, Sequence

from ..evaluation.map_baseline import MAP_BASED
from ..evaluation.subsets import SUBSETS
from ..metrics import finite_or_none
from ..render.charts import bar_chart

CV = "constant velocity"
HEADLINE_SUBSETS = ("all", "moving", "stationary")
REPORT_MD = "report.md"
REPORT_JSON = "report.json"
BAND_PNG = "fde_by_speed_band.png"
MIN_REFERENCE = 1e-3  # m: a smaller reference error gives no relative change


def _f(x: object, digits: int = 3) -> str:
    return f"{x:.{digits}f}" if isinstance(x, (int, float)) and math.isfinite(x) else ""


def _rel(x: object, ref: object) -> str:
    """``x`` against ``ref`` in percent ("" where either is missing or ``ref`` is below 1 mm)."""
    ok = all(isinstance(v, (int, float)) and math.isfinite(v) for v in (x, ref)) and ref >= MIN_REFERENCE
    return f"{100 * (x / ref - 1):+.1f} %" if ok else ""


def headline_table(metrics: Mapping[str, Mapping[str, Mapping[str, float]]], adapted: str, initial: str) -> List[str]:
    """Markdown rows per subset of ``HEADLINE_SUBSETS``: the adapted and the initial model, constant
    velocity and ``map_based``: samples, ADE, FDE, within 1 m at 6 s, ADE / FDE against the
    initial model and against constant velocity (``metrics``: ``subset_metrics``' result)."""
    lines = ["| subset | model | samples | ADE (m) | FDE (m) | within 1 m at 6 s | ADE vs initial | FDE vs initial "
             "| ADE vs CV | FDE vs CV |", "|---|---|---|---|---|---|---|---|---|---|"]
    for subset in HEADLINE_SUBSETS:
        rows = metrics.get(subset, {})
        ref, cv = rows.get(initial, {}), rows.get(CV, {})
        for name in (adapted, initial, CV, MAP_BASED):
            r = rows.get(name)
            if r is None:
                continue
            mine = name != initial
            lines.append(f"| {subset} | {name} | {r['n']} | {_f(r['ade'])} | {_f(r['fde'])} | "
                         f"{_f(100 * r['within_1m'], 1) if isinstance(r['within_1m'], float) else ''} % | "
                         f"{_rel(r['ade'], ref.get('ade')) if mine else ''} | {_rel(r['fde'], ref.get('fde')) if mine else ''} | "
                         f"{_rel(r['ade'], cv.get('ade')) if name != CV else ''} | "
                         f"{_rel(r['fde'], cv.get('fde')) if name != CV else ''} |")
    return lines


def epoch_table(val: Sequence[Mapping[str, float]], chosen: int) -> List[str]:
    """Markdown rows: per epoch (0 = the initial model) the validation ADE / FDE, the chosen one marked."""
    lines = ["| epoch | val ADE (m) | val FDE (m) | |", "|---|---|---|---|"]
    for k, v in enumerate(val):
        lines.append(f"| {k} | {_f(v.get('ade'))} | {_f(v.get('fde'))} | {'chosen' if k == chosen else ''} |")
    return lines


def band_chart(out_png: str, bands: Mapping[str, Mapping[str, Mapping[str, float]]], names: Sequence[str],
               title: str) -> None:
    """FDE per speed band (``bands``: one subset of ``subset_band_metrics``), one bar per name."""
    labels = list(bands)
    bar_chart(out_png, labels, list(names),
              [[bands[b].get(n, {}).get("fde", float("nan")) for b in labels] for n in names],
              ylabel="FDE @ 6 s (m)", title=title)


def write_report(out: str, summary: Dict[str, object], eval_lines: Sequence[str], eval_doc: Dict[str, object],
                 adapted: str, initial: str) -> str:
    """Write ``report.md``, ``report.json`` and ``fde_by_speed_band.png`` into ``out``; returns the
    Markdown path.  ``summary``: what was adapted on, the epochs (``val``, ``chosen_epoch``), the
    stage times; ``eval_lines`` / ``eval_doc``: ``tgn real-eval``'s tables and JSON of the test
    recordings."""
    metrics = eval_doc["metrics"]
    split = summary["split"]
    counts = {s: sum(1 for v in split.values() if v == s) for s in ("train", "val", "test")}
    mix = summary.get("mix") or {}
    lines = [f"# Site adaptation: {summary['site']}", "",
             f"Initial model `{summary['init']}`, adapted on {counts['train']} recordings, the epoch chosen on "
             f"{counts['val']} validation recordings, scored on {counts['test']} held-out test recordings (split rule "
             f"`{summary['split_rule']}`; no recording on two sides); seed {summary['seed']}.", ""]
    if mix.get("datasets"):
        lines += [f"Mixed in: {mix['mixed_samples']} samples from {mix['mixed_shards']} shards of "
                  f"{', '.join(os.path.basename(d) for d in mix['datasets'])} ({100 * mix['share']:.0f} % of the "
                  f"training samples, {100 * mix['share_asked']:.0f} % asked).", ""]
    lines += ["Recipe: " + ", ".join(f"{k} {v}" for k, v in summary["recipe"].items()) + ".", "",
              "| split | recordings |", "|---|---|"]
    for s in ("train", "val", "test"):
        lines.append(f"| {s} | {', '.join(sorted(n for n, v in split.items() if v == s))} |")
    chosen = int(summary["chosen_epoch"])
    lines += ["", "## Epochs", "", "Validation on the val recordings (epoch 0: the initial model); the exported "
              "model is the chosen epoch" + (" -- no epoch improved on the initial model, so the adapted model "
                                             "keeps its weights" if chosen == 0 else "") + ".", ""]
    lines += epoch_table(summary["val"], chosen)
    lines += ["", "## Test recordings", "", f"`{adapted}` = the adapted model, `{initial}` = the initial one; "
              "the same samples for every row.", ""] + headline_table(metrics, adapted, initial)
    lines += ["", "Stage times (s): " + ", ".join(f"{k} {v}" for k, v in summary["stage_seconds"].items()) + ".", ""]
    lines += ["## Every table of `tgn real-eval` on the test recordings", ""]
    lines += [("#" + ln) if ln.startswith("# ") else ln for ln in eval_lines]
    os.makedirs(out, exist_ok=True)
    md = os.path.join(out, REPORT_MD)
    with open(md, "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.join(out, REPORT_JSON), "w", encoding="utf-8") as f:
        json.dump(finite_or_none(dict(summary, test=eval_doc)), f, indent=1)
    names = [adapted, initial, CV, MAP_BASED]
    band_chart(os.path.join(out, BAND_PNG), eval_doc["speed_bands"][SUBSETS[0]], names,
               f"Test recordings of {summary['site']}: FDE by speed band")
    return md
