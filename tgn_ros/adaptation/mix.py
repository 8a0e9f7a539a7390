"""Scenes from elsewhere (``--mix DIR``: built datasets, e.g. SUMO or NGSIM) mixed into the
training split of a site's dataset, so fine-tuning keeps seeing the traffic the model knew.

``mixed_manifest`` writes a dataset folder holding only a ``manifest.json`` whose entries point
at the shards where they are (absolute paths; ``GraphDataset`` joins them to nothing): every
entry of the site's dataset as it is, then whole training shards of the ``--mix`` datasets, in
an order drawn from the seed, until their samples make up ``share`` of the training samples (a
shard that would overshoot the target by half is passed over; the share reached is recorded in
the manifest's ``mix`` field).  The mixed datasets must have been built with the site dataset's
pipeline configuration and labels (``AdaptInputError`` naming the dataset and the setting).
"""
from __future__ import annotations

import json
import os
from typing import Dict, List, Sequence

import numpy as np

from .recordings import AdaptInputError

MANIFEST = "manifest.json"


def _load(folder: str) -> Dict[str, object]:
    path = os.path.join(folder, MANIFEST)
    if not os.path.isfile(path):
        raise AdaptInputError(f"--mix {folder}: no {MANIFEST} (a dataset built with tgn build-dataset)")
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def _differences(a: Dict[str, object], b: Dict[str, object], prefix: str = "") -> List[str]:
    """Dotted keys whose values differ between two nested dicts."""
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _differences(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append(f"{prefix}{k}: {vb!r} (site: {va!r})")
    return out


def mixed_manifest(site_dir: str, mixes: Sequence[str], share: float, seed: int, out_dir: str) -> Dict[str, object]:
    """Write ``out_dir/manifest.json`` (module docstring) and return it."""
    site = _load(site_dir)
    entries = [dict(e, shard=os.path.abspath(os.path.join(site_dir, e["shard"]))) for e in site["scenarios"]]
    site_train = sum(int(e["samples"]) for e in entries if e.get("split") == "train")
    pool = []
    for folder in mixes:
        m = _load(folder)
        want = {"pipeline_config": site["params"]["pipeline_config"], "labels": site["params"].get("labels", "v1")}
        have = {"pipeline_config": m["params"]["pipeline_config"], "labels": m["params"].get("labels", "v1")}
        diff = _differences(want, have)
        if diff:
            raise AdaptInputError(f"--mix {folder}: built with other settings than the site's dataset: "
                                  + "; ".join(diff[:4]))
        pool += [dict(e, shard=os.path.abspath(os.path.join(folder, e["shard"])), split="train",
                      mixed_from=os.path.abspath(folder))
                 for e in m["scenarios"] if e.get("split") == "train" and int(e.get("samples", 0)) > 0]
    target = share / (1.0 - share) * site_train if pool else 0.0
    picked, total = [], 0
    for i in np.random.default_rng([seed, 7]).permutation(len(pool)):
        n = int(pool[i]["samples"])
        if total >= target:
            break
        if picked and total + n > 1.5 * target:
            continue
        picked.append(pool[i])
        total += n
    manifest = dict(site, scenarios=entries + picked,
                    mix={"datasets": [os.path.abspath(d) for d in mixes], "share_asked": share,
                         "site_train_samples": site_train, "mixed_samples": total, "mixed_shards": len(picked),
                         "share": total / (total + site_train) if total + site_train else 0.0})
    os.makedirs(out_dir, exist_ok=True)
    tmp = os.path.join(out_dir, MANIFEST + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(manifest, f, indent=1)
    os.replace(tmp, os.path.join(out_dir, MANIFEST))
    return manifest
