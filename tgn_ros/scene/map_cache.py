"""The node's cache of converted Lanelet2 maps: a ``.osm`` map file is converted once
(``tgn_ros.scene.lanelet2_map``, the converter of ``tgn import lanelet2``) and kept as a tgn_map
file, so a later start with the same file and settings loads that instead.

Key: 16 hex digits of the sha256 of (the sha256 of the file's bytes, the coordinate settings
(``Lanelet2Settings``), ``CONVERTER_VERSION``, ``MAP_VERSION``).  Cache file:
``<stem>.<key>.tgn_map.json.gz``.  Where: in ``cache_dir`` when one is given; else next to the
``.osm`` file, or, when that folder cannot be written, in the user cache folder
(``user_cache_dir``: ``$XDG_CACHE_HOME/tgn_ros``, else ``~/.cache/tgn_ros``); both are looked in,
in that order.  A cache file that does not load or whose projection is not the settings' is
converted again (``MapLoad.note`` says so); a cache that cannot be written anywhere leaves the
converted map in use, uncached (said in the note too).
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

from .lanelet2_map import CONVERTER_VERSION, PROJECTIONS, import_lanelet2
from .map_format import MAP_VERSION, MapData, MapFormatError, load_map, save_map

CACHE_SUFFIX = ".tgn_map.json.gz"
KEY_DIGITS = 16


@dataclass(frozen=True)
class Lanelet2Settings:
    """How a Lanelet2 map's coordinates become metres: ``origin`` None = the map's ``local_x`` /
    ``local_y`` tags (Autoware maps); else (lat, lon) in degrees, the map's lat/lon projected
    around it with ``projection`` (``lanelet2_map.PROJECTIONS``)."""
    origin: Optional[Tuple[float, float]] = None
    projection: str = "local_cartesian"

    def __post_init__(self):
        if self.projection not in PROJECTIONS:
            raise ValueError(f"projection must be one of {PROJECTIONS}, got {self.projection!r}")

    def describe(self) -> str:
        if self.origin is None:
            return "the map's local_x / local_y tags"
        return f"lat/lon projected ({self.projection}) around the origin {self.origin[0]}, {self.origin[1]}"

    def projection_doc(self) -> Dict[str, object]:
        """The ``MapData.projection`` a conversion with these settings stores."""
        if self.origin is None:
            return {"type": "local_xy_tags"}
        return {"type": self.projection, "origin_lat": float(self.origin[0]), "origin_lon": float(self.origin[1])}


@dataclass(frozen=True)
class MapLoad:
    """A loaded map and how: ``cache_hit`` (read from ``cache_path``) or converted (``cache_path``
    where it was cached, "" = not cached); ``seconds``: wall time of the whole load (hashing
    included); ``note``: the start-up line that says so."""
    map: MapData
    cache_path: str
    cache_hit: bool
    seconds: float
    note: str


def user_cache_dir() -> str:
    """``$XDG_CACHE_HOME/tgn_ros`` (an absolute ``XDG_CACHE_HOME``), else ``~/.cache/tgn_ros``."""
    base = os.environ.get("XDG_CACHE_HOME", "")
    if not os.path.isabs(base):
        base = os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "tgn_ros")


def file_sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def cache_key(path: str, settings: Lanelet2Settings) -> str:
    """The cache key of the file ``path`` converted with ``settings`` (module docstring)."""
    doc = {"file_sha256": file_sha256(path), "coordinates": settings.projection_doc(),
           "converter": CONVERTER_VERSION, "map_version": MAP_VERSION}
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:KEY_DIGITS]


def cache_folders(path: str, cache_dir: str = "") -> List[str]:
    """Where the cache of ``path`` is looked for and written, in order (module docstring)."""
    if cache_dir:
        return [os.path.abspath(os.path.expanduser(cache_dir))]
    return [os.path.dirname(os.path.abspath(path)), user_cache_dir()]


def _write(m: MapData, target: str) -> None:
    """``m`` into ``target`` atomically (a temporary file of this process, then a rename)."""
    os.makedirs(os.path.dirname(target), exist_ok=True)
    tmp = f"{target}.{os.getpid()}.tmp.gz"
    try:
        save_map(m, tmp)
        os.replace(tmp, target)
    finally:
        if os.path.lexists(tmp):
            os.remove(tmp)


def load_lanelet2_cached(path: str, settings: Lanelet2Settings, cache_dir: str = "") -> MapLoad:
    """The Lanelet2 map ``path`` (in frame ``map``) converted with ``settings``: from the cache
    when it holds it, else converted and cached (module docstring).  Raises ``lanelet2_map.Lanelet2ImportError`` for a
    file that does not convert (``Lanelet2CoordinatesError``: no origin and no local_x / local_y
    tags) and ``OSError`` for one that cannot be read."""
    t0 = time.perf_counter()
    name = os.path.basename(path)
    stem = name[:-len(".osm")] if name.lower().endswith(".osm") else name
    file_name = f"{stem}.{cache_key(path, settings)}{CACHE_SUFFIX}"
    folders = cache_folders(path, cache_dir)
    how = f"Lanelet2 map {path}, coordinates from {settings.describe()}"
    stale: List[str] = []
    for folder in folders:
        candidate = os.path.join(folder, file_name)
        if not os.path.isfile(candidate):
            continue
        try:
            m = load_map(candidate)
        except MapFormatError as exc:
            stale.append(f"the cache file {candidate} did not load ({exc})")
            continue
        if m.projection != settings.projection_doc():
            stale.append(f"the cache file {candidate} holds another projection ({m.projection})")
            continue
        dt = time.perf_counter() - t0
        return MapLoad(m, candidate, True, dt, f"{how}: loaded from the cache {candidate} in {dt:.2f} s")
    m = import_lanelet2(path, origin=settings.origin, projection=settings.projection,
                        coordinates="local_tags" if settings.origin is None else "latlon")
    cached, failures = "", []
    for folder in folders:
        target = os.path.join(folder, file_name)
        try:
            _write(m, target)
        except OSError as exc:
            failures.append(f"{target}: {exc}")
            continue
        cached = target
        break
    dt = time.perf_counter() - t0
    note = f"{how}: converted in {dt:.2f} s"
    note += f", cached as {cached}" if cached else ", not cached"
    if failures:
        note += f" (cannot write {'; '.join(failures)})"
    if stale:
        note += f" ({'; '.join(stale)}: converted again)"
    return MapLoad(m, cached, False, dt, note)
