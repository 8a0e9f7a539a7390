"""The input of ``tgn bench-input-limit``: valid grid traffic with blocks of bad objects messages.

``plan_frames`` lays out the run (no stamps yet): ``GridTraffic`` (``vehicles`` on the map) at
``input_hz``; after ``warmup`` seconds, blocks of ``block`` seconds alternate: a clean block, a
bad-input block of the first phase, a clean block, one of the next phase, ... (``rounds`` times
through ``phases``).  ``frame_messages`` turns one frame into the CDR bytes sent for it, every
header at an absolute stamp, so the sender can choose its clock's start only when the node is up.

Bad input, on the objects topic beside the valid messages, other track ids:

* ``crowd``: one objects message of ``crowd`` markers (a grid of cars at 2 m from the map's lower
  left corner) every ``every`` seconds, stamped with its frame (current: not stale);
* ``non_finite``: with every valid frame, a message of cars at x = NaN, inf, 1e300 and y = -1e12;
* ``implausible_size``: with every valid frame, cars 1e9 m and 60 m long;
* ``lagging_clock``: with every valid frame, a second sender's cars stamped 2 s behind the frame;
* ``burst``: with every valid frame, 10 one-car messages (NaN pose): 100 Hz of junk that competes
  with the valid frames for the input queue.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from msg_adapters.input_cdr import serialize_marker_objects
from msg_adapters.lights import encode_marker_lights
from msg_adapters.objects import encode_marker_objects
from msg_adapters.outputs import serialize as serialize_message

from ..scene.grid_traffic import GridTraffic
from ..types import LightState, ObjectObservation

NS = 1_000_000_000
PHASES = ("crowd", "non_finite", "implausible_size", "lagging_clock", "burst")
CLEAN = "clean"


@dataclass
class Frame:
    """One input frame: ``rel_ns`` after the run's start; ``kind`` None (warm-up), ``"clean"`` or
    a phase; the valid vehicles and the lights shown; ``crowd``: an oversized message goes with it."""
    rel_ns: int
    kind: Optional[str]
    observations: List[ObjectObservation]
    ended: List[str]
    lights: Dict[int, LightState]
    crowd: bool = False

    @property
    def track_ids(self) -> List[str]:
        return [o.track_id for o in self.observations]


def crowd_message(n: int, stamp: float, x0: float, y0: float, first_id: int = 1_000_000) -> bytes:
    """CDR bytes of one MarkerArray with ``n`` cars on a 2 m grid from (x0, y0)."""
    side = max(1, int(np.ceil(np.sqrt(n))))
    obs = [ObjectObservation(str(first_id + k), "car", stamp, x0 + 2.0 * (k % side), y0 + 2.0 * (k // side), 0.0)
           for k in range(n)]
    return serialize_marker_objects(obs, stamp, "map")


def _cars(xs, ys, stamp: float, first_id: int, length: float = 4.5) -> List[ObjectObservation]:
    return [ObjectObservation(str(first_id + k), "car", stamp, float(x), float(y), 0.0, length, 1.8)
            for k, (x, y) in enumerate(zip(xs, ys))]


def bad_messages(phase: str, stamp: float, x0: float, y0: float) -> list:
    """The bad-input MarkerArrays of ``phase`` sent with one valid frame at ``stamp`` (not ``crowd``)."""
    if phase == "non_finite":
        return [encode_marker_objects(_cars([math.nan, math.inf, 1e300, x0], [y0, y0, y0, -1e12], stamp, 900_000),
                                      stamp, "map")]
    if phase == "implausible_size":
        return [encode_marker_objects(_cars([x0], [y0], stamp, 910_000, length=1e9)
                                      + _cars([x0 + 10.0], [y0], stamp, 910_001, length=60.0), stamp, "map")]
    if phase == "lagging_clock":
        return [encode_marker_objects(_cars([x0 + 4.0 * k for k in range(5)], [y0] * 5, stamp - 2.0, 920_000),
                                      stamp - 2.0, "map")]
    if phase == "burst":
        return [encode_marker_objects(_cars([math.nan], [y0], stamp, 930_000 + k), stamp, "map") for k in range(10)]
    raise ValueError(f"unknown phase {phase!r}; one of {', '.join(PHASES)}")


def block_kind(rel_s: float, warmup: float, block: float, phases: Sequence[str]) -> Optional[str]:
    """What runs ``rel_s`` seconds after the start: None (warm-up), ``"clean"`` or a phase."""
    t = rel_s - warmup
    if t < 0:
        return None
    i = int(t // block)
    return phases[(i // 2) % len(phases)] if i % 2 == 1 else CLEAN


def plan_frames(m, vehicles: int, phases: Sequence[str], rounds: int, block: float, warmup: float,
                input_hz: float, every: float, seed: int) -> List[Frame]:
    """Every input frame of a run (module docstring), from 0 to ``warmup + 2 * len(phases) * rounds
    * block`` seconds."""
    unknown = [p for p in phases if p not in PHASES]
    if unknown or not phases:
        raise ValueError(f"phases: unknown {unknown or 'none given'}; choose from {', '.join(PHASES)}")
    step_ns = int(round(NS / input_hz))
    end_ns = int((warmup + block * 2 * len(phases) * rounds) * NS)
    traffic = GridTraffic(m, vehicles, seed=seed)
    frames: List[Frame] = []
    next_crowd: Optional[int] = None
    rel_ns = 0
    while rel_ns <= end_ns:
        kind = block_kind(rel_ns / NS, warmup, block, phases)
        crowd = False
        if kind == "crowd":
            if next_crowd is None or rel_ns >= next_crowd:
                crowd = True
                next_crowd = rel_ns + int(every * NS)
        else:
            next_crowd = None
        frames.append(Frame(rel_ns, kind, traffic.observations(), list(traffic.ended),
                            traffic.visible_lights(traffic.t), crowd))
        traffic.step(step_ns / NS)
        rel_ns += step_ns
    return frames


def frame_messages(frame: Frame, stamp_ns: int, corner: Tuple[float, float],
                   light_positions: Dict[int, Tuple[float, float]],
                   crowd: Optional[bytes] = None) -> List[Tuple[str, bytes]]:
    """``[("objects" | "lights", CDR bytes), ...]`` of ``frame`` with every header at ``stamp_ns``
    (the lagging sender's 2 s before): the valid objects, the lights, then the bad messages of
    its block (``corner`` = the map's lower left); ``crowd``: the oversized message of a frame
    that has one (``crowd_message`` at this stamp), ValueError when it is missing."""
    stamp = stamp_ns / NS
    x0, y0 = corner
    msgs = [("objects", serialize_marker_objects(frame.observations, stamp, "map", ended=frame.ended)),
            ("lights", serialize_message(encode_marker_lights(frame.lights, stamp, "map", positions=light_positions)))]
    if frame.crowd:
        if crowd is None:
            raise ValueError("a crowd frame needs its oversized message")
        msgs.append(("objects", crowd))
    elif frame.kind not in (None, CLEAN, "crowd"):
        msgs += [("objects", serialize_message(b)) for b in bad_messages(frame.kind, stamp, x0 + 5.0, y0 + 5.0)]
    return msgs
