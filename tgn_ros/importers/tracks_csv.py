"""INTERACTION-format track CSV (INTERACTION, TAF-BW) -> input frames for an input bag.

Columns are found by name (the order differs between datasets): ``track_id``, ``timestamp_ms``,
``agent_type``, ``x``, ``y``, ``psi_rad``, ``length``, ``width`` are required; ``vx``, ``vy``
(tracker velocity, m/s, map frame) are used when present.  Positions are metres in the
recording's local frame, which is the frame of its map when the map was projected around the
recording's origin (``tgn_ros.scene.lanelet2_map``).

Object classes (``agent_type``, case-insensitive): car -> ``car``, truck -> ``truck``, bus ->
``bus``, motorcycle -> ``motorcycle``, bicycle / bike -> ``bicycle``, pedestrian (also
``pedestrian/bicycle``) -> ``pedestrian``; anything else keeps its lower-case name.  Only the
node's vehicle classes become graph actors; the others are still written to the bag.

Plausibility checks (``check_tracks``; problems are ``TrackCsvError``, doubts are warnings):

* a missing column, a non-numeric or non-finite value, a row of the wrong length: error naming
  the line;
* the same (track_id, timestamp) more than once: the first row in file order is kept, the
  others are dropped with a warning (real tracker exports have them); timestamps of a track
  not increasing in file order: error;
* headings outside [-2 pi, 2 pi]: error (degrees given as radians);
* heading against the direction of motion, over samples that move > 2 m/s: a median difference
  of more than 30 degrees is an error, naming degrees-as-radians or another unit when that
  explains it;
* positions far outside the map: a warning with the share of vehicle samples more than
  ``far_margin`` metres outside the map's bounding box.

Frames: one per distinct timestamp; a track that is absent from a frame after being present
ends there (a DELETE marker in the bag).  Stamps: ``start_stamp_s`` + ``timestamp_ms`` / 1000.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from ..scene.map_format import MapData
from ..types import ObjectObservation

REQUIRED = ("track_id", "timestamp_ms", "agent_type", "x", "y", "psi_rad", "length", "width")
OPTIONAL = ("vx", "vy")
CLASS_NAMES = {"car": "car", "truck": "truck", "bus": "bus", "motorcycle": "motorcycle",
               "bicycle": "bicycle", "bike": "bicycle", "pedestrian": "pedestrian",
               "pedestrian/bicycle": "pedestrian"}
HEADING_TOLERANCE_DEG = 30.0
MOVING_SPEED = 2.0


class TrackCsvError(ValueError):
    """A track file cannot be imported; the message names the file, the line or the check."""


@dataclass
class TrackTable:
    """The rows of a track file as arrays (R rows), sorted by (track, time).

    ``track_id`` (R,) int64, ``t_ms`` (R,) int64, ``cls`` list of R class names, ``x``, ``y``,
    ``psi``, ``length``, ``width`` (R,) float64, ``vx``, ``vy`` (R,) float64 or None.
    ``source`` / ``heading_name``: how the checks' messages name the input and its heading field
    (other importers fill a table from their own format and reuse the checks).
    """

    path: str
    track_id: np.ndarray
    t_ms: np.ndarray
    cls: List[str]
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    length: np.ndarray
    width: np.ndarray
    vx: Optional[np.ndarray] = None
    vy: Optional[np.ndarray] = None
    warnings: List[str] = field(default_factory=list)
    source: str = "track file"
    heading_name: str = "psi_rad"

    def __len__(self) -> int:
        return int(self.track_id.shape[0])


def class_name(agent_type: str) -> str:
    key = str(agent_type).strip().lower()
    return CLASS_NAMES.get(key, key)


def read_tracks_csv(path: str) -> TrackTable:
    """Parse a track CSV (module docstring); raises ``TrackCsvError``."""
    try:
        f = open(path, newline="", encoding="utf-8")
    except OSError as exc:
        raise TrackCsvError(f"track file {path!r}: not readable: {exc}") from None
    with f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            raise TrackCsvError(f"track file {path!r}: empty")
        header = [h.strip() for h in header]
        missing = [c for c in REQUIRED if c not in header]
        if missing:
            raise TrackCsvError(f"track file {path!r}: missing column(s) {missing}; header is {header}")
        col = {c: header.index(c) for c in REQUIRED + OPTIONAL if c in header}
        has_v = "vx" in col and "vy" in col
        rows: List[Tuple] = []
        for lineno, row in enumerate(reader, start=2):
            if not row:
                continue
            if len(row) != len(header):
                raise TrackCsvError(f"track file {path!r} line {lineno}: {len(row)} fields, header has {len(header)}")
            try:
                tid = int(float(row[col["track_id"]]))
                t_ms = int(round(float(row[col["timestamp_ms"]])))
                vals = [float(row[col[c]]) for c in ("x", "y", "psi_rad", "length", "width")]
                vel = [float(row[col["vx"]]), float(row[col["vy"]])] if has_v else [0.0, 0.0]
            except ValueError as exc:
                raise TrackCsvError(f"track file {path!r} line {lineno}: not a number: {exc}") from None
            if not all(math.isfinite(v) for v in vals + vel):
                raise TrackCsvError(f"track file {path!r} line {lineno}: NaN or inf value")
            rows.append((tid, t_ms, class_name(row[col["agent_type"]]), *vals, *vel))
    if not rows:
        raise TrackCsvError(f"track file {path!r}: no rows")
    tid = np.array([r[0] for r in rows], np.int64)
    t_ms = np.array([r[1] for r in rows], np.int64)
    order = np.lexsort((t_ms, tid))
    num = np.array([r[3:] for r in rows], np.float64)[order]
    tbl = TrackTable(path, tid[order], t_ms[order], [rows[i][2] for i in order], num[:, 0], num[:, 1],
                     num[:, 2], num[:, 3], num[:, 4], num[:, 5] if has_v else None, num[:, 6] if has_v else None)
    _check_order(tbl, tid, t_ms)
    return _drop_duplicates(tbl)


def _check_order(tbl: TrackTable, tid_file: np.ndarray, t_file: np.ndarray) -> None:
    """A track's timestamps must not decrease in file order (raises ``TrackCsvError``)."""
    order = np.argsort(tid_file, kind="stable")  # rows grouped by track, file order kept inside
    tid, ts = tid_file[order], t_file[order]
    back = (np.diff(tid) == 0) & (np.diff(ts) < 0)
    if back.any():
        t = int(tid[int(np.argmax(back))])
        raise TrackCsvError(f"track file {tbl.path!r}: timestamps of track {t} are not increasing "
                            "in file order")


def _drop_duplicates(tbl: TrackTable) -> TrackTable:
    """Keep the first row (file order; the sort is stable) of each (track, timestamp)."""
    dup = np.concatenate([[False], (np.diff(tbl.track_id) == 0) & (np.diff(tbl.t_ms) == 0)])
    if not dup.any():
        return tbl
    keep = ~dup
    first = int(np.flatnonzero(dup)[0])
    out = TrackTable(tbl.path, tbl.track_id[keep], tbl.t_ms[keep], [c for c, k in zip(tbl.cls, keep) if k],
                     *(a[keep] for a in (tbl.x, tbl.y, tbl.psi, tbl.length, tbl.width)),
                     None if tbl.vx is None else tbl.vx[keep], None if tbl.vy is None else tbl.vy[keep],
                     source=tbl.source, heading_name=tbl.heading_name)
    out.warnings.append(f"{tbl.path}: {int(dup.sum())} rows repeat a (track_id, timestamp) already seen "
                        f"(first: track {int(tbl.track_id[first])} at {int(tbl.t_ms[first])} ms); kept the first")
    return out


def heading_error_deg(tbl: TrackTable, psi: Optional[np.ndarray] = None) -> Tuple[float, int]:
    """Median |heading - direction of motion| (deg) over samples moving > 2 m/s, and their count.

    Motion direction from consecutive positions of the same track.
    """
    psi = tbl.psi if psi is None else psi
    same = np.diff(tbl.track_id) == 0
    dt = np.diff(tbl.t_ms) * 1e-3
    dx, dy = np.diff(tbl.x), np.diff(tbl.y)
    ok = same & (dt > 0)
    speed = np.where(ok, np.hypot(dx, dy) / np.where(ok, dt, 1.0), 0.0)
    mv = ok & (speed > MOVING_SPEED)
    if not mv.any():
        return float("nan"), 0
    motion = np.arctan2(dy[mv], dx[mv])
    d = (psi[1:][mv] - motion + np.pi) % (2 * np.pi) - np.pi
    return float(np.degrees(np.median(np.abs(d)))), int(mv.sum())


def check_tracks(tbl: TrackTable, map_data: Optional[MapData] = None, far_margin: float = 100.0) -> List[str]:
    """Plausibility checks (module docstring); raises ``TrackCsvError``, returns warnings."""
    warnings: List[str] = list(tbl.warnings)
    if np.abs(tbl.psi).max() > 2 * np.pi + 1e-6:
        raise TrackCsvError(f"{tbl.source} {tbl.path!r}: {tbl.heading_name} reaches {np.abs(tbl.psi).max():.1f}, "
                            "outside [-2 pi, 2 pi]: headings look like degrees, they must be radians")
    err, n = heading_error_deg(tbl)
    if n and err > HEADING_TOLERANCE_DEG:
        hint = ""
        for name, psi in (("degrees", np.radians(tbl.psi)), ("clockwise from north",
                                                              np.pi / 2 - tbl.psi)):
            alt, _ = heading_error_deg(tbl, psi)
            if alt <= HEADING_TOLERANCE_DEG:
                hint = f"; read as {name} they would agree ({alt:.1f} deg)"
        raise TrackCsvError(f"{tbl.source} {tbl.path!r}: {tbl.heading_name} differs from the direction of motion by "
                            f"{err:.1f} deg (median over {n} moving samples){hint}")
    if map_data is not None and map_data.lanes:
        x0, y0, x1, y1 = map_data.bounds()
        veh = np.array([c not in ("pedestrian", "bicycle") for c in tbl.cls])
        far = veh & ((tbl.x < x0 - far_margin) | (tbl.x > x1 + far_margin) |
                     (tbl.y < y0 - far_margin) | (tbl.y > y1 + far_margin))
        if far.any():
            share = far.sum() / max(int(veh.sum()), 1)
            warnings.append(f"{tbl.path}: {100 * share:.1f} % of vehicle samples lie more than {far_margin:.0f} m "
                            "outside the map: is the map in the same frame (origin, projection)?")
    tbl.warnings = warnings
    return warnings


def tracks_to_observations(tbl: TrackTable, start_stamp_s: float, frame_id: str = "map"
                           ) -> List[Tuple[int, List[ObjectObservation], List[str]]]:
    """(stamp_ns, observations, ended track ids) per distinct timestamp, sorted by time."""
    stamps = np.unique(tbl.t_ms)
    by_t: Dict[int, List[int]] = {int(t): [] for t in stamps}
    for i, t in enumerate(tbl.t_ms):
        by_t[int(t)].append(i)
    out = []
    present: Dict[str, None] = {}
    base_ns = int(round(start_stamp_s * 1e9))
    for t in stamps:
        rows = by_t[int(t)]
        stamp_ns = base_ns + int(t) * 1_000_000
        stamp = stamp_ns * 1e-9
        obs = []
        now = {}
        for i in rows:
            tid = str(int(tbl.track_id[i]))
            now[tid] = None
            obs.append(ObjectObservation(
                track_id=tid, object_class=tbl.cls[i], stamp=stamp, x=float(tbl.x[i]), y=float(tbl.y[i]),
                yaw=float((tbl.psi[i] + np.pi) % (2 * np.pi) - np.pi), length=float(tbl.length[i]),
                width=float(tbl.width[i]),
                vx=None if tbl.vx is None else float(tbl.vx[i]), vy=None if tbl.vy is None else float(tbl.vy[i]),
                frame_id=frame_id))
        ended = [tid for tid in present if tid not in now]
        present = now
        out.append((stamp_ns, obs, ended))
    return out
