"""The NGSIM scenarios in CommonRoad format, as shipped in a folder of the layout
``bsd3/scenarios/*.xml`` + ``unverified/scenarios/NGSIM/{Lankershim,Peachtree,US101}/*.xml``,
imported with their splits (``import_ngsim``):

* ``train``: every ``bsd3`` scenario (BSD-3-Clause: may train the shipped model);
* ``val``: the unverified Lankershim recording-1 and Peachtree recording-1 to -3 scenarios
  (``USA_Lanker-1_*``, ``USA_Peach-{1,2,3}_*``), for model decisions;
* ``test``: the unverified Lankershim recording-2 and Peachtree recording-4 scenarios
  (``USA_Lanker-2_*``, ``USA_Peach-4_*``), held out: scored once per model.

Scenarios that are also in ``bsd3`` are left out of ``val`` / ``test``, by name and by content: the
unverified set holds several planning problems of one recording (``USA_US101-2_1_T-1``,
``USA_US101-2_2_S-1``, ...), the same tracks less the planning problem's ego vehicle, and copies of
``bsd3`` scenarios under other names (``USA_US101-17_2_T-1`` is ``bsd3``'s ``USA_US101-17_1_T-1``).
A scenario counts as a copy of another when at least ``COPY_SHARE`` of its obstacles start at the
same place and time step (``obstacle_starts``).  A copy of a ``train`` scenario is left out (it
would score the model on its own training tracks); of a group of copies within ``val`` / ``test``
only the one with the most obstacles is kept (else a recording would count two to six times).
The unverified US-101 scenarios are imported only with ``us101=True`` (``val``), since the benchmark
is the arterials.
"""
from __future__ import annotations

import glob
import json
import os
import re
import xml.etree.ElementTree as ET
from typing import Callable, Dict, FrozenSet, List, Optional, Tuple

from .commonroad import import_commonroad
from .recording import INFO_FORMAT

_VAL = re.compile(r"USA_(Lanker-1|Peach-[123])_")
_TEST = re.compile(r"USA_(Lanker-2|Peach-4)_")
# share of a scenario's obstacles that another scenario must hold for the first to be its copy
COPY_SHARE = 0.5

Start = Tuple[float, float, int]


def obstacle_starts(path: str) -> FrozenSet[Start]:
    """The (x, y, time step) where each dynamic obstacle of a CommonRoad scenario file starts, x / y
    rounded to 0.1 m: what identifies a recording's tracks across files."""
    starts = set()
    for obstacle in ET.parse(path).getroot().iter("dynamicObstacle"):
        x = obstacle.find("initialState/position/point/x")
        y = obstacle.find("initialState/position/point/y")
        t = obstacle.find("initialState/time/exact")
        if x is not None and y is not None and t is not None:
            starts.add((round(float(x.text), 1), round(float(y.text), 1), int(round(float(t.text)))))
    return frozenset(starts)


def copy_of(starts: FrozenSet[Start], others: Dict[str, FrozenSet[Start]]) -> Optional[str]:
    """The name of the first of ``others`` that holds at least ``COPY_SHARE`` of ``starts``, or None."""
    for name, theirs in others.items():
        if starts and len(starts & theirs) >= COPY_SHARE * len(starts):
            return name
    return None


def ngsim_splits(root: str, us101: bool = False, log: Callable[[str], None] = lambda _msg: None
                 ) -> Dict[str, List[str]]:
    """split -> scenario files under ``root`` (module docstring); ``log`` gets a line per file left
    out as a copy."""
    train = sorted(glob.glob(os.path.join(root, "bsd3", "scenarios", "*.xml")))
    taken = {os.path.basename(p) for p in train}
    candidates: List[Tuple[str, str]] = []
    for loc in ("Lankershim", "Peachtree") + (("US101",) if us101 else ()):
        for p in sorted(glob.glob(os.path.join(root, "unverified", "scenarios", "NGSIM", loc, "*.xml"))):
            name = os.path.basename(p)
            if name in taken:
                continue
            if loc == "US101" or _VAL.match(name):
                candidates.append(("val", p))
            elif _TEST.match(name):
                candidates.append(("test", p))
    train_starts = {os.path.basename(p): obstacle_starts(p) for p in train}
    starts = {p: obstacle_starts(p) for _, p in candidates}
    kept: Dict[str, FrozenSet[Start]] = {}
    out: Dict[str, List[str]] = {"train": train, "val": [], "test": []}
    # the fullest copy of a recording first, so that it is the one kept
    for split, p in sorted(candidates, key=lambda c: (-len(starts[c[1]]), os.path.basename(c[1]))):
        name = os.path.basename(p)
        original = copy_of(starts[p], train_starts)
        if original is not None:
            log(f"{split}: {name} left out, a copy of the train scenario {original}")
            continue
        original = copy_of(starts[p], kept)
        if original is not None:
            log(f"{split}: {name} left out, a copy of {original}")
            continue
        kept[name] = starts[p]
        out[split].append(p)
    for split in ("val", "test"):
        out[split].sort()
    return out


def import_ngsim(root: str, out_dir: str, splits=("train", "val", "test"), objects_type: str = "markers",
                 us101: bool = False, log: Callable[[str], None] = print) -> List[Dict[str, object]]:
    """Import the scenarios of ``splits`` into ``out_dir/<split>/``; returns their infos."""
    files = ngsim_splits(root, us101, log=log)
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
