"""``tgn simulate``: SUMO scenarios (networks x densities x seeds) recorded as MCAP bags.

    tgn simulate --preset {ci,demo,small,full} --out work_data/sim [--seed S] [--workers 2]
                 [--split train|val|test] [--limit N] [--occlusion F] [--occlusion-episode S] [--lefthand]

``--lefthand``: every scenario on the left-hand twin of its network (``tgn_ros.sumo.networks
.lefthand``: ``netconvert --lefthand``, network ``<name>_lh``) under the same scenario name, so
its seeds (demand, occlusion, ego, stamps) are those of the right-hand scenario: give it its own
``--out``.

Output (``--out``):

* ``<split>/<scenario>.mcap``            the bag (``tgn_ros.sumo.recording_bag`` lists the topics)
* ``<split>/<scenario>.map.json.gz``     its map (tgn_map v1)
* ``<split>/<scenario>.mcap.info.json``  the scenario info (same JSON as ``/scenario/info``, plus sizes)
* ``manifest.json``                      every scenario of the preset: network, split, seed, density,
                                         duration, paths, sizes, vehicles, actor-samples, wall time
* ``_cache/``                            built networks and demand (reused)

Presets (``preset_scenarios``; ``--seed S`` shifts every scenario seed):

* ``ci``    one tiny network (signalized + all-way stop), 20 s after a 10 s warm-up (a few seconds)
* ``demo``  the product demo: ``demo_corridor`` (one signalized and one all-way-stop intersection),
            50 s, half of the lights hidden for the whole scene; bag ``test/demo.mcap``
* ``small`` 4 train networks x 2 densities, 1 val, 2 test networks; 60 s each
* ``full``  all 12 train networks x 3 densities x 2 seeds, 2 val x 3 x 1, 3 test x 3 x 2; 100 s each
* ``varied`` extra training traffic for real roads (train split only, seeds after ``full``'s,
            100 s each): the 12 train networks x medium / high with a fifth of the vehicles
            halting once on their way for 15-90 s (``tgn_ros.sumo.demand.add_halts``; scenarios
            ``<network>__<density>__s<seed>__halts``), and the 3 highway-like networks
            (``tgn_ros.sumo.networks.HIGHWAY_SPECS``) x medium / high
* ``freeway`` wide freeway-like traffic (train split, 100 s after a 60 s warm-up): the 2 networks of
            ``tgn_ros.sumo.networks.FREEWAY_SPECS`` (5-6 lane roads at 22-29 m/s) x medium / high x 2 seeds

Deterministic from the seed (same seed -> same message payloads) and resumable: a scenario whose
bag exists is skipped (the bag is renamed into place last, so it is complete).
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from typing import Dict, List, Optional

from tqdm import tqdm

from ..sumo.networks import (FREEWAY_SPECS, HIGHWAY_SPECS, LEFTHAND_SUFFIX, build_network, get_network,
                             networks_for_split)
from ..sumo.record import record_scenario
from ..sumo.scenario import OcclusionSpec, ScenarioSpec

MANIFEST = "manifest.json"
PRESETS = ("ci", "demo", "small", "full", "varied", "freeway")
HALT_SHARE = 0.2
DENSITY_NAMES = ("low", "medium", "high")


def preset_scenarios(preset: str, seed: int = 0) -> List[ScenarioSpec]:
    """The scenarios of a preset (see module docstring), deterministic from ``seed``."""
    if preset == "ci":
        return [ScenarioSpec("ci_tiny", "high", seed + 1, duration=20.0, warmup=10.0,
                             occlusion=OcclusionSpec(0.5, 10.0), ego_min_lifetime=5.0)]
    if preset == "demo":
        return [ScenarioSpec("demo_corridor", "high", seed + 1, duration=50.0, warmup=20.0,
                             occlusion=OcclusionSpec(0.5, 0.0), ego_min_lifetime=15.0, name="demo")]
    if preset == "small":
        plan = [(networks_for_split("train")[:4], ("medium", "high"), 1),
                (networks_for_split("val")[:1], ("medium",), 1),
                (networks_for_split("test")[:2], ("medium",), 1)]
        duration, warmup = 60.0, 30.0
    elif preset == "varied":
        halts = [ScenarioSpec(net.name, dens, seed + 3, duration=100.0, warmup=40.0, halt_share=HALT_SHARE,
                              name=f"{net.name}__{dens}__s{seed + 3}__halts")
                 for net in networks_for_split("train") for dens in ("medium", "high")]
        return halts + [ScenarioSpec(net.name, dens, seed + 3, duration=100.0, warmup=40.0)
                        for net in HIGHWAY_SPECS for dens in ("medium", "high")]
    elif preset == "freeway":
        return [ScenarioSpec(net.name, dens, seed + 1 + k, duration=100.0, warmup=60.0)
                for net in FREEWAY_SPECS for dens in ("medium", "high") for k in range(2)]
    elif preset == "full":
        plan = [(networks_for_split("train"), DENSITY_NAMES, 2),
                (networks_for_split("val"), DENSITY_NAMES, 1),
                (networks_for_split("test"), DENSITY_NAMES, 2)]
        duration, warmup = 100.0, 40.0
    else:
        raise ValueError(f"unknown preset {preset!r}; expected one of {PRESETS}")
    out = []
    for nets, densities, n_seeds in plan:
        for net in nets:
            for dens in densities:
                for k in range(n_seeds):
                    out.append(ScenarioSpec(net.name, dens, seed + 1 + k, duration=duration, warmup=warmup))
    return out


def bag_path_for(out_dir: str, spec: ScenarioSpec) -> str:
    split = get_network(spec.network).split
    return os.path.join(out_dir, split, spec.scenario_name + ".mcap")


def _entry(spec: ScenarioSpec, bag: str, out_dir: str, info: Optional[Dict], wall: Optional[float]) -> Dict:
    net = get_network(spec.network)
    e = {"name": spec.scenario_name, "network": spec.network, "split": net.split, "seed": spec.seed,
         "density": spec.density, "duration_s": spec.duration, "warmup_s": spec.warmup,
         "bag": os.path.relpath(bag, out_dir),
         "map": os.path.relpath(bag[:-5] + ".map.json.gz", out_dir),
         "info": os.path.relpath(bag + ".info.json", out_dir)}
    if info is not None:
        e["occlusion"] = {k: info.get("occlusion", {}).get(k) for k in ("fraction", "episode_s")}
        files = info.get("files", {})
        stats = info.get("stats", {})
        e.update({"bag_bytes": files.get("bag_bytes"), "map_bytes": files.get("map_bytes"),
                  "messages": files.get("messages"), "vehicles": stats.get("vehicles"),
                  "mean_vehicles": stats.get("mean_vehicles"), "actor_samples": stats.get("actor_samples"),
                  "ego_track_id": info.get("ego_track_id"), "lights": len(info.get("lights", {}))})
    if wall is not None:
        e["wall_s"] = round(wall, 3)
    return e


def _run_one(spec: ScenarioSpec, bag: str, cache_dir: str) -> Dict:
    """Worker: record one scenario; returns its info dict plus wall time."""
    t0 = time.perf_counter()
    info = record_scenario(spec, bag, cache_dir)
    info["wall_s"] = time.perf_counter() - t0
    return info


def _read_info(bag: str) -> Optional[Dict]:
    try:
        with open(bag + ".info.json", encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _write_manifest(out_dir: str, preset: str, seed: int, entries: List[Dict]) -> str:
    done = [e for e in entries if "bag_bytes" in e]
    doc = {"format": "tgn_sim_manifest", "version": 1, "preset": preset, "seed": seed,
           "scenarios": entries,
           "totals": {"scenarios": len(entries), "complete": len(done),
                      "bag_bytes": sum(e["bag_bytes"] or 0 for e in done),
                      "actor_samples": {s: sum(e.get("actor_samples") or 0 for e in done if e["split"] == s)
                                        for s in ("train", "val", "test")},
                      "wall_s": round(sum(e.get("wall_s", 0.0) for e in done), 2)}}
    path = os.path.join(out_dir, MANIFEST)
    with open(path + ".tmp", "w", encoding="utf-8") as f:
        json.dump(doc, f, indent=1)
    os.replace(path + ".tmp", path)
    return path


def simulate(preset: str, out_dir: str, seed: int = 0, workers: int = 1, split: Optional[str] = None,
             limit: Optional[int] = None, progress: bool = True,
             occlusion: Optional[OcclusionSpec] = None, lefthand: bool = False) -> Dict:
    """Record every scenario of ``preset`` not yet complete under ``out_dir``; returns the manifest.

    ``lefthand``: on the left-hand twins of the networks, under the same scenario names (module docstring).

    ``occlusion`` replaces the preset's occlusion settings (scenarios already recorded keep theirs:
    the manifest lists each scenario's setting).
    """
    scenarios = preset_scenarios(preset, seed)
    if occlusion is not None:
        scenarios = [replace(s, occlusion=occlusion) for s in scenarios]
    if lefthand:
        scenarios = [replace(s, network=s.network + LEFTHAND_SUFFIX, name=s.scenario_name) for s in scenarios]
    if split is not None:
        scenarios = [s for s in scenarios if get_network(s.network).split == split]
    if limit is not None:
        scenarios = scenarios[:limit]
    os.makedirs(out_dir, exist_ok=True)
    cache_dir = os.path.join(out_dir, "_cache")
    for name in sorted({s.network for s in scenarios}):  # build networks once, before the workers
        build_network(get_network(name), os.path.join(cache_dir, "networks"))
    old = {}
    try:
        with open(os.path.join(out_dir, MANIFEST), encoding="utf-8") as f:
            old = {e["name"]: e for e in json.load(f).get("scenarios", [])}
    except (OSError, ValueError, KeyError, TypeError):
        pass
    bags = {s.scenario_name: bag_path_for(out_dir, s) for s in scenarios}
    entries: Dict[str, Dict] = {}
    todo = []
    for s in scenarios:
        bag = bags[s.scenario_name]
        if os.path.isfile(bag) and _read_info(bag) is not None:
            entries[s.scenario_name] = _entry(s, bag, out_dir, _read_info(bag), old.get(s.scenario_name, {}).get("wall_s"))
        else:
            todo.append(s)
    failures = []
    bar = tqdm(total=len(scenarios), initial=len(scenarios) - len(todo), desc=f"simulate {preset}", unit="scenario",
               disable=not progress)

    def finish(s: ScenarioSpec, info: Optional[Dict], err: Optional[str]) -> None:
        bag = bags[s.scenario_name]
        if err is not None:
            e = _entry(s, bag, out_dir, None, None)
            e["error"] = err
            failures.append(f"{s.scenario_name}: {err}")
        else:
            e = _entry(s, bag, out_dir, info, info.get("wall_s"))
            e["timing"] = info.get("timing")
        entries[s.scenario_name] = e
        bar.update(1)
        _write_manifest(out_dir, preset, seed, [entries[x.scenario_name] for x in scenarios if x.scenario_name in entries])

    if workers <= 1 or len(todo) <= 1:
        for s in todo:
            try:
                finish(s, _run_one(s, bags[s.scenario_name], cache_dir), None)
            except Exception as exc:  # noqa: BLE001 - one bad scenario must not stop the others
                finish(s, None, f"{type(exc).__name__}: {exc}")
    else:
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
            futs = {ex.submit(_run_one, s, bags[s.scenario_name], cache_dir): s for s in todo}
            for fut in as_completed(futs):
                s = futs[fut]
                try:
                    finish(s, fut.result(), None)
                except Exception as exc:  # noqa: BLE001
                    finish(s, None, f"{type(exc).__name__}: {exc}")
    bar.close()
    path = _write_manifest(out_dir, preset, seed, [entries[s.scenario_name] for s in scenarios])
    with open(path, encoding="utf-8") as f:
        doc = json.load(f)
    doc["failures"] = failures
    return doc


def main(argv: Optional[List[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="tgn simulate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", choices=PRESETS, default="ci")
    p.add_argument("--out", default="work_data/sim", help="output folder (bags, maps, manifest)")
    p.add_argument("--seed", type=int, default=0, help="base seed (every scenario seed is derived from it)")
    p.add_argument("--workers", type=int, default=1, help="parallel SUMO processes")
    p.add_argument("--split", choices=("train", "val", "test"), default=None, help="only this split")
    p.add_argument("--limit", type=int, default=None, help="only the first N scenarios (smoke runs)")
    p.add_argument("--occlusion", type=float, default=None,
                   help="fraction of lights reported UNKNOWN (overrides the preset; default 0.3)")
    p.add_argument("--occlusion-episode", type=float, default=None,
                   help="seconds between re-draws of the hidden lights (0 = fixed per scenario)")
    p.add_argument("--lefthand", action="store_true",
                   help="the left-hand twins of the networks (netconvert --lefthand), same scenario names and seeds")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    occ = None
    if args.occlusion is not None or args.occlusion_episode is not None:
        base = OcclusionSpec()
        try:
            occ = OcclusionSpec(base.fraction if args.occlusion is None else args.occlusion,
                                base.episode_s if args.occlusion_episode is None else args.occlusion_episode)
        except ValueError as exc:
            p.error(str(exc))
    t0 = time.perf_counter()
    doc = simulate(args.preset, args.out, args.seed, args.workers, args.split, args.limit, not args.no_progress, occ,
                   args.lefthand)
    tot = doc["totals"]
    print(f"simulate {args.preset}: {tot['complete']}/{tot['scenarios']} scenarios in {args.out} "
          f"({tot['bag_bytes'] / 1e6:.1f} MB of bags, actor-samples {tot['actor_samples']}, "
          f"{time.perf_counter() - t0:.1f} s)")
    for f in doc["failures"]:
        print(f"  FAILED {f}", file=sys.stderr)
    return 1 if doc["failures"] else 0
