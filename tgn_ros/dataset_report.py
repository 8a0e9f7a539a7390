"""Markdown + PNG report of a built dataset (``tgn build-dataset`` writes it next to the data).

Figures: scenes and actor-samples per split, interaction label shares (vs the paper's 91 / 4.5 /
4.5 % IGNORING / GOING / YIELDING), light-state shares and hidden-light share, speed
distribution, the paper's "target" subset (future mean speed differs from past mean speed by
>= 5 m/s), and one rendered scene: its map, two node rasters and the autolabelled edges.
"""
from __future__ import annotations

import json
import os
from typing import Dict, List

import numpy as np

from .config import MAP_CHANNELS
from .dataset import read_shard, unpack_sample
from .map_format import load_map
from .types import INTERACTION_NAMES, LIGHT_CLASS_NAMES

TARGET_SPEED_CHANGE = 5.0  # m/s, paper's "target" subset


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


def _colour_raster(r: np.ndarray) -> np.ndarray:
    """(C, H, W) uint8 -> (H, W, 3) float composite, one colour per map channel."""
    colours = np.array([[0.6, 0.6, 0.6], [1.0, 0.6, 0.0], [0.0, 0.6, 1.0], [0.3, 0.3, 0.3],
                        [1.0, 1.0, 0.0], [1.0, 0.0, 1.0], [0.0, 0.9, 0.3]] + [[1, 0, 0]] * 8)
    img = np.zeros(r.shape[1:] + (3,))
    for c in range(r.shape[0]):
        m = r[c] > 0
        img[m] = colours[min(c, len(colours) - 1)]
    return img


def render_scene(sample: Dict[str, object], map_path: str, out_png: str, title: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b = unpack_sample(sample)
    m = load_map(map_path) if map_path and os.path.isfile(map_path) else None
    fig = plt.figure(figsize=(15, 6))
    ax = fig.add_subplot(1, 3, 1)
    actors = np.flatnonzero(b.is_actor)
    labelled = b.edge_index[:, b.edge_labels > 0].ravel() if b.num_edges else np.zeros(0, np.int64)
    focus = labelled if len(labelled) else actors
    centre = b.node_poses[focus, :2].mean(0) if len(focus) else np.zeros(2)
    if m is not None:
        for lane in m.lanes:
            ax.plot(*lane.left_boundary.T, color="0.8", lw=0.5)
            ax.plot(*lane.right_boundary.T, color="0.8", lw=0.5)
            ax.plot(*lane.centerline.T, color="0.9", lw=0.4, ls=":")
    cols = {0: "0.75", 1: "tab:green", 2: "tab:red"}
    if b.num_edges:
        for (i, j), lab in zip(b.edge_index.T, b.edge_labels):
            if lab <= 0:
                continue
            p, q = b.node_poses[i, :2], b.node_poses[j, :2]
            ax.annotate("", xy=q, xytext=p, arrowprops=dict(arrowstyle="->", color=cols[int(lab)], lw=1.2))
    for row in range(b.num_nodes):
        x, y, h = b.node_poses[row]
        if b.is_actor[row]:
            fut = b.future[row]
            mask = b.future_mask[row]
            # node frame -> map: x right, y forward
            fx = x + fut[:, 0] * np.sin(h) + fut[:, 1] * np.cos(h)
            fy = y - fut[:, 0] * np.cos(h) + fut[:, 1] * np.sin(h)
            ax.plot(fx[mask], fy[mask], color="tab:blue", lw=0.8, alpha=0.7)
            ax.plot(x, y, "s", color="tab:blue", ms=4)
            ax.text(x, y, b.node_ids[row], fontsize=6, clip_on=True)
        else:
            t = int(np.argmax(b.node_types[row]))
            ax.plot(x, y, "o", color={1: "darkred", 2: "orange", 3: "red", 4: "green", 5: "gold", 6: "k"}.get(t, "k"), ms=5)
    ax.set_xlim(centre[0] - 80, centre[0] + 80)
    ax.set_ylim(centre[1] - 80, centre[1] + 80)
    ax.set_aspect("equal")
    ax.set_title(title or "scene: true futures (blue), GOING (green) / YIELDING (red) edges", fontsize=9)
    shown = [r for r in dict.fromkeys(labelled.tolist()) if b.is_actor[r]][:2] or list(actors[:2])
    for k, row in enumerate(shown):
        a2 = fig.add_subplot(1, 3, 2 + k)
        a2.imshow(_colour_raster(b.rasters[row]))
        a2.set_title(f"raster of actor {b.node_ids[row]} (up = heading)", fontsize=9)
        a2.axis("off")
    fig.text(0.01, 0.01, "channels: " + ", ".join(MAP_CHANNELS), fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)


def write_report(root: str) -> str:
    """Write ``report.md``, ``report_stats.png`` and ``report_scene.png`` into ``root``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
        render_scene(best[1], map_path, os.path.join(root, "report_scene.png"),
                     f"{best[2]['name']}: true futures, GOING (green) / YIELDING (red)")
        lines += ["## One scene", "", f"Scenario `{best[2]['name']}` at t = {best[1]['stamp']:.1f} s: map, true "
                  "6 s futures, autolabelled GOING (green) / YIELDING (red) edges, and the rasters of two actors.",
                  "", "![scene](report_scene.png)", ""]
    path = os.path.join(root, "report.md")
    with open(path, "w") as f:
        f.write("\n".join(lines))
    return path
