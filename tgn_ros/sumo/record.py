"""Run one SUMO scenario with libsumo at 10 Hz and record it as an MCAP bag.

Pipeline of ``record_scenario``: build/reuse the network -> convert its map -> seeded demand ->
``run_simulation`` (libsumo, in memory) -> ``write_recording`` (bag + map + info side file).

Conversions (``sumo_to_center``):

* SUMO's vehicle position is the middle of the FRONT bumper; the centre is ``length / 2`` behind
  it along the heading.
* SUMO's angle is degrees clockwise from north (+y); yaw (rad, CCW from +x) = radians(90 - angle),
  wrapped to [-pi, pi).
* velocity = speed along the heading (``vx, vy = v cos yaw, v sin yaw``).  The MarkerArray input
  topic cannot carry it (``msg_adapters.objects``); it is kept in the in-memory ``Recording``.

Light states (``light_state_from_tls``): each map light is one approach (incoming edge) of a
signalized junction with its tls link indices (``convert_map.LightLinks``).  Each link's SUMO
signal char maps as G/g -> GREEN, y/Y -> YELLOW, r/R/u/s -> RED ('u' red+yellow before green,
's' stop-then-go on red), o/O (off) -> UNKNOWN.  Mixed approaches (e.g. through green with a
protected left still red, or a left-turn arrow green with through red) take the state of the
THROUGH links (straight movements) when the approach has any, else of all links; among those the
majority wins, ties going to the more restrictive state (RED > YELLOW > GREEN > UNKNOWN).

Track ids: SUMO vehicle ids map to integers 1, 2, ... in order of first appearance in the
recorded window (ties sorted by SUMO id) -> marker ids; the mapping is in the scenario info.
A vehicle that leaves (arrives, or is removed after 60 s stuck or a collision) gets a DELETE
marker at the first step it is gone.

The scenario spec, the in-memory recording, occlusion and ego: ``tgn_ros.sumo.scenario``; the bag,
its topics and the map and info files: ``tgn_ros.sumo.recording_bag``.
"""
from __future__ import annotations

import math
import os
import time
from collections import Counter
from typing import Dict, List, Mapping, Sequence, Tuple

from ..types import LightState, ObjectObservation
from . import SumoError, sumo_binary
from .convert_map import ConvertedMap, LightLinks, convert_net
from .demand import VTYPES, build_demand
from .networks import build_network, get_network
from .recording_bag import write_recording
from .scenario import NS, Frame, Recording, ScenarioSpec, choose_ego, occlusion_episodes

EPOCH_S = 1_000_000_000
STEP_NS = 100_000_000  # 0.1 s


# ---------------------------------------------------------------------------- conversions
def sumo_angle_to_yaw(angle_deg: float) -> float:
    """SUMO angle (deg, clockwise from north) -> yaw (rad, CCW from +x) in [-pi, pi)."""
    yaw = math.radians(90.0 - float(angle_deg))
    return (yaw + math.pi) % (2.0 * math.pi) - math.pi


def sumo_to_center(x: float, y: float, angle_deg: float, length: float) -> Tuple[float, float, float]:
    """SUMO front-bumper position + angle -> (centre x, centre y, yaw)."""
    yaw = sumo_angle_to_yaw(angle_deg)
    half = 0.5 * float(length)
    return float(x) - half * math.cos(yaw), float(y) - half * math.sin(yaw), yaw


_CHAR_STATE = {"G": LightState.GREEN, "g": LightState.GREEN, "y": LightState.YELLOW, "Y": LightState.YELLOW,
               "r": LightState.RED, "R": LightState.RED, "u": LightState.RED, "s": LightState.RED,
               "o": LightState.UNKNOWN, "O": LightState.UNKNOWN}
_RESTRICTIVE = {LightState.RED: 0, LightState.YELLOW: 1, LightState.GREEN: 2, LightState.UNKNOWN: 3}


def light_state_from_tls(state: str, links: Sequence[int], through: Sequence[int] = ()) -> LightState:
    """State of one approach from a SUMO tls state string (see module docstring).

    Link indices outside ``state`` or unknown chars count as UNKNOWN; no links -> UNKNOWN.
    """
    use = [i for i in through] or [i for i in links]
    if not use:
        return LightState.UNKNOWN
    votes = Counter(_CHAR_STATE.get(state[i], LightState.UNKNOWN) if 0 <= i < len(state) else LightState.UNKNOWN
                    for i in use)
    return min(votes, key=lambda s: (-votes[s], _RESTRICTIVE[s]))


def actor_samples(first_seen: Mapping[str, int], last_seen: Mapping[str, int], n_steps: int,
                  history_steps: int = 20, stride_steps: int = 5) -> int:
    """Actor-samples: (vehicle, sample time every 0.5 s) pairs with a full 2 s history in the window.

    Sample times are recorded steps ``history_steps, history_steps + stride_steps, ...``; a vehicle
    counts when it was tracked continuously from ``t - 2 s`` to ``t`` (tracks have no gaps).
    """
    total = 0
    for k in range(history_steps, n_steps, stride_steps):
        total += sum(1 for v, f in first_seen.items() if f <= k - history_steps and last_seen[v] >= k)
    return total


def sumo_command(net_path: str, routes_path: str, spec: ScenarioSpec) -> List[str]:
    end = spec.warmup + spec.duration + 1.0
    return [sumo_binary("sumo"), "--net-file", net_path, "--route-files", routes_path,
            "--step-length", "0.1", "--begin", "0", "--end", f"{end:g}", "--seed", str(int(spec.seed)),
            "--no-step-log", "true", "--no-warnings", "true", "--xml-validation", "never",
            "--time-to-teleport", "60", "--time-to-teleport.remove", "true",
            "--collision.action", "remove", "--ignore-route-errors", "true", "--threads", "1"]


def run_simulation(spec: ScenarioSpec, net_path: str, routes_path: str, conv: ConvertedMap) -> Recording:
    """Simulate with libsumo and keep every recorded step in memory (see module docstring)."""
    import libsumo as ls  # loads the whole simulator library; imported only when a scenario runs

    warm_steps = int(round(spec.warmup * 10))
    rec_steps = int(round(spec.duration * 10))
    base_ns = (EPOCH_S + spec.offset_s) * NS
    lights: Dict[int, LightLinks] = conv.lights
    tls_ids = sorted({l.tls_id for l in lights.values()})
    try:
        ls.start(sumo_command(net_path, routes_path, spec))
    except Exception as exc:  # libsumo raises its own TraCIException / FatalTraCIError
        raise SumoError(f"scenario {spec.scenario_name!r}: SUMO failed to start: {exc}") from None
    frames: List[Frame] = []
    ids: Dict[str, str] = {}
    vtype_of: Dict[str, str] = {}
    size: Dict[str, Tuple[float, float, str]] = {}
    first_seen: Dict[str, int] = {}
    last_seen: Dict[str, int] = {}
    prev: List[str] = []
    removed = 0
    try:
        known_tls = set(ls.trafficlight.getIDList())
        missing = [t for t in tls_ids if t not in known_tls]
        if missing:
            raise SumoError(f"scenario {spec.scenario_name!r}: map lights reference unknown tls {missing}")
        for _ in range(warm_steps):
            ls.simulationStep()
        for k in range(rec_steps):
            ls.simulationStep()
            removed += ls.simulation.getStartingTeleportNumber() + ls.simulation.getCollidingVehiclesNumber()
            step = warm_steps + k + 1
            stamp_ns = base_ns + step * STEP_NS
            vids = sorted(ls.vehicle.getIDList())
            for vid in vids:
                if vid not in ids:
                    ids[vid] = str(len(ids) + 1)
                    vt = ls.vehicle.getTypeID(vid)
                    cls = VTYPES[vt].object_class if vt in VTYPES else "vehicle"
                    size[vid] = (ls.vehicle.getLength(vid), ls.vehicle.getWidth(vid), cls)
                    vtype_of[ids[vid]] = vt
                    first_seen[vid] = k
                last_seen[vid] = k
            objs = []
            stamp = stamp_ns / NS
            for vid in vids:
                x, y = ls.vehicle.getPosition(vid)
                length, width, cls = size[vid]
                cx, cy, yaw = sumo_to_center(x, y, ls.vehicle.getAngle(vid), length)
                v = ls.vehicle.getSpeed(vid)
                objs.append(ObjectObservation(track_id=ids[vid], object_class=cls, stamp=stamp, x=cx, y=cy, yaw=yaw,
                                              length=float(length), width=float(width), vx=v * math.cos(yaw),
                                              vy=v * math.sin(yaw), frame_id="map"))
            now = set(vids)
            ended = [ids[v] for v in prev if v not in now]
            prev = vids
            tls_state = {t: ls.trafficlight.getRedYellowGreenState(t) for t in tls_ids}
            lstates = {lid: light_state_from_tls(tls_state[l.tls_id], l.links, l.through)
                       for lid, l in sorted(lights.items())}
            frames.append(Frame(stamp_ns, objs, ended, lstates))
    finally:
        ls.close()
    lifetimes = {ids[v]: (last_seen[v] - first_seen[v]) / 10.0 for v in ids}
    ego = choose_ego(spec, lifetimes)
    start_ns = frames[0].stamp_ns if frames else base_ns
    episodes = occlusion_episodes(spec, list(lights), start_ns)
    counts = [len(f.objects) for f in frames]
    stats = {
        "vehicles": len(ids), "steps": len(frames),
        "mean_vehicles": round(sum(counts) / max(1, len(counts)), 2), "max_vehicles": max(counts, default=0),
        "removed_stuck_or_collided": int(removed),
        "stopped_fraction": round(sum(1 for f in frames for o in f.objects if math.hypot(o.vx, o.vy) < 0.5)
                                  / max(1, sum(counts)), 3),
        "trucks_buses": sum(1 for t in vtype_of.values() if t != "passenger"),
        "actor_samples": actor_samples(first_seen, last_seen, len(frames)),
    }
    return Recording(spec, frames, ids, vtype_of, ego, episodes, stats)


def record_scenario(spec: ScenarioSpec, bag_path: str, cache_dir: str) -> Dict:
    """Build the network (cached in ``cache_dir``), demand, simulate, write the bag; returns info.

    ``info["timing"]`` holds wall seconds per stage.
    """
    t0 = time.perf_counter()
    net_spec = get_network(spec.network)
    net_path = build_network(net_spec, os.path.join(cache_dir, "networks"))
    conv = convert_net(net_path, net_spec.name)
    t1 = time.perf_counter()
    dem_dir = os.path.join(cache_dir, "demand", spec.scenario_name)
    dem = build_demand(net_path, spec.density, spec.seed, spec.warmup + spec.duration, dem_dir,
                       halt_share=spec.halt_share)
    t2 = time.perf_counter()
    rec = run_simulation(spec, net_path, dem["routes"], conv)
    t3 = time.perf_counter()
    info = write_recording(rec, conv, net_spec, bag_path)
    t4 = time.perf_counter()
    info["timing"] = {"network_map_s": round(t1 - t0, 3), "demand_s": round(t2 - t1, 3),
                      "simulate_s": round(t3 - t2, 3), "write_s": round(t4 - t3, 3)}
    return info
