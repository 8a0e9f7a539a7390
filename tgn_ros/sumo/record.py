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

Occlusion (``OcclusionSpec``): the recorded window is cut into episodes of ``episode_s`` seconds
(0 = one episode); in each, ``round(fraction * lights)`` lights (at least one when fraction > 0)
drawn with ``random.Random`` seeded from the scenario name, seed and episode index are reported UNKNOWN on
``/tgn_node/input/traffic_lights``; ``/ground_truth/traffic_lights`` always has the true state.

Ego: drawn (seeded) among vehicles tracked for at least ``min(ego_min_lifetime, duration / 2)``
seconds of the recorded window, else the longest-tracked one.

Track ids: SUMO vehicle ids map to integers 1, 2, ... in order of first appearance in the
recorded window (ties sorted by SUMO id) -> marker ids; the mapping is in the scenario info.
A vehicle that leaves (arrives, or is removed after 60 s stuck or a collision) gets a DELETE
marker at the first step it is gone.

Bag topics (log time = header stamp; stamps = ``EPOCH_S`` + a per-scenario offset + sim time):

* ``/scenario/info`` std_msgs/msg/String, once, JSON (see ``scenario_info``), also written as
  ``<bag>.info.json`` next to the bag;
* ``/tgn_node/input/objects`` visualization_msgs/msg/MarkerArray, every step;
* ``/tgn_node/input/traffic_lights`` MarkerArray, every step (occluded lights UNKNOWN);
* ``/ground_truth/traffic_lights`` MarkerArray, every step (true states).

The map is written as ``<bag stem>.map.json.gz`` (``map_format.save_map``).  Everything is written
to temporary names and renamed at the end, the bag last, so an existing bag means a complete
scenario.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import random
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

from ..map_format import save_map
from ..types import LightState, ObjectObservation
from . import SumoError, sumo_binary
from .convert_map import ConvertedMap, LightLinks, convert_net
from .demand import VTYPES, build_demand
from .networks import NetworkSpec, build_network, get_network

EPOCH_S = 1_000_000_000
NS = 1_000_000_000
STEP_NS = 100_000_000  # 0.1 s
TOPIC_INFO = "/scenario/info"
TOPIC_OBJECTS = "/tgn_node/input/objects"
TOPIC_LIGHTS = "/tgn_node/input/traffic_lights"
TOPIC_TRUE_LIGHTS = "/ground_truth/traffic_lights"
TOPIC_TYPES = {
    TOPIC_INFO: "std_msgs/msg/String",
    TOPIC_OBJECTS: "visualization_msgs/msg/MarkerArray",
    TOPIC_LIGHTS: "visualization_msgs/msg/MarkerArray",
    TOPIC_TRUE_LIGHTS: "visualization_msgs/msg/MarkerArray",
}
INFO_FORMAT = "tgn_sumo_scenario"
INFO_VERSION = 1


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


# ---------------------------------------------------------------------------- specs
@dataclass(frozen=True)
class OcclusionSpec:
    """``fraction`` of the map's lights hidden per episode of ``episode_s`` s (0 = whole scenario)."""

    fraction: float = 0.3
    episode_s: float = 20.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.fraction <= 1.0:
            raise ValueError(f"occlusion fraction must be in [0, 1], got {self.fraction}")
        if self.episode_s < 0:
            raise ValueError(f"occlusion episode_s must be >= 0, got {self.episode_s}")


@dataclass(frozen=True)
class ScenarioSpec:
    """One scenario: a network, a demand density, a seed, timing and occlusion."""

    network: str
    density: str
    seed: int
    duration: float = 100.0      # recorded seconds
    warmup: float = 40.0         # simulated seconds before recording
    occlusion: OcclusionSpec = field(default_factory=OcclusionSpec)
    ego_min_lifetime: float = 30.0
    name: str = ""               # default: <network>__<density>__s<seed>
    halt_share: float = 0.0      # share of vehicles that halt once on their way (demand.add_halts)

    @property
    def scenario_name(self) -> str:
        return self.name or f"{self.network}__{self.density}__s{self.seed}"

    @property
    def offset_s(self) -> int:
        """Per-scenario stamp offset (s), stable from the name: bags do not overlap in time."""
        h = int(hashlib.sha256(self.scenario_name.encode()).hexdigest()[:8], 16)
        return (h % 100_000) * 1000

    def to_dict(self) -> Dict:
        d = asdict(self)
        d["name"] = self.scenario_name
        return d


# ---------------------------------------------------------------------------- recording
@dataclass
class Frame:
    """One recorded step: stamp, vehicles (centre pose, map-frame velocity), ended tracks, true lights."""

    stamp_ns: int
    objects: List[ObjectObservation]
    ended: List[str]
    lights: Dict[int, LightState]

    @property
    def stamp(self) -> float:
        return self.stamp_ns / NS


@dataclass
class Recording:
    spec: ScenarioSpec
    frames: List[Frame]
    vehicle_ids: Dict[str, str]          # SUMO id -> track id
    vehicle_types: Dict[str, str]        # track id -> SUMO vType id
    ego_track_id: Optional[str]
    episodes: List[Tuple[int, List[int]]]  # (start stamp ns, hidden light ids)
    stats: Dict[str, float]

    def hidden_at(self, stamp_ns: int) -> List[int]:
        hidden: List[int] = []
        for start, ids in self.episodes:
            if start <= stamp_ns:
                hidden = ids
        return hidden

    def input_lights(self, frame: Frame) -> Dict[int, LightState]:
        hidden = set(self.hidden_at(frame.stamp_ns))
        return {lid: (LightState.UNKNOWN if lid in hidden else s) for lid, s in frame.lights.items()}


def scenario_rng(spec: ScenarioSpec, tag: str) -> random.Random:
    """A ``random.Random`` seeded from the scenario name, its seed and ``tag`` (stable across runs)."""
    digest = hashlib.sha256(f"{spec.scenario_name}|{int(spec.seed)}|{tag}".encode()).hexdigest()
    return random.Random(int(digest[:16], 16))


def occlusion_episodes(spec: ScenarioSpec, light_ids: Sequence[int], start_ns: int) -> List[Tuple[int, List[int]]]:
    """Deterministic (start stamp ns, hidden light ids) per episode of the recorded window."""
    ids = sorted(int(i) for i in light_ids)
    occ = spec.occlusion
    n_hidden = 0
    if ids and occ.fraction > 0:
        n_hidden = min(len(ids), max(1, int(round(occ.fraction * len(ids)))))
    n_ep = 1 if occ.episode_s <= 0 else max(1, int(math.ceil(spec.duration / occ.episode_s - 1e-9)))
    out = []
    for k in range(n_ep):
        rng = scenario_rng(spec, f"occlusion{k}")
        out.append((start_ns + int(round(k * occ.episode_s * NS)), sorted(rng.sample(ids, n_hidden))))
    return out


def choose_ego(spec: ScenarioSpec, lifetimes: Mapping[str, float]) -> Optional[str]:
    """Seeded choice among tracks alive >= min(ego_min_lifetime, duration/2) s; else the longest."""
    if not lifetimes:
        return None
    need = min(spec.ego_min_lifetime, 0.5 * spec.duration)
    cands = sorted((t for t, life in lifetimes.items() if life >= need - 1e-9), key=int)
    if not cands:
        return max(sorted(lifetimes, key=int), key=lambda t: lifetimes[t])
    return scenario_rng(spec, "ego").choice(cands)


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
    import libsumo as ls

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


def scenario_info(rec: Recording, net_spec: NetworkSpec, conv: ConvertedMap, map_file: str) -> Dict:
    """The ``/scenario/info`` JSON document."""
    spec = rec.spec
    return {
        "format": INFO_FORMAT, "version": INFO_VERSION,
        "name": spec.scenario_name, "network": net_spec.name, "split": net_spec.split,
        "seed": int(spec.seed), "density": spec.density, "halt_share": spec.halt_share,
        "generator": net_spec.generator, "network_seed": net_spec.seed,
        "duration_s": spec.duration, "warmup_s": spec.warmup, "step_s": 0.1,
        "start_stamp_ns": rec.frames[0].stamp_ns if rec.frames else None,
        "ego_track_id": rec.ego_track_id,
        "map_file": map_file, "frame_id": "map", "net_offset": list(conv.net_offset),
        "occlusion": {"fraction": spec.occlusion.fraction, "episode_s": spec.occlusion.episode_s,
                      "episodes": [{"start_ns": s, "hidden": ids} for s, ids in rec.episodes]},
        "vehicle_ids": dict(rec.vehicle_ids),
        "vehicle_types": dict(rec.vehicle_types),
        "lights": {str(lid): {"tls": l.tls_id, "edge": l.edge, "links": l.links, "through": l.through}
                   for lid, l in sorted(conv.lights.items())},
        "topics": dict(TOPIC_TYPES),
        "stats": rec.stats,
    }


# ---------------------------------------------------------------------------- bag output
def _info_message(text: str):
    """std_msgs/String for the info topic (``msg_adapters.scenario.encode_scenario_info``)."""
    from msg_adapters.scenario import encode_scenario_info

    return encode_scenario_info(text)


def write_recording(rec: Recording, conv: ConvertedMap, net_spec: NetworkSpec, bag_path: str) -> Dict:
    """Write map, info side file and bag (temp names, renamed at the end, bag last).

    Returns the info dict (with ``bag_bytes``/``map_bytes``/``messages`` added under ``files``).
    """
    from msg_adapters.bag import BagWriter
    from msg_adapters.lights import encode_marker_lights
    from msg_adapters.objects import encode_marker_objects
    from msg_adapters.stamps import seconds_to_ns

    stem = bag_path[:-5] if bag_path.endswith(".mcap") else bag_path
    map_path, info_path = stem + ".map.json.gz", bag_path + ".info.json"
    os.makedirs(os.path.dirname(os.path.abspath(bag_path)), exist_ok=True)
    save_map(conv.map, map_path)
    info = scenario_info(rec, net_spec, conv, os.path.basename(map_path))
    text = json.dumps(info, sort_keys=True)
    tmp_bag = bag_path + ".partial"
    for stale in (tmp_bag, tmp_bag + ".part"):
        if os.path.exists(stale):
            os.remove(stale)
    positions = {e.id: (float(e.position[0]), float(e.position[1])) for e in conv.map.elements}
    light_pos = {lid: positions[lid] for lid in conv.lights}
    n_msgs = 0
    info_msg = _info_message(text)
    with BagWriter(tmp_bag) as writer:  # an exception leaves <tmp>.part behind, never the bag
        for topic, type_str in TOPIC_TYPES.items():
            if topic != TOPIC_INFO or info_msg is not None:
                writer.add_topic(topic, type_str)
        if info_msg is not None and rec.frames:
            writer.write(TOPIC_INFO, info_msg, seconds_to_ns(rec.frames[0].stamp))
            n_msgs += 1
        for fr in rec.frames:
            t = fr.stamp
            log_ns = seconds_to_ns(t)  # exactly the header stamp the encoders write
            writer.write(TOPIC_OBJECTS, encode_marker_objects(fr.objects, t, "map", ended=fr.ended), log_ns)
            writer.write(TOPIC_LIGHTS, encode_marker_lights(rec.input_lights(fr), t, "map", positions=light_pos), log_ns)
            writer.write(TOPIC_TRUE_LIGHTS, encode_marker_lights(fr.lights, t, "map", positions=light_pos), log_ns)
            n_msgs += 3
    info["files"] = {"bag_bytes": os.path.getsize(tmp_bag), "map_bytes": os.path.getsize(map_path),
                     "messages": n_msgs, "info_topic": info_msg is not None}
    with open(info_path + ".tmp", "w", encoding="utf-8") as f:
        json.dump(info, f, indent=1, sort_keys=True)
    os.replace(info_path + ".tmp", info_path)
    os.replace(tmp_bag, bag_path)
    return info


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
