"""A SUMO scenario: its spec (``ScenarioSpec``, ``OcclusionSpec``), the in-memory ``Recording`` of
its steps and the seeded draws of occluded lights and of the ego.

Occlusion (``OcclusionSpec``): the recorded window is cut into episodes of ``episode_s`` seconds
(0 = one episode); in each, ``round(fraction * lights)`` lights (at least one when fraction > 0)
drawn with ``random.Random`` seeded from the scenario name, seed and episode index are reported UNKNOWN on
``/tgn_node/input/traffic_lights``; ``/ground_truth/traffic_lights`` always has the true state.

Ego: drawn (seeded) among vehicles tracked for at least ``min(ego_min_lifetime, duration / 2)``
seconds of the recorded window, else the longest-tracked one.
"""
from __future__ import annotations

import hashlib
import math
import random
from dataclasses import asdict, dataclass, field
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

from ..types import LightState, ObjectObservation

NS = 1_000_000_000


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

