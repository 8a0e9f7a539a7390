"""The NGSIM scenarios in CommonRoad format, as shipped in a folder of the layout
``bsd3/scenarios/*.xml`` + ``unverified/scenarios/NGSIM/{Lankershim,Peachtree,US101}/*.xml``,
imported with their splits (``import_ngsim``, ``ngsim_splits``):

* ``val`` / ``test``: the Lankershim recording-2 and Peachtree recording-4 scenarios
  (``USA_Lanker-2_*``, ``USA_Peach-4_*``), the only ones with full 8 s windows at signalized
  junctions.  Per recording, the scenarios left after removing copies (below) are sorted by their
  number and dealt in turn, each to the split that holds fewer of them so far (``val`` on a tie:
  the first to ``val``, the second to ``test``, ...); scenarios that share a vehicle
  (``shared_vehicles``) go with the first of them, so every vehicle is in one split.
* ``train``: every other scenario (the ``bsd3`` ones, US-101, Lankershim-1, Peachtree-1 to -3),
  except copies of a ``val`` / ``test`` scenario and scenarios that share a vehicle with one.

Copies: the unverified set holds several planning problems of one recording (``USA_US101-2_1_T-1``,
``USA_US101-2_2_S-1``, ...), the same tracks less the planning problem's ego vehicle, and copies of
``bsd3`` scenarios under other names (``USA_US101-17_2_T-1`` is ``bsd3``'s ``USA_US101-17_1_T-1``).
A scenario counts as a copy of another when at least ``COPY_SHARE`` of its obstacles start at the
same place and time step (``obstacle_starts``); of a group of copies only one is kept (the ``bsd3``
one, else the one with the most obstacles), else a recording would count two to six times.
"""
from __future__ import annotations

import glob
import json
import os
import re
import xml.etree.ElementTree as ET
from typing import Callable, Dict, FrozenSet, List, Optional, Set, Tuple, Union

from .commonroad import import_commonroad
from .recording import INFO_FORMAT

# the held-out recordings: (recording, scenario number)
_HELD_OUT = re.compile(r"USA_(Lanker-2|Peach-4)_(\d+)_")
LOCATIONS = ("Lankershim", "Peachtree", "US101")
# share of a scenario's obstacles that another scenario must hold for the first to be its copy
COPY_SHARE = 0.5
# a vehicle of one scenario is in another when this share of its positions (0.1 m grid), and at
# least SHARED_MIN_POINTS of them, are positions of one vehicle there
SHARED_SHARE = 0.3
SHARED_MIN_POINTS = 5

Start = Tuple[float, float, int]


def _scenario_root(source: Union[str, ET.Element]) -> ET.Element:
    """The XML root of a CommonRoad scenario: ``source`` is its file or its parsed root."""
    return source if isinstance(source, ET.Element) else ET.parse(source).getroot()


def obstacle_starts(source: Union[str, ET.Element]) -> FrozenSet[Start]:
    """The (x, y, time step) where each dynamic obstacle of a CommonRoad scenario (file or parsed
    root) starts, x / y rounded to 0.1 m: what identifies a recording's tracks across files."""
    starts = set()
    for obstacle in _scenario_root(source).iter("dynamicObstacle"):
        x = obstacle.find("initialState/position/point/x")
        y = obstacle.find("initialState/position/point/y")
        t = obstacle.find("initialState/time/exact")
        if x is not None and y is not None and t is not None:
            starts.add((round(float(x.text), 1), round(float(y.text), 1), int(round(float(t.text)))))
    return frozenset(starts)


def vehicle_points(source: Union[str, ET.Element]) -> List[FrozenSet[Tuple[int, int]]]:
    """Per dynamic obstacle of a scenario (file or parsed root), the set of its positions on a
    0.1 m grid (time left out: scenarios cut from one recording count time from their own start)."""
    out = []
    for obstacle in _scenario_root(source).iter("dynamicObstacle"):
        pts = set()
        for state in list(obstacle.iter("initialState")) + list(obstacle.iter("state")):
            x = state.find("position/point/x")
            y = state.find("position/point/y")
            if x is not None and y is not None:
                pts.add((int(round(float(x.text) * 10)), int(round(float(y.text) * 10))))
        if pts:
            out.append(frozenset(pts))
    return out


def shared_vehicles(a: List[FrozenSet[Tuple[int, int]]], b: List[FrozenSet[Tuple[int, int]]]) -> int:
    """How many vehicles of ``a`` (``vehicle_points``) are also vehicles of ``b``."""
    owner: Dict[Tuple[int, int], Set[int]] = {}
    for j, pts in enumerate(b):
        for p in pts:
            owner.setdefault(p, set()).add(j)
    n = 0
    for pts in a:
        hits: Dict[int, int] = {}
        for p in pts:
            for j in owner.get(p, ()):
                hits[j] = hits.get(j, 0) + 1
        need = max(SHARED_MIN_POINTS, SHARED_SHARE * len(pts))
        if any(h >= need for h in hits.values()):
            n += 1
    return n


def copy_of(starts: FrozenSet[Start], others: Dict[str, FrozenSet[Start]]) -> Optional[str]:
    """The name of the first of ``others`` that holds at least ``COPY_SHARE`` of ``starts``, or None."""
    for name, theirs in others.items():
        if starts and len(starts & theirs) >= COPY_SHARE * len(starts):
            return name
    return None


def _keep_one_of_each_copy(paths: List[str], starts: Dict[str, FrozenSet[Start]], first: List[str],
                           log: Callable[[str], None], label: str) -> List[str]:
    """``paths`` less copies of each other: the ones in ``first``, then the fullest, are kept."""
    kept: Dict[str, FrozenSet[Start]] = {}
    order = sorted(paths, key=lambda p: (p not in first, -len(starts[p]), os.path.basename(p)))
    out = []
    for p in order:
        original = copy_of(starts[p], kept)
        if original is not None:
            log(f"{label}: {os.path.basename(p)} left out, a copy of {original}")
            continue
        kept[os.path.basename(p)] = starts[p]
        out.append(p)
    return out


def ngsim_splits(root: str, log: Callable[[str], None] = lambda _msg: None) -> Dict[str, List[str]]:
    """split -> scenario files under ``root`` (module docstring); ``log`` gets a line per file left
    out and per split decision."""
    bsd3 = sorted(glob.glob(os.path.join(root, "bsd3", "scenarios", "*.xml")))
    bsd3_names = {os.path.basename(p) for p in bsd3}
    unverified = [p for loc in LOCATIONS
                  for p in sorted(glob.glob(os.path.join(root, "unverified", "scenarios", "NGSIM", loc, "*.xml")))
                  if os.path.basename(p) not in bsd3_names]
    held = [p for p in unverified if _HELD_OUT.match(os.path.basename(p))]
    rest = bsd3 + [p for p in unverified if p not in held]
    starts: Dict[str, FrozenSet[Start]] = {}
    points: Dict[str, List[FrozenSet[Tuple[int, int]]]] = {}
    for p in held + rest:  # each file parsed once for both
        root = ET.parse(p).getroot()
        starts[p], points[p] = obstacle_starts(root), vehicle_points(root)
    held = _keep_one_of_each_copy(held, starts, [], log, "held out")
    held_starts = {os.path.basename(p): starts[p] for p in held}
    train = []
    for p in rest:
        original = copy_of(starts[p], held_starts)
        if original is not None:
            log(f"train: {os.path.basename(p)} left out, a copy of the held-out scenario {original}")
        else:
            train.append(p)
    train = _keep_one_of_each_copy(train, starts, bsd3, log, "train")
    # held-out scenarios that share a vehicle are dealt together (union-find over the pairs)
    group = {p: p for p in held}

    def find(p):
        while group[p] != p:
            p = group[p]
        return p
    for i, a in enumerate(held):
        for b in held[i + 1:]:
            if shared_vehicles(points[a], points[b]):
                group[find(b)] = find(a)
    out: Dict[str, List[str]] = {"train": [], "val": [], "test": []}
    for recording in sorted({_HELD_OUT.match(os.path.basename(p)).group(1) for p in held}):
        mine = [p for p in held if _HELD_OUT.match(os.path.basename(p)).group(1) == recording]
        mine.sort(key=lambda p: int(_HELD_OUT.match(os.path.basename(p)).group(2)))
        dealt: Dict[str, str] = {}
        count = {"val": 0, "test": 0}
        for p in mine:
            root_p = find(p)
            if root_p not in dealt:
                dealt[root_p] = "val" if count["val"] <= count["test"] else "test"
            count[dealt[root_p]] += 1
            out[dealt[root_p]].append(p)
    held_points = [v for p in held for v in points[p]]
    for p in train:
        n = shared_vehicles(points[p], held_points)
        if n:
            log(f"train: {os.path.basename(p)} left out, {n} of its vehicles are in val / test")
        else:
            out["train"].append(p)
    for split in out:
        out[split].sort()
    return out


def import_ngsim(root: str, out_dir: str, splits=("train", "val", "test"), objects_type: str = "markers",
                 log: Callable[[str], None] = print) -> List[Dict[str, object]]:
    """Import the scenarios of ``splits`` into ``out_dir/<split>/``; returns their infos."""
    files = ngsim_splits(root, log=log)
    if not any(files.values()):
        raise FileNotFoundError(f"{root!r}: no bsd3/scenarios or unverified/scenarios/NGSIM scenario files")
    infos = []
    for split in splits:
        split_dir = os.path.join(out_dir, split)
        names = set()
        for path in files.get(split, []):
            doc = import_commonroad(path, split_dir, objects_type=objects_type, split=split)
            for w in doc.get("warnings", []):
                log(f"warning: {w}")
            infos.append(doc)
            names.add(str(doc["name"]))
        for name in remove_stale(split_dir, names):
            log(f"{split}: removed {name} of an earlier import (not in this split now)")
        log(f"{split}: {len(files.get(split, []))} scenarios")
    return infos


def remove_stale(split_dir: str, names) -> List[str]:
    """Remove the recordings of an earlier NGSIM import in ``split_dir`` that are not in ``names``
    (a bag, its ``.info.json`` and map, and only where the info says this importer wrote them), so
    that a re-import leaves the split as the module docstring defines it; returns their names."""
    removed = []
    for info in sorted(glob.glob(os.path.join(split_dir, "*.mcap.info.json"))):
        name = os.path.basename(info)[:-len(".mcap.info.json")]
        if name in names:
            continue
        try:
            with open(info) as f:
                doc = json.load(f)
        except (OSError, ValueError):
            continue
        if doc.get("format") != INFO_FORMAT or not str(doc.get("dataset", "")).startswith("NGSIM"):
            continue
        for path in (os.path.join(split_dir, name + ".mcap"), info,
                     os.path.join(split_dir, str(doc.get("map_file", name + ".map.json.gz")))):
            if os.path.isfile(path):
                os.remove(path)
        removed.append(name)
    return removed
