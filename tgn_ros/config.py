"""Typed pipeline configuration (saved next to datasets and inside exported models).

Defaults are the paper's numbers (docs/design.md).  Every field is explicit; ``to_dict`` /
``from_dict`` round-trip them through JSON so a model carries the spec it was trained with and
the node rasterizes exactly what the model expects.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any, Dict

MAP_CHANNELS = (
    "lane_boundaries", "left_turn_region", "right_turn_region", "all_motion_paths",
    "left_lane_marker", "right_lane_marker", "vehicle_motion_paths",
)
# extra channels when traffic elements are rasterized instead of being graph nodes (Table 3 row 2)
ELEMENT_CHANNELS = ("stop_sign", "yield_sign", "red_light", "green_light", "yellow_light", "unknown_light")


@dataclass(frozen=True)
class HistorySpec:
    """Time grid: ``history`` states (incl. current) and ``horizon`` future steps, ``dt`` apart."""

    history: int = 5
    horizon: int = 12
    dt: float = 0.5
    max_track_age: float = 1.0       # s without an observation before a track expires
    max_light_age: float = 1.0       # s after which a light observation counts as UNKNOWN
    max_gap: float = 1.0             # s: a grid state is observed only if an input lies within this
    parked_speed: float = 0.3        # m/s: stationary threshold for the parked rule
    parked_lane_distance: float = 2.5  # m: farther than this from every vehicle lane centreline
    parked_min_history: float = 2.0  # s of stationary history before a track can count as parked
    # use an observation's own velocity (Odometry / Autoware twist) where it carries one; False:
    # estimate every velocity from the positions, as in the training bags (MarkerArray, no velocity)
    input_velocity: bool = False


@dataclass(frozen=True)
class RasterSpec:
    """Per-node raster: ``ahead``/``behind``/``side`` metres at ``resolution`` m/px.

    Image rows run from ``ahead`` (row 0) to ``-behind``; columns from ``-side`` (left, col 0) to
    ``+side`` (right).  H = (ahead + behind) / resolution, W = 2 * side / resolution.
    """

    resolution: float = 0.2
    ahead: float = 30.0
    behind: float = 10.0
    side: float = 20.0
    elements_in_raster: bool = False  # True: 6 extra element channels, elements not graph nodes
    line_width_m: float = 0.4

    @property
    def height(self) -> int:
        return int(round((self.ahead + self.behind) / self.resolution))

    @property
    def width(self) -> int:
        return int(round(2 * self.side / self.resolution))

    @property
    def channels(self) -> int:
        return len(MAP_CHANNELS) + (len(ELEMENT_CHANNELS) if self.elements_in_raster else 0)


@dataclass(frozen=True)
class GraphSpec:
    """Graph-building thresholds (paper 3.1, Appendix A)."""

    element_actor_radius: float = 25.0  # element <-> actor edges when closer than this (m)
    ego_radius: float = 300.0           # actors farther than this from the ego are dropped (m)
    max_actors: int = 512               # hard cap (nearest to the ego kept); protects the node
    # actor <-> actor edge limits (``tgn_ros.scene.edge_limits``); 0 = off = all pairs (paper)
    actor_edge_radius: float = 0.0      # m: pairs farther apart get no edge
    max_actor_neighbors: int = 0        # k: a pair needs one of them among the other's k nearest
    vehicle_classes: tuple = ("vehicle", "car", "truck", "bus", "trailer", "motorcycle", "passenger")


@dataclass(frozen=True)
class PipelineConfig:
    history: HistorySpec = field(default_factory=HistorySpec)
    raster: RasterSpec = field(default_factory=RasterSpec)
    graph: GraphSpec = field(default_factory=GraphSpec)

    def to_dict(self) -> Dict[str, Any]:
        d = asdict(self)
        d["graph"]["vehicle_classes"] = list(self.graph.vehicle_classes)
        return d

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "PipelineConfig":
        def build(kind, sub):
            sub = dict(sub or {})
            names = {f.name for f in fields(kind)}
            unknown = set(sub) - names
            if unknown:
                raise ValueError(f"{kind.__name__}: unknown fields {sorted(unknown)}")
            if "vehicle_classes" in sub:
                sub["vehicle_classes"] = tuple(sub["vehicle_classes"])
            return kind(**sub)

        return cls(build(HistorySpec, d.get("history")), build(RasterSpec, d.get("raster")),
                   build(GraphSpec, d.get("graph")))
