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
"""
from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Dict, List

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


def build_demand(net_path: str, density: str, seed: int, end: float, out_dir: str, prefix: str = "demand") -> Dict[str, str]:
    """Generate routes for ``[0, end]`` s; returns ``{"routes": path, "vtypes": path}``.

    Deterministic from ``seed`` (randomTrips and duarouter are seeded).  Raises ``SumoError``
    when no vehicle could be routed.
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
    return {"routes": routes, "vtypes": vtypes, "trips": trips}
