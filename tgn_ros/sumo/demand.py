"""Seeded traffic demand: SUMO ``randomTrips.py`` + ``duarouter`` at named densities.

Vehicle classes (``VTYPES``; SUMO vTypes, picked per vehicle from the ``mix`` vTypeDistribution):

=========  =======  ======  =====  =====  ========  ==================
id         length   width   accel  decel  maxSpeed  share (default)
=========  =======  ======  =====  =====  ========  ==================
passenger  4.5 m    1.8 m   2.6    4.5    50 m/s    1 - trucks - buses
truck      9.0 m    2.5 m   1.3    4.0    25 m/s    ``truck_share``
bus        12.0 m   2.55 m  1.2    4.0    20 m/s    ``bus_share``
=========  =======  ======  =====  =====  ========  ==================

All use the Krauss model with driver imperfection (``sigma``) and a speed-factor spread, so
vehicles differ in how they follow, queue and accelerate.

Densities are randomTrips ``--insertion-density`` values (vehicles per hour per km of lane): the
number of vehicles in a scenario scales with the network.  Departure times are drawn at random
within each insertion period (``--random-depart``), so arrivals bunch up.  ``high`` gives queues at lights and
stop signs and stop-and-go; ``low`` gives mostly free flow with some yielding.

Halts (``add_halts``, ``halt_share`` > 0): a share of the vehicles stops once on the rightmost
lane of an interior edge of its route, away from any junction, for a random duration (a delivery
van, a car dropping someone off, a driver waiting at the kerb): vehicles that stand still with no
traffic element ahead, and the queues and lane changes behind them, which recorded city traffic
holds and plain trips do not.
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Dict, List, Tuple

import numpy as np

from . import SumoError, python_tool_cmd, run_sumo


@dataclass(frozen=True)
class VType:
    id: str
    vclass: str
    length: float
    width: float
    accel: float
    decel: float
    max_speed: float
    sigma: float = 0.5
    min_gap: float = 2.5
    speed_dev: float = 0.1
    object_class: str = "car"  # class name written to the bag (ObjectObservation.object_class)


VTYPES: Dict[str, VType] = {
    "passenger": VType("passenger", "passenger", 4.5, 1.8, 2.6, 4.5, 50.0, object_class="car"),
    "truck": VType("truck", "truck", 9.0, 2.5, 1.3, 4.0, 25.0, sigma=0.4, min_gap=3.0, object_class="truck"),
    "bus": VType("bus", "bus", 12.0, 2.55, 1.2, 4.0, 20.0, sigma=0.3, min_gap=3.0, speed_dev=0.05,
                 object_class="bus"),
}


@dataclass(frozen=True)
class DemandSpec:
    """Named density: randomTrips ``--insertion-density`` (veh/h/lane-km) and class shares."""

    name: str
    insertion_density: float
    truck_share: float = 0.1
    bus_share: float = 0.05
    fringe_factor: float = 10.0   # most trips enter/leave at the fringe (through traffic)
    min_distance: float = 150.0   # m between origin and destination edge


DENSITIES: Dict[str, DemandSpec] = {
    "low": DemandSpec("low", 120.0),
    "medium": DemandSpec("medium", 250.0),
    "high": DemandSpec("high", 420.0, truck_share=0.12),
}


def get_density(name: str) -> DemandSpec:
    if name not in DENSITIES:
        raise KeyError(f"unknown density {name!r}; known: {', '.join(DENSITIES)}")
    return DENSITIES[name]


def write_vtypes(path: str, spec: DemandSpec) -> str:
    """Write the vTypes and the ``mix`` distribution as a SUMO additional file; returns ``path``."""
    root = ET.Element("additional")
    dist = ET.SubElement(root, "vTypeDistribution", id="mix")
    shares = {"passenger": 1.0 - spec.truck_share - spec.bus_share, "truck": spec.truck_share,
              "bus": spec.bus_share}
    for vid, vt in VTYPES.items():
        if shares[vid] <= 0:
            continue
        ET.SubElement(dist, "vType", id=vt.id, vClass=vt.vclass, length=f"{vt.length:g}", width=f"{vt.width:g}",
                      accel=f"{vt.accel:g}", decel=f"{vt.decel:g}", maxSpeed=f"{vt.max_speed:g}",
                      sigma=f"{vt.sigma:g}", minGap=f"{vt.min_gap:g}", speedDev=f"{vt.speed_dev:g}",
                      carFollowModel="Krauss", probability=f"{shares[vid]:.4f}")
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path


HALT_DURATION = (15.0, 90.0)   # s, uniform
HALT_MIN_LANE = 40.0           # m: lanes shorter than this get no halt
HALT_JUNCTION_CLEARANCE = 15.0  # m kept free at both ends of the lane


def lane_lengths(net_path: str) -> Dict[str, float]:
    """Length (m) of the rightmost lane (index 0) of every normal edge of a SUMO network."""
    out: Dict[str, float] = {}
    for _, el in ET.iterparse(net_path):
        if el.tag == "edge" and el.get("function") in (None, "normal"):
            for lane in el.findall("lane"):
                if lane.get("index") == "0":
                    out[el.get("id")] = float(lane.get("length"))
        if el.tag in ("edge", "junction", "connection"):
            el.clear()
    return out


def add_halts(routes_path: str, net_path: str, share: float, seed: int,
              duration: Tuple[float, float] = HALT_DURATION) -> int:
    """Give ``share`` of the vehicles in ``routes_path`` (rewritten in place) one ``<stop>`` on
    the rightmost lane of a random interior edge of their route (not the first or last edge, at
    least ``HALT_MIN_LANE`` long, ``HALT_JUNCTION_CLEARANCE`` from both ends), for a duration
    uniform in ``duration``; deterministic from ``seed``.  Returns the number of halts."""
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"halt share must be within [0, 1], got {share}")
    lengths = lane_lengths(net_path)
    rng = np.random.default_rng(int(seed) + 7919)
    tree = ET.parse(routes_path)
    n = 0
    for veh in tree.getroot().iter("vehicle"):
        route = veh.find("route")
        if route is None or rng.random() >= share:
            continue
        edges = [e for e in route.get("edges", "").split()[1:-1]
                 if lengths.get(e, 0.0) >= HALT_MIN_LANE]
        if not edges:
            continue
        edge = edges[int(rng.integers(len(edges)))]
        length = lengths[edge]
        pos = float(rng.uniform(HALT_JUNCTION_CLEARANCE, length - HALT_JUNCTION_CLEARANCE))
        ET.SubElement(veh, "stop", lane=f"{edge}_0", endPos=f"{pos:.1f}",
                      duration=f"{float(rng.uniform(*duration)):.1f}")
        n += 1
    tree.write(routes_path, encoding="utf-8", xml_declaration=True)
    return n


def build_demand(net_path: str, density: str, seed: int, end: float, out_dir: str, prefix: str = "demand",
                 halt_share: float = 0.0) -> Dict[str, str]:
    """Generate routes for ``[0, end]`` s; returns ``{"routes": path, "vtypes": path}``.

    Deterministic from ``seed`` (randomTrips and duarouter are seeded).  ``halt_share``: the
    share of vehicles that halt once on their way (``add_halts``).  Raises ``SumoError`` when no
    vehicle could be routed.
    """
    spec = get_density(density)
    net_path, out_dir = os.path.abspath(net_path), os.path.abspath(out_dir)  # randomTrips runs in out_dir
    os.makedirs(out_dir, exist_ok=True)
    vtypes = write_vtypes(os.path.join(out_dir, f"{prefix}.vtypes.add.xml"), spec)
    trips = os.path.join(out_dir, f"{prefix}.trips.xml")
    routes = os.path.join(out_dir, f"{prefix}.rou.xml")
    args: List[str] = [
        "-n", net_path, "-o", trips, "-r", routes, "--seed", str(int(seed)), "-b", "0", "-e", f"{end:g}",
        "--insertion-density", f"{spec.insertion_density:g}", "--fringe-factor", f"{spec.fringe_factor:g}",
        "--min-distance", f"{spec.min_distance:g}", "--vclass", "passenger", "--additional-files", vtypes,
        "--trip-attributes", 'type="mix" departLane="best" departSpeed="max" departPos="base"',
        "--prefix", "v", "--random-depart",
    ]
    run_sumo(python_tool_cmd("randomTrips.py", args), f"demand {density!r} for {os.path.basename(net_path)}",
             cwd=out_dir)
    if not os.path.isfile(routes):
        raise SumoError(f"demand {density!r}: randomTrips wrote no route file {routes}")
    n = sum(1 for _, el in ET.iterparse(routes) if el.tag == "vehicle")
    if n == 0:
        raise SumoError(f"demand {density!r}: no routable vehicle in {routes}")
    if halt_share > 0:
        add_halts(routes, net_path, halt_share, seed)
    return {"routes": routes, "vtypes": vtypes, "trips": trips}
