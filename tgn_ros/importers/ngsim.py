"""The NGSIM scenarios in CommonRoad format, as shipped in a folder of the layout
``bsd3/scenarios/*.xml`` + ``unverified/scenarios/NGSIM/{Lankershim,Peachtree,US101}/*.xml``,
imported with their splits (``import_ngsim``):

* ``train``: every ``bsd3`` scenario (BSD-3-Clause: may train the shipped model);
* ``val``: the unverified Lankershim recording-1 and Peachtree recording-1 to -3 scenarios
  (``USA_Lanker-1_*``, ``USA_Peach-{1,2,3}_*``), for model decisions;
* ``test``: the unverified Lankershim recording-2 and Peachtree recording-4 scenarios
  (``USA_Lanker-2_*``, ``USA_Peach-4_*``), held out: scored once per model.

Scenarios that are also in ``bsd3`` are left out of ``val`` / ``test``.  The unverified US-101
scenarios are imported only with ``us101=True`` (``val``), since the benchmark is the arterials.
"""
from __future__ import annotations

import glob
import os
import re
from typing import Callable, Dict, List

from .commonroad import import_commonroad

_VAL = re.compile(r"USA_(Lanker-1|Peach-[123])_")
_TEST = re.compile(r"USA_(Lanker-2|Peach-4)_")


def ngsim_splits(root: str, us101: bool = False) -> Dict[str, List[str]]:
    """split -> scenario files under ``root`` (module docstring)."""
    train = sorted(glob.glob(os.path.join(root, "bsd3", "scenarios", "*.xml")))
    taken = {os.path.basename(p) for p in train}
    out: Dict[str, List[str]] = {"train": train, "val": [], "test": []}
    for loc in ("Lankershim", "Peachtree") + (("US101",) if us101 else ()):
        for p in sorted(glob.glob(os.path.join(root, "unverified", "scenarios", "NGSIM", loc, "*.xml"))):
            name = os.path.basename(p)
            if name in taken:
                continue
            if loc == "US101" or _VAL.match(name):
                out["val"].append(p)
            elif _TEST.match(name):
                out["test"].append(p)
    return out


def import_ngsim(root: str, out_dir: str, splits=("train", "val", "test"), objects_type: str = "markers",
                 us101: bool = False, log: Callable[[str], None] = print) -> List[Dict[str, object]]:
    """Import the scenarios of ``splits`` into ``out_dir/<split>/``; returns their infos."""
    files = ngsim_splits(root, us101)
    if not any(files.values()):
        raise FileNotFoundError(f"{root!r}: no bsd3/scenarios or unverified/scenarios/NGSIM scenario files")
    infos = []
    for split in splits:
        for path in files.get(split, []):
            doc = import_commonroad(path, os.path.join(out_dir, split), objects_type=objects_type, split=split)
            for w in doc.get("warnings", []):
                log(f"warning: {w}")
            infos.append(doc)
        log(f"{split}: {len(files.get(split, []))} scenarios")
    return infos
