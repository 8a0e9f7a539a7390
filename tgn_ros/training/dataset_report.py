"""Markdown + PNG report of a built dataset (``tgn build-dataset`` writes it next to the data).

Figures: scenes and actor-samples per split, interaction label shares (vs the paper's 91 / 4.5 /
4.5 % IGNORING / GOING / YIELDING), light-state shares and hidden-light share, speed
distribution, the paper's "target" subset (future mean speed differs from past mean speed by
>= 5 m/s), and one rendered scene: its map, two node rasters and the autolabelled edges.

Label comparison (``compare_labels``; ``python -m tgn_ros.training.dataset_report compare-labels --bags
B.mcap ... --out DIR [--stride 2.0]``): the interaction autolabels v1 and v2
(``tgn_ros.interactions.autolabel``) on the same samples of a few recorded bags -> ``DIR/labels_v1_v2.md`` and
``DIR/labels_gaps.png``: label shares of both (with the unlabelled share), the v1 -> v2 confusion,
histograms of the arrival-time gap of v1's GOING / YIELDING pairs and of v2's conflicts (split by
whether the later actor gave way), and for candidate gap windows the share of give-way and of other
conflicts inside them (the table ``GAP_WINDOW`` was chosen from).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Dict, List, Optional, Sequence

import numpy as np

from msg_adapters.scenario import read_scenario

from ..config import PipelineConfig, RasterSpec
from ..evaluation.batch_metrics import TARGET_SPEED_CHANGE
from ..interactions.autolabel import conflict_times
from ..interactions.autolabel_v2 import GAP_WINDOW, label_interactions_v2
from ..render.backend import pyplot
from ..render.dataset_samples import render_dataset_sample, render_label_examples
from ..types import INTERACTION_NAMES, LIGHT_CLASS_NAMES
from .dataset import build_scenario_samples, lookahead_paths
from .dataset_shards import read_shard, unpack_sample


def sample_speed_stats(s: Dict[str, object]):
    """Per actor row of a packed sample: past mean speed, future mean speed, full-future flag."""
    act = s["is_actor"]
    past = s["past_states"][act]
    fut = s["future"][act]
    fm = s["future_mask"][act]
    pm = past[:, :, 4] > 0
    ps = np.linalg.norm(past[:, :, 2:4], axis=-1)
    fs = np.linalg.norm(fut[:, :, 2:4], axis=-1)
    past_mean = np.where(pm.any(1), (ps * pm).sum(1) / np.maximum(pm.sum(1), 1), 0.0)
    fut_mean = np.where(fm.any(1), (fs * fm).sum(1) / np.maximum(fm.sum(1), 1), 0.0)
    return past_mean, fut_mean, fm.all(1)


def write_report(root: str) -> str:
    """Write ``report.md``, ``report_stats.png`` and ``report_scene.png`` into ``root``."""
    plt = pyplot()

    with open(os.path.join(root, "manifest.json")) as f:
        manifest = json.load(f)
    splits: Dict[str, Dict[str, float]] = {}
    inter = np.zeros(3, np.int64)
    light = np.zeros(3, np.int64)
    hidden = known_hidden = lights_total = 0
    speeds: List[np.ndarray] = []
    best = (-1, None, None)
    for e in manifest["scenarios"]:
        doc = read_shard(os.path.join(root, e["shard"]))
        sp = splits.setdefault(e["split"], {"scenarios": 0, "scenes": 0, "actor_samples": 0,
                                            "full_future": 0, "target": 0, "networks": set()})
        sp["scenarios"] += 1
        sp["networks"].add(e.get("network"))
        for s in doc["samples"]:
            sp["scenes"] += 1
            pm, fm, full = sample_speed_stats(s)
            sp["actor_samples"] += len(pm)
            sp["full_future"] += int(full.sum())
            sp["target"] += int((full & (np.abs(fm - pm) >= TARGET_SPEED_CHANGE)).sum())
            speeds.append(pm)
            el = s["edge_labels"].astype(np.int64)
            inter += np.bincount(el[el >= 0], minlength=3)[:3]
            ll = s["light_labels"].astype(np.int64)
            light += np.bincount(ll[ll >= 0], minlength=3)[:3]
            is_light = s["node_type"] >= 3
            lights_total += int(is_light.sum())
            hidden += int(s["light_hidden"].sum())
            known_hidden += int((s["light_hidden"] & (ll >= 0)).sum())
            score = int((el > 0).sum())
            # prefer a training scene (never shown: test networks), most labelled interactions
            rank = score + (10_000 if e["split"] == "train" else 0)
            if rank > best[0] and len(s["node_ids"]) <= 40 and int(s["is_actor"].sum()) >= 2:
                best = (rank, s, e)
    lines = ["# Dataset report", "", f"Folder `{root}`, code version `{manifest.get('code_version')}`, "
             f"parameters `{json.dumps(manifest.get('params', {}).get('stride'))}` s stride, raster "
             f"{manifest['params']['pipeline_config']['raster']['resolution']} m/px.", "",
             "| split | networks | scenarios | scenes | actor-samples | with full 6 s future | target subset |",
             "|---|---|---|---|---|---|---|"]
    for name, sp in sorted(splits.items()):
        lines.append(f"| {name} | {len(sp['networks'])} | {sp['scenarios']} | {sp['scenes']} | {sp['actor_samples']} | "
                     f"{sp['full_future']} | {sp['target']} |")
    tot = max(int(inter.sum()), 1)
    lines += ["", "## Interaction labels (actor-actor edges)", "",
              "| label | count | share | paper (internal dataset) |", "|---|---|---|---|"]
    for k, (name, paper) in enumerate(zip(INTERACTION_NAMES, ("91 %", "4.5 %", "4.5 %"))):
        lines.append(f"| {name} | {int(inter[k])} | {100 * inter[k] / tot:.1f} % | {paper} |")
    ltot = max(int(light.sum()), 1)
    lines += ["", "## Traffic-light nodes", "",
              f"{lights_total} light nodes; {hidden} ({100 * hidden / max(lights_total, 1):.1f} %) hidden "
              f"(UNKNOWN in the input), {known_hidden} of them with a true state label.", "",
              "| true state | count | share |", "|---|---|---|"]
    for k, name in enumerate(LIGHT_CLASS_NAMES):
        lines.append(f"| {name} | {int(light[k])} | {100 * light[k] / ltot:.1f} % |")
    allspeed = np.concatenate(speeds) if speeds else np.zeros(0)
    if len(allspeed):
        lines += ["", "## Speeds", "", f"Past mean speed of actor-samples: mean {allspeed.mean():.2f} m/s, "
                  f"median {np.median(allspeed):.2f}, 95th pct {np.percentile(allspeed, 95):.2f}, "
                  f"stopped (< 0.5 m/s) {100 * np.mean(allspeed < 0.5):.1f} %."]
    fig, axs = plt.subplots(1, 3, figsize=(13, 3.5))
    axs[0].hist(allspeed, bins=40, color="tab:blue")
    axs[0].set_title("past mean speed (m/s)")
    axs[1].bar(INTERACTION_NAMES, inter / tot * 100, color=["0.6", "tab:green", "tab:red"])
    axs[1].set_title("interaction label share (%)")
    axs[2].bar(LIGHT_CLASS_NAMES, light / ltot * 100, color=["red", "gold", "green"])
    axs[2].set_title("true light state share (%)")
    fig.tight_layout()
    fig.savefig(os.path.join(root, "report_stats.png"), dpi=100)
    plt.close(fig)
    lines += ["", "![statistics](report_stats.png)", ""]
    if best[1] is not None:
        bag = best[2]["bag"]
        map_path = best[2].get("map") or os.path.splitext(bag)[0] + ".map.json.gz"
        render_dataset_sample(unpack_sample(best[1]), map_path, os.path.join(root, "report_scene.png"),
                     f"{best[2]['name']}: true futures, GOING (green) / YIELDING (red)")
        lines += ["## One scene", "", f"Scenario `{best[2]['name']}` at t = {best[1]['stamp']:.1f} s: map, true "
                  "6 s futures, autolabelled GOING (green) / YIELDING (red) edges, and the rasters of two actors.",
                  "", "![scene](report_scene.png)", ""]
    path = os.path.join(root, "report.md")
    with open(path, "w") as f:
        f.write("\n".join(lines))
    return path


# ------------------------------------------------------------------------------ v1 vs v2 labels
GAP_BINS = np.arange(0.0, 12.5, 0.5)
WINDOWS = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 6.0)


def label_samples(record, config: PipelineConfig, stride: float):
    """Per sample of ``record`` (built with the v1 labels): (v1 labels (K,), v2 labels (K,), v1 gaps (K,),
    v2 diagnostics, (look-ahead positions (A, 1 + L, 2), mask (A, 1 + L), pairs (2, K), stamp)) over
    its K actor -> actor edges."""
    for b in build_scenario_samples(record, config, stride=stride, labels="v1"):
        if not b.num_edges:
            continue
        src, dst = b.edge_index
        aa = b.is_actor[src] & b.is_actor[dst]
        if not aa.any():
            continue
        actors = np.flatnonzero(b.is_actor)
        remap = -np.ones(b.num_nodes, np.int64)
        remap[actors] = np.arange(len(actors))
        pairs = np.stack([remap[src[aa]], remap[dst[aa]]])
        sizes = b.actor_sizes[actors] if b.actor_sizes is not None else np.tile([4.5, 1.8], (len(actors), 1))
        dt = config.history.dt
        pos, mask = lookahead_paths(b, record, actors, dt)
        h = 1 + config.history.horizon
        t1 = conflict_times(pos[:, :h], mask[:, :h], sizes, pairs, dt=dt)
        diag: Dict[str, np.ndarray] = {}
        v2 = label_interactions_v2(pos, mask, sizes, pairs, dt=dt, headings=b.node_poses[actors, 2].astype(np.float64),
                                   horizon=config.history.horizon * dt, diagnostics=diag)
        yield b.edge_labels[aa], v2, np.abs(t1[:, 0] - t1[:, 1]), diag, (pos, mask, pairs, float(b.scene_stamps[0]))


def compare_labels(bags: Sequence[str], out_dir: str, stride: float = 2.0,
                   config: Optional[PipelineConfig] = None) -> str:
    """Write the v1 / v2 label comparison of ``bags`` into ``out_dir`` (module docstring); -> the .md path."""
    plt = pyplot()

    config = config or PipelineConfig(raster=RasterSpec(resolution=2.0))
    os.makedirs(out_dir, exist_ok=True)
    counts = {"v1": np.zeros(4, np.int64), "v2": np.zeros(4, np.int64)}  # IGN, GO, YLD, unlabelled
    confusion = np.zeros((4, 4), np.int64)
    gaps_v1: List[np.ndarray] = []
    gaps_conf: List[np.ndarray] = []
    gave_way: List[np.ndarray] = []
    gaps_v2_pos: List[np.ndarray] = []
    stops = 0
    scenes = 0
    examples: Dict[str, tuple] = {}
    names = []
    for bag in bags:
        record = read_scenario(bag)
        names.append(record.name)
        for v1, v2, g1, d, (pos, mask, pairs, stamp) in label_samples(record, config, stride):
            scenes += 1
            for key, sel in _example_kinds(v1, v2, d):
                hit = np.flatnonzero(sel)
                if key not in examples and len(hit):
                    e = int(hit[0])
                    i, j = pairs[:, e]
                    examples[key] = (record.map_data, pos[[i, j]], mask[[i, j]], int(v1[e]), int(v2[e]),
                                     float(d["gap"][e]), f"{record.name} t={stamp:.0f} s")
            k1 = np.where(v1 < 0, 3, v1)
            k2 = np.where(v2 < 0, 3, v2)
            counts["v1"] += np.bincount(k1, minlength=4)[:4]
            counts["v2"] += np.bincount(k2, minlength=4)[:4]
            np.add.at(confusion, (k1, k2), 1)
            # one entry per unordered pair: the GOING edge (labels are antisymmetric)
            gaps_v1.append(g1[v1 == 1])
            c = d["conflict"] & ~d["following"] & (d["first"] <= config.history.horizon * config.history.dt)
            gaps_conf.append(d["gap"][c])
            gave_way.append(d["later_gave_way"][c])
            gaps_v2_pos.append(d["gap"][(v2 == 1) & np.isfinite(d["gap"])])
            stops += int(np.sum((v2 == 1) & (d["waits"][:, 0] | d["waits"][:, 1])))
    g1 = np.concatenate(gaps_v1) if gaps_v1 else np.zeros(0)
    gc = np.concatenate(gaps_conf) if gaps_conf else np.zeros(0)
    gw = np.concatenate(gave_way) if gave_way else np.zeros(0, bool)
    g2 = np.concatenate(gaps_v2_pos) if gaps_v2_pos else np.zeros(0)
    # conflicts come twice (both directions): halve the pair counts by keeping every value (same shares)
    cls = ["IGNORING", "GOING", "YIELDING", "unlabelled"]
    lines = ["# Interaction labels v1 vs v2", "",
             f"{len(bags)} bags ({', '.join(names)}), {scenes} samples every {stride:g} s, actor -> actor edges "
             "of the all-pairs graph.  v1: any paths crossing within 6 s, first to arrive goes.  v2: "
             f"`tgn_ros.interactions.autolabel_v2.label_interactions_v2` (gap window {GAP_WINDOW:g} s, 12 s look-ahead, stop "
             "rule, same-lane followers IGNORING, unlabelled class).", "",
             "| label | v1 count | v1 share | v2 count | v2 share |", "|---|---|---|---|---|"]
    for k, name in enumerate(cls):
        t1, t2 = max(int(counts["v1"].sum()), 1), max(int(counts["v2"].sum()), 1)
        lines.append(f"| {name} | {int(counts['v1'][k])} | {100 * counts['v1'][k] / t1:.3f} % | "
                     f"{int(counts['v2'][k])} | {100 * counts['v2'][k] / t2:.3f} % |")
    lines += ["", "Confusion (rows v1, columns v2):", "", "| v1 \\ v2 | " + " | ".join(cls) + " |",
              "|---|" + "---|" * 4]
    for k, name in enumerate(cls):
        lines.append(f"| {name} | " + " | ".join(str(int(x)) for x in confusion[k]) + " |")
    lines += ["", f"v2 GOING edges from the stop rule (a waiting actor): {stops}.", "",
              "## Arrival-time gaps", ""]

    def q(x, p):
        return f"{np.percentile(x, p):.2f}" if len(x) else "n/a"

    lines += [f"v1 GOING / YIELDING pairs: {len(g1)}, gap median {q(g1, 50)} s, share over 3 s "
              f"{100 * np.mean(g1 > 3.0) if len(g1) else float('nan'):.1f} %.",
              f"v2 conflicts (centrelines within 0.5 m, not following, first arrival within 6 s, 12 s look-ahead; "
              f"each pair counted once per direction): {len(gc)}, of which the later actor gave way "
              f"(slowed below half its speed / 1 m/s before arriving): {int(gw.sum())}; gap median give-way "
              f"{q(gc[gw], 50)} s, other {q(gc[~gw], 50)} s.", "",
              "| window (s) | give-way conflicts inside | other conflicts inside |", "|---|---|---|"]
    for w in WINDOWS:
        a = 100 * np.mean(gc[gw] <= w) if gw.any() else float("nan")
        b = 100 * np.mean(gc[~gw] <= w) if (~gw).any() else float("nan")
        lines.append(f"| {w:g} | {a:.1f} % | {b:.1f} % |")
    fig, axs = plt.subplots(1, 2, figsize=(12, 4))
    axs[0].hist(g1, bins=GAP_BINS, color="tab:blue", alpha=0.8, label="v1 GOING / YIELDING")
    axs[0].hist(g2, bins=GAP_BINS, color="tab:red", alpha=0.6, label="v2 GOING / YIELDING")
    axs[0].set_xlabel("arrival-time gap |t_i - t_j| (s)")
    axs[0].set_ylabel("edges")
    axs[0].legend(fontsize=8)
    axs[1].hist([gc[gw], gc[~gw]], bins=GAP_BINS, stacked=True, color=["tab:green", "0.6"],
                label=["later actor gave way", "other"])
    axs[1].axvline(GAP_WINDOW, color="k", ls="--", lw=1, label=f"window {GAP_WINDOW:g} s")
    axs[1].set_xlabel("v2 conflict gap (s), 12 s look-ahead")
    axs[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "labels_gaps.png"), dpi=100)
    plt.close(fig)
    lines += ["", "![gaps](labels_gaps.png)", ""]
    if examples:
        render_label_examples({k: examples[k] for k in _KINDS if k in examples},
                              os.path.join(out_dir, "labels_examples.png"))
        lines += ["## Examples", "", "One pair per kind (the first met): both actors' look-ahead paths (12 s), the "
                  "dot at the current position, the cross at 6 s; labels of the first actor towards the second.",
                  "", "![examples](labels_examples.png)", ""]
    path = os.path.join(out_dir, "labels_v1_v2.md")
    with open(path, "w") as f:
        f.write("\n".join(lines))
    return path


_KINDS = ("v2 GOING by the gap window", "v2 GOING by the stop rule", "v1 GOING, v2 IGNORING",
          "v1 GOING, v2 unlabelled", "v2 IGNORING, same-lane following", "v2 unlabelled, near miss")


def _example_kinds(v1, v2, d):
    """(kind, (K,) bool) for the example pictures."""
    waits = d["waits"][:, 0] | d["waits"][:, 1]
    return [(_KINDS[0], (v2 == 1) & ~waits), (_KINDS[1], (v2 == 1) & waits), (_KINDS[2], (v1 == 1) & (v2 == 0)),
            (_KINDS[3], (v1 == 1) & (v2 < 0)), (_KINDS[4], (v2 == 0) & d["following"] & d["near"]),
            (_KINDS[5], (v2 < 0) & d["near"] & ~d["conflict"])]


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tgn_ros.training.dataset_report", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("report", help="the report of a built dataset (written into it)")
    r.add_argument("dataset")
    c = sub.add_parser("compare-labels", help="interaction labels v1 vs v2 on a few bags")
    c.add_argument("--bags", nargs="+", required=True, help="recorded .mcap bags")
    c.add_argument("--out", required=True)
    c.add_argument("--stride", type=float, default=2.0, help="seconds between samples")
    args = p.parse_args(argv)
    if args.cmd == "report":
        print(write_report(args.dataset))
        return 0
    missing = [b for b in args.bags if not os.path.isfile(b)]
    if missing:
        print(f"dataset_report: no such bag(s): {missing}", file=sys.stderr)
        return 2
    path = compare_labels(args.bags, args.out, args.stride)
    with open(path) as f:
        print(f.read())
    return 0


if __name__ == "__main__":
    sys.exit(main())
