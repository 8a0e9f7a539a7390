"""The recordings a site is adapted on, and the checks each must pass before any training.

A recording is one input bag (``tgn import`` or the simulator wrote it: ``<bag>.info.json``
names its map) whose recorded object tracks are the ground truth.  ``read_recordings`` decodes
every bag through the node's decoders (``msg_adapters.scenario.read_scenario``) and collects,
per recording, what makes it unusable:

* the bag or its map cannot be read;
* no ground truth: no object tracks at all (e.g. a bag of lights or of the node's outputs);
* too short: no track spans one sample (``sample_seconds``: the history and the horizon of the
  model's pipeline, 2 s + 6 s = 8 s; one 10 Hz frame of slack, ``SPAN_SLACK``);
* another map than ``--map`` (compared by content, ``map_sha256``);
* the same name as another recording (their shards would collide).

Recordings matching an ``exclude`` pattern are left out (``tgn adapt --exclude``).

Every problem of every recording is reported at once (``AdaptInputError``), each naming the
recording and its bag.
"""
from __future__ import annotations

import fnmatch
import os
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Sequence, Tuple

from tqdm import tqdm

from msg_adapters.bag import BagReadError
from msg_adapters.scenario import read_scenario

from ..config import PipelineConfig
from ..scene.map_cache import file_sha256
from ..scene.map_format import MapFormatError
from ..training.parallel import run_tasks

SPAN_SLACK = 0.1  # s: a track may fall this short of sample_seconds (one 10 Hz frame)
TAFBW_MARKER = "recorded_trackfiles"  # the TAF-BW dataset layout (tgn_ros.importers.recording)


class AdaptInputError(ValueError):
    """Input ``tgn adapt`` cannot use; the message names every recording concerned."""


@dataclass(frozen=True)
class Recording:
    """One usable recording: ``name`` (its info's name, else the bag's stem), the absolute
    ``bag`` and ``map_path``, the map's content digest, the longest track's span ``seconds``,
    the number of ``tracks`` and the split its info names (``""`` when none)."""

    name: str
    bag: str
    map_path: str
    map_sha256: str
    seconds: float
    tracks: int
    info_split: str


def sample_seconds(config: PipelineConfig) -> float:
    """Seconds one sample spans: the past states' window plus the horizon (2 s + 6 s)."""
    h = config.history
    return (h.history - 1) * h.dt + h.horizon * h.dt


def file_digest(path: str) -> str:
    """First 16 hex digits of a file's sha256."""
    return file_sha256(path)[:16]


def is_tafbw_folder(path: str) -> bool:
    """Whether ``path`` is a TAF-BW dataset folder (its ``datasets`` folder or the parent)."""
    return any(os.path.isdir(os.path.join(path, *sub, TAFBW_MARKER)) for sub in ((), ("datasets",)))


def _check_one(index: int, bag: str, need: float, map_digest: Optional[str]
               ) -> Tuple[int, str, Optional[Recording], Optional[str]]:
    """(index, name, Recording, None) or (index, name, None, problem) for one bag (a worker task).
    ``name``: the recording's name, the bag's stem where the bag cannot be read."""
    return (index, *_check_bag(bag, need, map_digest))


def _check_bag(bag: str, need: float, map_digest: Optional[str]) -> Tuple[str, Optional[Recording], Optional[str]]:
    """(name, Recording, None) or (name, None, problem) for one bag."""
    stem = os.path.splitext(os.path.basename(bag))[0]
    try:
        rec = read_scenario(bag)
    except BagReadError as exc:
        return stem, None, f"cannot be read: {exc}"
    except (MapFormatError, FileNotFoundError, OSError) as exc:
        return stem, None, f"its map cannot be read: {exc}"
    map_path = os.path.abspath(str(rec.info.get("map_path")))
    map_sha = file_digest(map_path)
    if not rec.tracks:
        return rec.name, None, "no ground truth: the bag holds no object tracks"
    longest = max(float(t[-1] - t[0]) for t, _ in rec.tracks.values())
    if longest < need - SPAN_SLACK:
        return rec.name, None, (f"too short: its longest track spans {longest:.1f} s, one sample needs {need:g} s "
                                "(history + horizon)")
    if map_digest is not None and map_sha != map_digest:
        return rec.name, None, f"recorded on another map ({map_path}) than the one given"
    return rec.name, Recording(rec.name, os.path.abspath(bag), map_path, map_sha, longest,
                               len(rec.tracks), str(rec.info.get("split") or "")), None


def excluded(name: str, bag: str, patterns: Sequence[str]) -> bool:
    """Whether a recording's name or its bag's stem matches one of ``patterns`` (fnmatch)."""
    stem = os.path.splitext(os.path.basename(bag))[0]
    return any(fnmatch.fnmatch(name, p) or fnmatch.fnmatch(stem, p) for p in patterns)


def read_recordings(bags: Sequence[str], config: PipelineConfig, map_file: Optional[str] = None,
                    progress: bool = True, log: Optional[Callable[[str], None]] = None,
                    exclude: Sequence[str] = (), workers: int = 1, engine: str = "local") -> List[Recording]:
    """Every bag checked (module docstring), in the order given; ``AdaptInputError`` listing
    each unusable recording.  ``map_file``: the site's map (every recording must be on it);
    ``exclude``: fnmatch patterns of recordings (names or bag stems) left out; ``workers`` /
    ``engine``: where the bags are read (``tgn_ros.training.parallel.run_tasks``)."""
    if not bags:
        raise AdaptInputError("no recordings (*.mcap bags) found")
    need = sample_seconds(config)
    map_digest = file_digest(map_file) if map_file else None
    results = {}
    jobs = [(i, bag, need, map_digest) for i, bag in enumerate(bags)]
    for i, name, rec, problem in tqdm(run_tasks(_check_one, jobs, workers, engine), total=len(jobs),
                                      desc="check recordings", unit="bag", disable=not progress):
        results[i] = (name, rec, problem)
    found: List[Recording] = []
    problems: List[str] = []
    for i, bag in enumerate(bags):
        name, rec, problem = results[i]
        if excluded(name, bag, exclude):
            if log is not None:
                log(f"recording {name} left out (--exclude)")
        elif problem:
            problems.append(f"recording {name} ({bag}): {problem}")
        else:
            found.append(rec)
    by_name: Dict[str, List[str]] = {}
    for r in found:
        by_name.setdefault(r.name, []).append(r.bag)
    for name, paths in by_name.items():
        if len(paths) > 1:
            problems.append(f"recording {name}: {len(paths)} bags carry this name ({', '.join(paths)}); "
                            "rename one (its info's name)")
    if problems:
        raise AdaptInputError(f"{len(problems)} problem(s) with the recordings, nothing was trained (leave a "
                              "recording out with --exclude NAME):\n  " + "\n  ".join(problems))
    if log is not None and map_file is None and len({r.map_sha256 for r in found}) > 1:
        log(f"the recordings use {len({r.map_sha256 for r in found})} different maps (give --map to require one)")
    return found
