"""``tgn build-dataset``: recorded bags -> sharded, labelled training samples + a report.

    tgn build-dataset --bags work_data/sim [MORE_FOLDERS ...] --out work_data/dataset [--stride 0.5]
                      [--stride-for GLOB=SECONDS ...] [--include GLOB ...] [--resolution 0.5] [--elements-in-raster] [--labels v1|v2]
                      [--workers 2] [--ray off|auto|on] [--no-report]

Every bag (``*.mcap`` under the ``--bags`` folders whose name matches an ``--include`` pattern,
when given; its split, network and seed come from the scenario info
the simulator recorded) is replayed through the node's own pipeline (``ScenePipeline``) and
turned into one shard.  Resumable: a bag whose shard is complete (listed in the partial manifest
with the same parameters) is skipped.  The manifest records source bags (with size and sha256
prefix), seeds, code version and parameters (stride, pipeline config and, for v2, the
interaction label version: a dataset built with other labels is rebuilt); its hash goes into
exported models.  ``--labels``: the interaction autolabeler (``tgn_ros.interactions.autolabel``; v1 default).
``--stride-for GLOB=SECONDS``: bags whose file name matches GLOB are sampled every SECONDS instead
of ``--stride`` (first matching pattern wins), so that a few short recordings can give as many
scenes as they hold beside long simulated ones; each scenario's stride is in its manifest entry.
``--workers N`` local processes build N bags at a time; ``--ray auto`` runs one Ray task per bag
where Ray is installed (``tgn_ros.training.parallel``); the shards are the same either way.
"""
from __future__ import annotations

import argparse
import fnmatch
import glob
import json
import os
import subprocess
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from tqdm import tqdm

from msg_adapters.scenario import read_scenario

from .. import __version__
from ..config import HistorySpec, PipelineConfig, RasterSpec
from ..interactions.autolabel import LABEL_VERSIONS
from ..scene.map_cache import file_sha256
from ..training.dataset import build_scenario_samples, first_match
from ..training.dataset_report import write_report
from ..training.dataset_shards import pack_sample, write_shard
from ..training.parallel import RAY_CHOICES, RayUnavailable, resolve_engine, run_tasks

MANIFEST = "manifest.json"


def _code_version() -> str:
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        rev = ""
    return f"{__version__}+{rev}" if rev else __version__


def _build_one(bag: str, out_dir: str, config_dict: Dict, stride: float, labels: str = "v1",
               split: Optional[str] = None) -> Dict:
    """Worker: one bag -> one shard; returns its manifest entry (``split``: instead of the
    scenario info's)."""
    config = PipelineConfig.from_dict(config_dict)
    t0 = time.perf_counter()
    record = read_scenario(bag)
    samples, actors, full = [], 0, 0
    inter = np.zeros(3, np.int64)
    for b in build_scenario_samples(record, config, stride=stride, labels=labels):
        samples.append(pack_sample(b))
        actors += int(b.is_actor.sum())
        full += int((b.future_mask.all(axis=1) & b.is_actor).sum())
        el = b.edge_labels
        inter += np.bincount(el[el >= 0], minlength=3)[:3]
    shard = record.name + ".pkl"
    write_shard(os.path.join(out_dir, shard), samples, {"bag": os.path.basename(bag), "name": record.name})
    return {
        "name": record.name, "bag": os.path.abspath(bag), "bag_bytes": os.path.getsize(bag),
        "bag_sha256": file_sha256(bag)[:16], "split": split or str(record.info.get("split", "train")),
        "network": record.info.get("network"), "seed": record.info.get("seed"),
        "shard": shard, "stride": float(stride), "samples": len(samples), "actor_samples": actors,
        "actor_samples_full_future": full, "interaction_counts": inter.tolist(),
        "decode_drops": record.decode_drops, "seconds": round(time.perf_counter() - t0, 3),
    }


def _pipeline_config(args) -> PipelineConfig:
    return PipelineConfig(history=HistorySpec(), raster=RasterSpec(resolution=args.resolution,
                                                                   elements_in_raster=args.elements_in_raster))


def bag_stride(bag: str, stride: float, stride_for: Sequence[Tuple[str, float]] = ()) -> float:
    """Seconds between samples of ``bag``: that of the first ``stride_for`` (glob, seconds) pattern
    its file name matches, else ``stride``."""
    return float(first_match(os.path.basename(bag), stride_for, stride))


def parse_stride_for(text: str) -> Tuple[str, float]:
    """``GLOB=SECONDS`` -> (glob, seconds > 0); ValueError naming the problem otherwise."""
    pattern, sep, value = text.rpartition("=")
    if not sep or not pattern:
        raise ValueError(f"--stride-for {text!r}: expected GLOB=SECONDS")
    try:
        seconds = float(value)
    except ValueError:
        raise ValueError(f"--stride-for {text!r}: SECONDS must be a number") from None
    if not 0 < seconds < float("inf"):
        raise ValueError(f"--stride-for {text!r}: seconds must be finite and > 0")
    return pattern, seconds


def build(bags: List[str], out_dir: str, config: PipelineConfig, stride: float, workers: int,
          progress: bool = True, labels: str = "v1", stride_for: Sequence[Tuple[str, float]] = (),
          splits: Optional[Dict[str, str]] = None, engine: str = "local") -> Dict:
    """Build (or resume) a dataset; returns the manifest.  ``labels``: "v1" | "v2" autolabeler
    (stored in the manifest params only for v2, so v1 manifests stay as they were); ``stride_for``:
    (glob, seconds) per-bag strides (``bag_stride``; in the params only when given); ``splits``:
    bag path -> split, instead of each scenario info's (a shard does not depend on its split, so a
    resumed build only relabels its entries); ``engine``: ``local`` (``workers`` processes) or
    ``ray`` (one Ray task per bag, ``training.parallel``).  The shards and the manifest entries
    (but their ``seconds``) do not depend on ``workers`` or ``engine``."""
    if labels not in LABEL_VERSIONS:
        raise ValueError(f"labels must be one of {LABEL_VERSIONS}, got {labels!r}")
    split_of = {os.path.abspath(b): s for b, s in (splits or {}).items()}
    os.makedirs(out_dir, exist_ok=True)
    params = {"stride": stride, "pipeline_config": config.to_dict()}
    if labels != "v1":
        params["labels"] = labels
    if stride_for:
        params["stride_for"] = [[p, float(s)] for p, s in stride_for]
    mpath = os.path.join(out_dir, MANIFEST)
    done: Dict[str, Dict] = {}
    if os.path.isfile(mpath):
        with open(mpath) as f:
            old = json.load(f)
        if old.get("params") == params:
            done = {e["bag"]: e for e in old.get("scenarios", [])
                    if os.path.isfile(os.path.join(out_dir, e["shard"]))}
    for key, e in done.items():
        if key in split_of:
            e["split"] = split_of[key]
    todo = [b for b in bags if os.path.abspath(b) not in done]
    entries = dict(done)

    def save(final: bool) -> Dict:
        ordered = [entries[os.path.abspath(b)] for b in bags if os.path.abspath(b) in entries]
        manifest = {"format": "tgn_dataset", "version": 1, "code_version": _code_version(),
                    "params": params, "complete": final and len(ordered) == len(bags),
                    "scenarios": ordered}
        tmp = mpath + ".tmp"
        with open(tmp, "w") as f:
            json.dump(manifest, f, indent=1)
        os.replace(tmp, mpath)
        return manifest

    bar = tqdm(total=len(bags), initial=len(bags) - len(todo), desc="build-dataset", unit="bag",
               disable=not progress)
    t0 = time.perf_counter()
    jobs = [(b, out_dir, config.to_dict(), bag_stride(b, stride, stride_for), labels, split_of.get(os.path.abspath(b)))
            for b in todo]
    for e in run_tasks(_build_one, jobs, workers, engine):
        entries[e["bag"]] = e
        save(False)
        bar.update(1)
        bar.set_postfix(samples=sum(x["samples"] for x in entries.values()))
    bar.close()
    manifest = save(True)
    manifest["build_seconds"] = round(time.perf_counter() - t0, 1)
    return manifest


def select_bags(folders: Sequence[str], include: Sequence[str] = ()) -> List[str]:
    """Every *.mcap under ``folders`` (recursively) whose file name matches one of ``include``
    (fnmatch patterns; empty = all), sorted."""
    bags = sorted({b for d in folders for b in glob.glob(os.path.join(d, "**", "*.mcap"), recursive=True)})
    if include:
        bags = [b for b in bags if any(fnmatch.fnmatch(os.path.basename(b), pat) for pat in include)]
    return bags


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="tgn build-dataset", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bags", required=True, nargs="+",
                   help="folders with recorded *.mcap bags (searched recursively)")
    p.add_argument("--include", action="append", default=[], metavar="GLOB",
                   help="only bags whose file name matches one of these patterns (fnmatch, e.g. "
                        "'*__medium__s1.mcap'); default every bag")
    p.add_argument("--out", required=True, help="output dataset folder")
    p.add_argument("--stride", type=float, default=0.5, help="seconds between samples of a scenario")
    p.add_argument("--stride-for", action="append", default=[], metavar="GLOB=SECONDS",
                   help="another stride for bags whose file name matches GLOB (first match wins), "
                        "e.g. 'USA_*.mcap=0.1'")
    p.add_argument("--resolution", type=float, default=0.5, help="raster resolution m/px (paper: 0.2)")
    p.add_argument("--elements-in-raster", action="store_true",
                   help="traffic elements as raster channels instead of graph nodes (Table 3 row 2)")
    p.add_argument("--labels", choices=("v1", "v2"), default="v1",
                   help="interaction autolabeler (tgn_ros.interactions.autolabel; v2: gap window, 12 s look-ahead, stop rule)")
    p.add_argument("--workers", type=int, default=2, help="local worker processes (one bag each at a time)")
    p.add_argument("--ray", choices=RAY_CHOICES, default="off",
                   help="run the bags as Ray tasks (tgn_ros.training.parallel): auto = where Ray is installed, "
                        "else local workers; the output folder must be shared by the cluster's machines")
    p.add_argument("--no-report", action="store_true", help="skip the Markdown/PNG report")
    args = p.parse_args(argv)
    bags = select_bags(args.bags, args.include)
    if not bags:
        print(f"tgn build-dataset: no .mcap bags under {' '.join(args.bags)!r}"
              + (f" matching {' '.join(args.include)!r}" if args.include else ""), file=sys.stderr)
        return 2
    try:
        stride_for = [parse_stride_for(t) for t in args.stride_for]
    except ValueError as e:
        print(f"tgn build-dataset: {e}", file=sys.stderr)
        return 2
    try:
        engine = resolve_engine(args.ray, log=lambda m: print(f"tgn build-dataset: {m}", file=sys.stderr))
    except RayUnavailable as e:
        print(f"tgn build-dataset: error: {e}", file=sys.stderr)
        return 2
    config = _pipeline_config(args)
    manifest = build(bags, args.out, config, args.stride, args.workers, labels=args.labels, stride_for=stride_for,
                     engine=engine)
    total = {k: sum(e[k] for e in manifest["scenarios"]) for k in ("samples", "actor_samples")}
    by_split: Dict[str, int] = {}
    for e in manifest["scenarios"]:
        by_split[e["split"]] = by_split.get(e["split"], 0) + e["actor_samples"]
    print(f"dataset {args.out}: {len(manifest['scenarios'])} scenarios, {total['samples']} scenes, "
          f"{total['actor_samples']} actor-samples {by_split}, built in {manifest.get('build_seconds')} s")
    if not args.no_report:
        md = write_report(args.out)
        print(f"report: {md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
